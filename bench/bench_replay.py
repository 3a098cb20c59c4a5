"""Replay's own overhead per request, side by side with a direct client's round trip to the sim.

Target (issue #13): replay's overhead per request under 20 % of a direct client's round trip.

What is measured (docs/replay.md, "Performance"):

1. a direct client (one blocking socket, no decoding beyond finding the reply's frame) sends
   ``--requests`` inquiries (a mix of 0x4802, 0x4805, 0x4807, 0x4831, 0x483B and a heartbeat)
   to a sim, each waiting for its reply, on ``--rounds`` connections.  Its traffic is kept as
   records and written as an MCAP recording;
2. ``run_replay`` replays that recording against a fresh sim.  Replay's *wire phase* is what it
   does per request to answer "does it answer as before": the driver (sending the recorded
   frames, reading, decoding, pairing) and the comparison of each new reply with the recorded
   one;
3. after each replayed connection, the direct client runs a round of as many requests against
   another fresh sim: the *direct round trip* per request is measured interleaved with the
   replay, under the same load (the machine is shared: runs minutes apart differed by 70 %).
   *Replay's own overhead* is the wire phase's time per request minus the direct round trip.

The rule-engine passes over the recorded and the new session (the report's fixed / still
failing / new), reading the recording and planning are reporting, done before or after the wire
phase: printed on their own rows, and in "replay, all".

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
from proto_probe.replay import run as run_module
from proto_probe.replay.run import ReplayOptions, run_replay
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import Decoded, FrameDecoder, encode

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


def direct(address: tuple[str, int], n: int, records: list[Record], conn: int = 1) -> tuple[float, float]:
    """Seconds of a plain client's ``n`` round trips on one connection and its CPU seconds; its
    traffic appended to ``records`` as connection ``conn``."""
    frames = [encode(c, json.dumps(p, separators=(",", ":")).encode()) for c, p in MIX]
    records.append(Record(len(records), time.time(), conn, None, ConnEvent("open", "bench")))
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
        got: list[Decoded] = []
        while not got:
            got = decoder.feed(sock.recv(65536))
        replies.append((time.time(), got[0].raw))
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    sock.close()
    c2s, s2c = FrameDecoder(), FrameDecoder()
    for i in range(n):
        records.append(Record(len(records), sent_at[i], conn, Direction.C2S, c2s.feed(frames[i % len(frames)])[0]))
        t, raw = replies[i]
        records.append(Record(len(records), t, conn, Direction.S2C, s2c.feed(raw)[0]))
    records.append(Record(len(records), time.time(), conn, Direction.C2S, ConnEvent("half_close", "FIN")))
    records.append(Record(len(records), time.time(), conn, None, ConnEvent("close", "")))
    return elapsed, cpu


class Timer:
    """Wall and CPU seconds spent in one function of a module, while patched in."""

    def __init__(self, module: object, name: str) -> None:
        self.module, self.name = module, name
        self.original = getattr(module, name)
        self.wall = self.cpu = 0.0

    def __enter__(self) -> Timer:
        original = self.original

        def timed(*args: object, **kwargs: object) -> object:
            t, cpu = time.perf_counter(), time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.wall += time.perf_counter() - t
                self.cpu += time.process_time() - cpu

        setattr(self.module, self.name, timed)
        return self

    def __exit__(self, *exc: object) -> None:
        setattr(self.module, self.name, self.original)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=20, help="connections the requests are split into")
    args = parser.parse_args()
    rounds = max(1, min(args.rounds, args.requests))
    chunk = args.requests // rounds
    n = chunk * rounds
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        records: list[Record] = []
        sim, address = start_sim()
        try:
            for conn in range(1, rounds + 1):
                direct(address, chunk, records, conn)
        finally:
            sim.terminate()
            sim.wait()
        with McapWriter(path, PROFILE) as writer:
            for r in records:
                writer.add(r)
        del records
        load.append(os.getloadavg()[0])
        sim, address = start_sim()
        other, other_address = start_sim()
        reference = [0.0, 0.0]

        def interleaved(outcome: object) -> None:
            # after each replayed connection, the direct client's round of as many requests, under the same load
            wall, cpu = direct(other_address, chunk, [])
            reference[0] += wall
            reference[1] += cpu

        try:
            with (
                Timer(driver_module.Driver, "replay") as driven,
                Timer(run_module, "compare_step") as compared,
                Timer(run_module, "recorded_findings") as old_check,
                Timer(run_module, "check_records") as new_check,
            ):
                start, cpu = time.perf_counter(), time.process_time()
                result = run_replay(ReplayOptions((str(path),), *address), PROFILE, interleaved)
                total, total_cpu = time.perf_counter() - start, time.process_time() - cpu
        finally:
            for proc in (sim, other):
                proc.terminate()
                proc.wait()
        load.append(os.getloadavg()[0])
    rtt, direct_cpu = reference[0] / n, reference[1] / n
    total, total_cpu = total - reference[0], total_cpu - reference[1]  # the direct rounds ran inside
    rows = [
        ("direct client", rtt, direct_cpu),
        ("replay, wire phase", (driven.wall + compared.wall) / n, (driven.cpu + compared.cpu) / n),
        ("  driver: send, read, pair", driven.wall / n, driven.cpu / n),
        ("  comparison", compared.wall / n, compared.cpu / n),
        ("rule engine, both sessions", new_check.wall / n, new_check.cpu / n),
        ("  of which the recorded session", old_check.wall / n, old_check.cpu / n),
        ("replay, all (+ read, plan, rules)", total / n, total_cpu / n),
    ]
    differences = sum(1 for f in result.report.findings if f.severity == "error")
    print(
        f"requests: {n:,} in {rounds} rounds  differences: {differences}  "
        f"load average (1 min): {' '.join(f'{x:.1f}' for x in load)}"
    )
    print("us per request; overhead: against the direct round trip, in us and as a share of it")
    print(f"{'':36}{'wall':>9}{'overhead':>10}{'':>7}{'CPU':>10}{'overhead':>10}{'':>7}")
    for name, wall, cpu_s in rows:
        cells = f"{wall * 1e6:>9.1f}"
        overhead = name in ("replay, wire phase", "replay, all (+ read, plan, rules)")
        if overhead:
            over, cpu_over = wall - rtt, cpu_s - direct_cpu
            cells += f"{over * 1e6:>10.1f}{over / rtt:>7.0%}"
        cells = f"{cells:<26}{cpu_s * 1e6:>10.1f}"
        if overhead:
            cells += f"{cpu_over * 1e6:>10.1f}{cpu_over / rtt:>7.0%}"
        print(f"{name:36}{cells}")


if __name__ == "__main__":
    main()
