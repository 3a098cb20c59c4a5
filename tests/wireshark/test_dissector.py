"""The generated Wireshark dissector, run by the real tshark: it decodes what `proto-probe decode` decodes.

Every capture of captures/ that tshark reads, our own recording turned into a pcap, and pcaps built
segment by segment (frames split over segments, several in one, bad CRCs, bytes that form no frame,
a non-standard port, IPv6) give the same (time of the completing packet, connection, direction,
command, CRC good/bad) sequence from the dissector as from proto-probe's reader.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest

from proto_probe.capture.sources import read_records
from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.reader import read_mcap
from proto_probe.trace.records import Record
from proto_probe.wire.frame import CrcMismatch, Frame, encode, header_command, parse_payload
from proto_probe.wireshark import dissector_lua
from tests.helpers.captures import write_pcap
from tests.helpers.cli import REPO
from tests.helpers.pcapbuild import Capture, Session, write
from tests.helpers.tshark import Pdu, dissect, require_tshark

PROFILE = load_profile()
CAPTURES = REPO / "captures"
REQ = encode(0x4802, b'{"robot":1,"conveyorID":8}')
REP = encode(0x4803, b'{"robot":1,"conveyorID":8,"conveyor":{"encoderValue":72361.0}}')
HB = encode(0x7266, b'{"time":1765600000000}')
HB_REPLY = encode(0x7267, b'{"time":1765600000000}')
CANCEL = encode(0x4815)
COPY = encode(0x4835, b'{"robot":1,"srcConveyorID":2,"dstConveyorID":3}')
BAD_CRC = REQ[:-4] + bytes(4)

#: one row per frame: (time, connection, direction, command, CRC good)
Row = tuple[float, int, str, int, bool]


@pytest.fixture(scope="module")
def lua(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("lua") / "nrc.lua"
    path.write_text(dissector_lua(PROFILE, "test"), encoding="utf-8")
    return path


def decoded(records: Iterable[Record]) -> list[Row]:
    """What proto-probe decoded: its frames and CRC mismatches, numbered by connection."""
    rows: list[Row] = []
    for r in records:
        item = r.item
        if isinstance(item, Frame):
            rows.append((round(r.t, 6), r.conn, str(r.dir), item.command, True))
        elif isinstance(item, CrcMismatch):
            command = header_command(item)
            assert command is not None
            rows.append((round(r.t, 6), r.conn, str(r.dir), command, False))
    return rows


def dissected(pdus: list[Pdu]) -> list[Row]:
    """What the dissector decoded, its TCP streams numbered 1, 2, ... in order of first frame."""
    conns: dict[int, int] = {}
    rows: list[Row] = []
    for p in pdus:
        if p.cmd is None:
            continue
        conn = conns.setdefault(p.stream, len(conns) + 1)
        assert p.dir is not None
        rows.append((round(p.time, 6), conn, p.dir, p.cmd, p.crc_status == "good"))
    return rows


def split_and_coalesced(s: Session) -> Session:
    """Frames split over segments (one byte at a time too) and several in one segment."""
    s.handshake()
    s.send(s.c, REQ)
    s.send(s.s, REP[:7])
    s.send(s.s, REP[7:40])
    s.send(s.s, REP[40:])
    s.send(s.c, HB + CANCEL + COPY)
    for i in range(len(HB_REPLY)):
        s.send(s.s, HB_REPLY[i : i + 1])
    s.send(s.c, CANCEL[:3])
    s.send(s.c, CANCEL[3:] + REQ + HB[:12])
    s.send(s.c, HB[12:])
    s.send(s.s, REP + HB_REPLY)
    s.fin(s.c)
    s.fin(s.s)
    return s


def broken(s: Session) -> Session:
    """Bad CRCs and bytes that form no frame, each followed by a good frame in the same segment."""
    s.handshake()
    s.send(s.c, BAD_CRC + CANCEL)
    s.send(s.c, b"xyz" + REQ)
    s.send(s.s, REP[:-1] + b"\x00" + HB_REPLY)  # the reply's CRC broken in its last byte
    s.send(s.c, b"N" + HB)
    s.fin(s.c)
    s.fin(s.s)
    return s


BUILDERS: dict[str, Callable[[Path], Path]] = {
    "split-and-coalesced": lambda d: write(d / "a.pcap", split_and_coalesced(Session()).packets),
    "other-port-ipv6": lambda d: write(
        d / "b.pcapng",
        split_and_coalesced(Session(client=("fd00::1", 40000), server=("fd00::2", 23456))).packets,
        "sll2",
        pcapng=True,
    ),
    "broken": lambda d: write(d / "c.pcap", broken(Session()).packets),
    "broken-other-port": lambda d: write(
        d / "d.pcap", broken(Session(client=("10.0.0.1", 51000), server=("10.0.0.2", 30001))).packets
    ),
    "recording": lambda d: write_pcap(read_mcap(CAPTURES / "sim-scenarios.mcap"), d / "e.pcap"),
}


class Captures(dict[str, Path]):
    """The capture files by name: captures/'s, and the built ones, each built when first asked for (under
    pytest-xdist each worker builds and dissects only what its own tests need)."""

    def __init__(self, folder: Path) -> None:
        super().__init__()
        self.folder = folder

    def __missing__(self, name: str) -> Path:
        path = self[name] = BUILDERS[name](self.folder) if name in BUILDERS else CAPTURES / name
        return path


class Dissected(dict[str, list[Pdu]]):
    """The dissector's output by capture name, tshark run once per capture when first asked for."""

    def __init__(self, lua: Path, captures: Captures) -> None:
        super().__init__()
        self.lua, self.captures = lua, captures

    def __missing__(self, name: str) -> list[Pdu]:
        pdus = self[name] = dissect(self.lua, self.captures[name])
        return pdus


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Captures:
    return Captures(tmp_path_factory.mktemp("pcaps"))


