"""Replay's own overhead per request, side by side with a direct client's round trip to the sim.

Target (issue #13): replay's overhead per request under 20 % of a direct client's round trip.

One run:

1. a direct client (one blocking socket, no decoding beyond finding the reply's frame) sends
   ``--requests`` inquiries (a mix of 0x4802, 0x4805, 0x4807, 0x4831, 0x483B and a heartbeat)
   to a sim, each waiting for its reply: the *direct round trip* per request.  Its traffic is
   kept as records and written as an MCAP recording;
2. ``run_replay`` replays that recording against a fresh sim: wall time per request, split into
   the driver (writing, reading, decoding, pairing: what happens per request on the wire) and
   the rest (reading the recording, planning, the rule engine over the old and the new session,
   the comparison).  *Overhead* is replay's time per request minus the direct round trip.

The sim runs in its own process (``proto-probe sim``), so that it does not share the bench's
interpreter.  Loopback only.

    python bench/bench_replay.py [--requests N]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.writer import McapWriter
from proto_probe.replay import driver as driver_module
from proto_probe.replay.run import ReplayOptions, run_replay
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import FrameDecoder, encode

PROFILE = load_profile()
SRC = Path(__file__).resolve().parents[1] / "src"
IDS = {"robot": 1, "conveyorID": 1}
MIX = [(0x4802, IDS), (0x4805, IDS), (0x4807, IDS), (0x4831, IDS), (0x483B, IDS), (0x7266, {"time": 1})]


def start_sim() -> tuple[subprocess.Popen[str], tuple[str, int]]:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "proto_probe", "sim", "--port", "0", "--idle-timeout", "0"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    host, port = proc.stdout.readline().split()[-1].rsplit(":", 1)
    return proc, (host, int(port))


def direct(address: tuple[str, int], n: int) -> tuple[float, float, list[Record]]:
    """Seconds per round trip of a plain client, its CPU seconds per request, and its session."""
    frames = [encode(c, json.dumps(p, separators=(",", ":")).encode()) for c, p in MIX]
    records: list[Record] = [Record(0, time.time(), 1, None, ConnEvent("open", "bench"))]
    sock = socket.create_connection(address)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    decoder = FrameDecoder()
    sent_at: list[float] = []
    replies: list[tuple[float, bytes]] = []
    start, cpu = time.perf_counter(), time.process_time()
    for i in range(n):
        data = frames[i % len(frames)]
        sent_at.append(time.time())
        sock.sendall(data)
        got: list[object] = []
        while not got:
            got = decoder.feed(sock.recv(65536))
        replies.append((time.time(), got[0].raw))  # type: ignore[attr-defined]
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    sock.close()
    c2s, s2c = FrameDecoder(), FrameDecoder()
    for i in range(n):
        records.append(Record(len(records), sent_at[i], 1, Direction.C2S, c2s.feed(frames[i % len(frames)])[0]))
        t, raw = replies[i]
        records.append(Record(len(records), t, 1, Direction.S2C, s2c.feed(raw)[0]))
    records.append(Record(len(records), time.time(), 1, Direction.C2S, ConnEvent("half_close", "FIN")))
    records.append(Record(len(records), time.time(), 1, None, ConnEvent("close", "")))
    return elapsed / n, cpu / n, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=100_000)
    args = parser.parse_args()
    n = args.requests
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        sim, address = start_sim()
        try:
            rtt, direct_cpu, records = direct(address, n)
        finally:
            sim.terminate()
            sim.wait()
        with McapWriter(path, PROFILE) as writer:
            for r in records:
                writer.add(r)
        sim, address = start_sim()
        driven = [0.0, 0.0]
        replay_one = driver_module.Driver.replay

        def timed(self: driver_module.Driver, plan: object) -> object:
            t, cpu = time.perf_counter(), time.process_time()
            try:
                return replay_one(self, plan)  # type: ignore[arg-type]
            finally:
                driven[0] += time.perf_counter() - t
                driven[1] += time.process_time() - cpu

        driver_module.Driver.replay = timed  # type: ignore[method-assign]
        try:
            start, cpu = time.perf_counter(), time.process_time()
            result = run_replay(ReplayOptions((str(path),), *address), PROFILE)
            total, total_cpu = time.perf_counter() - start, time.process_time() - cpu
        finally:
            driver_module.Driver.replay = replay_one  # type: ignore[method-assign]
            sim.terminate()
            sim.wait()
    rows = [
        ("direct client", rtt, direct_cpu),
        ("replay, on the wire (driver)", driven[0] / n, driven[1] / n),
        ("replay, all (+ plan, rules, diff)", total / n, total_cpu / n),
    ]
    differences = sum(1 for f in result.report.findings if f.severity == "error")
    print(f"requests: {n:,}  differences: {differences}  (us per request; overhead against the direct round trip)")
    print(f"{'':34}{'wall':>9}{'overhead':>10}{'':>7}{'client CPU':>12}{'overhead':>10}{'':>7}")
    for name, wall, cpu_s in rows:
        over, cpu_over = wall - rtt, cpu_s - direct_cpu
        cells = f"{wall * 1e6:>9.1f}"
        cells += "" if name == "direct client" else f"{over * 1e6:>10.1f}{over / rtt:>7.0%}"
        cells = f"{cells:<26}{cpu_s * 1e6:>12.1f}"
        cells += "" if name == "direct client" else f"{cpu_over * 1e6:>10.1f}{cpu_over / rtt:>7.0%}"
        print(f"{name:34}{cells}")


if __name__ == "__main__":
    main()
