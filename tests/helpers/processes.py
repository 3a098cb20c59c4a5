"""proto-probe run as a real process: certify, the sim; and what a certify recording sent."""

from __future__ import annotations

import os
import select
import subprocess
import sys
from pathlib import Path
from typing import IO, Any

from proto_probe.capture.sources import read_records
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import Direction
from proto_probe.wire.frame import Frame, parse_payload
from tests.helpers.cli import REPO, SRC

PROFILE = load_profile()


def certify_proc(*args: str, timeout: float = 240, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    env.pop("PROTO_PROBE_DEBUG", None)
    env.pop("HYPOTHESIS_STORAGE_DIRECTORY", None)
    return subprocess.run(
        [sys.executable, "-m", "proto_probe", "certify", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )


def c2s_payloads(path: Path) -> list[tuple[int, Any]]:
    out = []
    for r in read_records(path, PROFILE):
        if r.dir == Direction.C2S and isinstance(r.item, Frame) and r.item.command != 0x7266:
            out.append((r.item.command, parse_payload(r.item)[0]))
    return out


def start_sim(*args: str, stderr: IO[str] | int = subprocess.PIPE) -> tuple[subprocess.Popen[str], str]:
    """``proto-probe sim ARGS`` on a free port: the process and its HOST:PORT (``stderr``: where its log goes)."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "proto_probe", "sim", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    assert ready, "the sim printed nothing"
    line = proc.stdout.readline()
    assert line.startswith("sim listening on 127.0.0.1:"), line
    return proc, line.split()[-1]
