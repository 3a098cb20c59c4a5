"""Run the real tshark with a generated Lua dissector and read what it decoded (PDML parsed back)."""

from __future__ import annotations

import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

TSHARK = "tshark"


def require_tshark() -> str:
    """tshark's path; outside CI a test without it is skipped with the reason, in CI it fails (CI installs it)."""
    path = shutil.which(TSHARK)
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("tshark is not installed (.ci/run installs the Debian package tshark)")
        pytest.skip("tshark not installed (Debian package tshark)")
    return path


@dataclass(frozen=True)
class Pdu:
    """One item the dissector put in the tree: a frame (``cmd`` set) or bytes that form none."""

    frame: int
    time: float
    stream: int
    dir: str | None
    cmd: int | None
    crc_status: str | None
    crc_expected: int | None
    reply_in: int | None
    request_in: int | None
    robot: int | None
    conveyors: tuple[int, ...]
    experts: tuple[str, ...]  #: the expert infos' names (nrc.crc.bad, ...)
    label: str  #: the tree item's text


def run_tshark(lua: Path, pcap: Path, *args: str, timeout: float = 120) -> str:
    """tshark's stdout, reading ``pcap`` in two passes with the dissector ``lua`` loaded (-X: also as root)."""
    proc = subprocess.run(
        [require_tshark(), "-n", "-X", f"lua_script:{lua}", "-r", str(pcap), "-2", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Lua" not in proc.stderr and "rror" not in proc.stderr, proc.stderr  # a Lua error says so on stderr
    return proc.stdout


def _int(text: str | None, base: int = 10) -> int | None:
    return None if text is None else int(text, base)


def dissect(lua: Path, pcap: Path, *, display_filter: str | None = None, options: Sequence[str] = ()) -> list[Pdu]:
    """Every item the dissector made, in packet order, from tshark's PDML (``-T pdml``)."""
    args = [*options, "-T", "pdml"]
    if display_filter is not None:
        args += ["-Y", display_filter]
    text = run_tshark(lua, pcap, *args)
    for trouble in ("_ws.lua.error", "Dissector bug", "_ws.malformed"):  # a Lua error is shown in the tree
        assert trouble not in text, f"{trouble} in tshark's output of {pcap}"
    root = ET.fromstring(text)
    pdus: list[Pdu] = []
    for packet in root.iter("packet"):
        frame = packet.find("proto[@name='frame']")
        tcp = packet.find("proto[@name='tcp']")
        assert frame is not None and tcp is not None
        number = int(frame.find("field[@name='frame.number']").get("show"))  # type: ignore[union-attr,arg-type]
        time = float(frame.find("field[@name='frame.time_epoch']").get("show"))  # type: ignore[union-attr,arg-type]
        stream = int(tcp.find("field[@name='tcp.stream']").get("show"))  # type: ignore[union-attr,arg-type]
        for proto in packet.iter("proto"):
            if proto.get("name") != "nrc":
                continue
            fields: dict[str, list[str]] = {}
            for child in proto.findall("field"):
                fields.setdefault(child.get("name", ""), []).append(child.get("show", ""))
            experts = tuple(
                child.get("name", "")
                for expert in proto.iter("field")
                if expert.get("name") == "_ws.expert"
                for child in expert.findall("field")
                if not child.get("name", "").startswith("_ws.")
            )

            def one(name: str, fields: dict[str, list[str]] = fields) -> str | None:
                values = fields.get(name)
                return values[0] if values else None

            pdus.append(
                Pdu(
                    frame=number,
                    time=time,
                    stream=stream,
                    dir=one("nrc.dir"),
                    cmd=_int(one("nrc.cmd"), 16),
                    crc_status=one("nrc.crc.status"),
                    crc_expected=_int(one("nrc.crc.expected"), 16),
                    reply_in=_int(one("nrc.reply_in")),
                    request_in=_int(one("nrc.request_in")),
                    robot=_int(one("nrc.robot")),
                    conveyors=tuple(int(v) for v in fields.get("nrc.conveyor", [])),
                    experts=experts,
                    label=proto.get("showname", ""),
                )
            )
    return pdus
