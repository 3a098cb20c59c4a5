"""Certifier throughput against the sim, and the default run's wall time.

Targets (issue: certify): exploration (generation + sending + checking every reply with the
rule engine and the model + recording) sustains >= 500 requests/s against the sim, and the
default run (``proto-probe certify``, the built-in sim) finishes within 60 s.  For scale it also
prints what the parts cost alone: payload generation from the schemas, and bare request/reply
round trips through the client.

    python bench/bench_certify.py [--examples N] [--no-default-run]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from proto_probe.certify.client import Client, TraceSink
from proto_probe.certify.options import CertifyOptions
from proto_probe.certify.run import Certification
from proto_probe.certify.strategies import from_schema
from proto_probe.protocol.catalog import load_profile
from proto_probe.sim.server import running_sim

TARGET_RATE = 500.0
TARGET_WALL = 60.0


def generation_rate(examples: int) -> float:
    """Payloads per second: one payload of every request per example, as exploration draws them."""
    profile = load_profile()
    strategies = [from_schema(m.schema) for m in profile if m.kind == "request"]
    count = 0

    @settings(
        max_examples=examples,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def draw(data: st.DataObject) -> None:
        nonlocal count
        for s in strategies:
            data.draw(s)
        count += len(strategies)

    t0 = time.perf_counter()
    draw()
    return count / (time.perf_counter() - t0)


def round_trip_rate(address: tuple[str, int], seconds: float) -> float:
    client = Client(address[0], address[1], load_profile(), TraceSink())
    client.connect()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        client.request(0x4802, {"robot": 1, "conveyorID": 8})
        n += 1
    rate = n / (time.perf_counter() - t0)
    client.close()
    return rate


def exploration_rate(examples: int, folder: Path) -> tuple[float, int, float]:
    with running_sim() as sim:
        options = CertifyOptions(
            target=(sim.host, sim.port),
            seed=1,
            examples=examples,
            phases=("exploration",),
            record=folder / "bench.mcap",
        )
        with Certification(options) as cert:
            report = cert.run()
    phase = report.extra["phases"]["exploration"]
    return phase["requests"] / phase["seconds"], int(phase["requests"]), float(phase["seconds"])


def default_run(folder: Path) -> tuple[float, int]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "proto_probe", "certify", "--quiet", "--record", str(folder / "default.mcap")],
        capture_output=True,
        text=True,
        env=env,
        cwd=folder,
    )
    return time.perf_counter() - t0, proc.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=100, help="exploration examples to time (default 100)")
    parser.add_argument("--no-default-run", action="store_true", help="skip timing the default run")
    args = parser.parse_args()
    gen = generation_rate(300)
    print(f"payload generation from the schemas: {gen:,.0f} payloads/s")
    with running_sim() as sim:
        rtt = round_trip_rate((sim.host, sim.port), 2.0)
    print(f"bare request/reply round trips (client and sim only): {rtt:,.0f} requests/s")
    with tempfile.TemporaryDirectory() as tmp:
        rate, requests, seconds = exploration_rate(args.examples, Path(tmp))
        print(
            f"exploration, {args.examples} examples: {requests:,} requests in {seconds:.2f} s = {rate:,.0f} "
            f"requests/s (target >= {TARGET_RATE:.0f}: {rate / TARGET_RATE:.2f}x; "
            f"{rate / rtt:.0%} of bare round trips)"
        )
        if not args.no_default_run:
            wall, code = default_run(Path(tmp))
            print(
                f"default run (built-in sim): {wall:.1f} s wall, exit {code} "
                f"(target < {TARGET_WALL:.0f} s: {TARGET_WALL / wall:.1f}x headroom)"
            )


if __name__ == "__main__":
    main()
