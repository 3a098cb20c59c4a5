"""Recording loss when the proxy is killed, and a full disk: bench/bench_kill.py's measurements, once
each, with bounds (upper limits, for a busy machine); the figures are printed (``pytest -s``)."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

from proto_probe.proxy import recorder

ROOT = Path(__file__).resolve().parents[2]


def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_kill", ROOT / "bench" / "bench_kill.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_kill"] = module  # (dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


FRAMES, RATE = 6000, 4000.0  #: killed after 0.75 s of traffic: beyond the chunk interval
#: scheduling slack on a busy machine, on top of what the design bounds
SLACK = 1.0


def show(outcome: object) -> None:
    print(f"\n{outcome}")


def test_a_killed_relay_loses_at_most_its_last_batch(tmp_path: Path) -> None:
    o = bench().measure("relay", FRAMES, RATE, tmp_path)
    show(o)
    assert o.readable and o.returncode == -9
    assert o.relayed >= FRAMES // 2  # the client's frames up to the kill and their echoes, or near
    # the recorder writes all it was sent: lost is what the relay had not handed it yet
    assert o.gap is not None and o.gap <= recorder.SEND_INTERVAL + SLACK, o
    assert o.lost <= o.relayed // 4, o


def test_a_killed_process_group_loses_at_most_the_chunk_in_progress(tmp_path: Path) -> None:
    o = bench().measure("group", FRAMES, RATE, tmp_path)
    show(o)
    assert o.readable and o.returncode == -9 and o.recorded > 0
    flush = 0.5  # the recorder's flush_interval (RecorderConfig)
    assert o.gap is not None and o.gap <= flush + recorder.MAX_LAG + SLACK, o


def test_a_full_disk_ends_the_recording_with_one_line_and_a_readable_file(tmp_path: Path) -> None:
    module = bench()
    try:
        o = module.measure("disk", FRAMES, RATE, tmp_path)
    except module.MountFailed as exc:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"a full disk needs a small tmpfs: {exc} (CI runs as root)")
    show(o)
    stopped = "recording stopped (OSError: [Errno 28] No space left on device); relaying goes on"
    assert sum(stopped in line for line in o.lines) == 1, o.lines
    last = o.lines[-1]  # on stderr, after the summary
    assert last.startswith("proto-probe proxy: recording ") and "stopped early (OSError: [Errno 28]" in last, last
    assert o.returncode == 2
    assert o.relayed == 2 * FRAMES  # relaying went on: every frame reached the other end
    assert o.readable and 0 < o.recorded < o.relayed  # what came before the disk was full