@pytest.fixture(scope="module")
def pdus(lua: Path, built: Captures) -> Dissected:
    return Dissected(lua, built)


def test_every_capture_of_the_project_is_tested() -> None:
    assert sorted(p.name for p in CAPTURES.glob("*.pcap*")) == ["sim-calc-early.pcapng"]


@pytest.mark.parametrize("name", ["sim-calc-early.pcapng", *BUILDERS])
def test_the_dissector_decodes_what_proto_probe_decodes(name: str, pdus: Dissected, built: Captures) -> None:
    expected = decoded(read_records(built[name], PROFILE))
    assert len(expected) >= 6
    assert dissected(pdus[name]) == expected


def test_bad_crcs_carry_the_expected_value_and_an_expert_info(pdus: Dissected) -> None:
    bad = [p for p in pdus["broken"] if p.crc_status == "bad"]
    assert [(p.dir, p.cmd) for p in bad] == [("c2s", 0x4802), ("s2c", 0x4803)]
    assert bad[0].crc_expected == int.from_bytes(REQ[-4:], "big")
    assert bad[1].crc_expected == int.from_bytes(REP[-4:], "big")
    assert all("nrc.crc.bad" in p.experts for p in bad)
    good = [p for p in pdus["broken"] if p.crc_status == "good"]
    assert good and not any("nrc.crc.bad" in p.experts for p in good)


def test_bytes_that_form_no_frame_are_shown_and_flagged(pdus: Dissected) -> None:
    rest = [p for p in pdus["broken"] if p.cmd is None]
    assert [(p.frame, p.experts) for p in rest] == [(5, ("nrc.garbage.skipped",)), (7, ("nrc.garbage.skipped",))]


def test_a_non_standard_port_is_found_by_the_heuristic(pdus: Dissected) -> None:
    # the dumpcap capture is on port 16001, the built ones on 23456 and 30001: none of them registered
    for name in ("sim-calc-early.pcapng", "other-port-ipv6", "broken-other-port"):
        assert any(p.cmd is not None for p in pdus[name]), name


def test_the_heuristic_leaves_other_tcp_alone(lua: Path, tmp_path: Path) -> None:
    capture = Capture()
    s = capture.session(server=("10.0.0.2", 23456)).handshake()
    s.send(s.c, b"Nf" + b"\x00\x05" + b"hello world, not a frame")  # sync and a length, but no valid CRC
    s.send(s.s, b"GET / HTTP/1.0\r\n\r\n")
    s = capture.session(client=("10.0.0.1", 40001), server=("10.0.0.2", 23457)).handshake()
    unknown = encode(0x9999, b'{"robot":1}')  # a first frame split over segments must name a command of the profile
    s.send(s.c, unknown[:9])
    s.send(s.c, unknown[9:])
    assert dissect(lua, capture.write(tmp_path / "x.pcap")) == []


def test_each_request_shows_its_reply_and_each_reply_its_request(pdus: Dissected) -> None:
    p = [x for x in pdus["split-and-coalesced"] if x.cmd is not None]
    by_frame = {(x.frame, x.cmd): x for x in p}
    req, rep = p[0], p[1]
    assert (req.cmd, rep.cmd) == (0x4802, 0x4803)
    assert req.reply_in == rep.frame and rep.request_in == req.frame
    hb = next(x for x in p if x.cmd == 0x7266)
    hb_reply = next(x for x in p if x.cmd == 0x7267)  # completed by the last of its one-byte segments
    assert hb.reply_in == hb_reply.frame and hb_reply.request_in == hb.frame
    assert by_frame[(hb.frame, 0x4815)].reply_in is None  # a cancel is not answered


def test_pairing_on_a_real_capture_follows_the_catalog(pdus: Dissected) -> None:
    frames = [p for p in pdus["sim-calc-early.pcapng"] if p.cmd is not None]
    replies_of = {(p.frame, p.cmd): p for p in frames if p.request_in is not None}
    requests = [p for p in frames if p.cmd is not None and PROFILE.messages[p.cmd].kind == "request"]
    answered = [p for p in requests if PROFILE.messages[p.cmd].all_replies]  # type: ignore[index]
    assert len(answered) > 50
    for req in answered:
        assert req.reply_in is not None, req
        reply = next(r for (frame, _), r in replies_of.items() if frame == req.reply_in and r.request_in == req.frame)
        assert reply.cmd in PROFILE.messages[req.cmd].all_replies  # type: ignore[index]
    assert sum(p.request_in is not None for p in frames) == len(answered)


def _conveyors(record: Record) -> set[int]:
    item = record.item
    if not isinstance(item, Frame):
        return set()
    value, _ = parse_payload(item)
    fields = ("conveyorID", "srcConveyorID", "dstConveyorID")
    return {value[f] for f in fields if isinstance(value, dict) and isinstance(value.get(f), int)}


@pytest.mark.parametrize(
    ("display_filter", "wanted"),
    [
        ("nrc.cmd == 0x4802", lambda r: isinstance(r.item, Frame) and r.item.command == 0x4802),
        ('nrc.crc.status == "bad"', lambda r: isinstance(r.item, CrcMismatch)),
        ("nrc.conveyor == 8", lambda r: 8 in _conveyors(r)),
    ],
    ids=["command", "crc-status", "conveyor"],
)
def test_display_filters_pick_the_frames_proto_probe_names(
    display_filter: str, wanted: Callable[[Record], bool], lua: Path, built: Captures
) -> None:
    path = CAPTURES / "sim-calc-early.pcapng"
    if "crc" in display_filter:
        path = built["broken"]
    times = sorted({round(r.t, 6) for r in read_records(path, PROFILE) if wanted(r)})
    assert times
    assert sorted({round(p.time, 6) for p in dissect(lua, path, display_filter=display_filter)}) == times


def test_installed_in_the_personal_plugins_folder_it_loads_without_options(lua: Path, tmp_path: Path) -> None:
    plugins = tmp_path / ".local" / "lib" / "wireshark" / "plugins"  # the README's install step
    plugins.mkdir(parents=True)
    shutil.copy(lua, plugins / "nrc.lua")
    proc = subprocess.run(
        [require_tshark(), "-n", "-r", str(CAPTURES / "sim-calc-early.pcapng"), "-Y", "nrc.cmd == 0x4810"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "HOME": str(tmp_path), "XDG_CONFIG_HOME": str(tmp_path / ".config")},
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 6 and all(
        "NRC" in line and "0x4810 TRACK_CONVEYOR_USERCOORD_CALCULATE" in line for line in lines
    )
