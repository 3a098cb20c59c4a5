"""Scaling over cores with pytest-xdist: the pytest plugin's check and certify items, serial beside ``-n N``.

Two measurements, each run serially and in parallel in the same run, printed side by side:

- check: ``--files`` captures (half pcap, half pcapng, generated as `bench_pcap` does: request/reply
  frames, each data segment followed by the peer's pure ACK; ``--packets`` each, so that a file takes
  seconds and xdist's start-up of its workers is amortised) checked by
  ``pytest --proto-probe-check DIR`` with ``-n 0`` and with ``-n N``; beside them ``proto-probe check``
  of all the files in one process, the command line's figure for the same work;
- certify: ``--sims`` reference controllers (``proto-probe sim`` processes on free ports), certified
  by ``pytest --proto-probe-target A --proto-probe-target B ...`` with ``-n 0`` (one after the other)
  and with ``-n N`` (each controller on one worker).  The sims run on the same cores as the workers,
  so the certify ratio is lower than the check ratio on a small machine.

Every run is a real process in an empty folder (no tests of its own to collect); each one's verdicts
are checked (every file passes, every controller passes) so that a fast wrong run cannot pass as a
fast one.  Each run prints its wall time and the CPU time of pytest and its workers (the same work
whatever the split: a CPU figure much higher in parallel would be overhead); ``--rounds N`` runs
serial and parallel in turns N times and compares the best of each, and every round prints the
machine's load average: on a shared machine the wall times swing with the others' work.

    python bench/bench_scale.py [--files 16] [--packets 200000] [--sims 4] [--workers 2] [--examples 100]
                                [--rounds 1] [--cli] [--skip-check] [--skip-certify]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import select
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from bench_pcap import generate  # a script beside this one (bench/ is on sys.path when run as a script)

ENV = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS", "PYTEST_XDIST_WORKER", "PROTO_PROBE_DEBUG")}


def pytest_run(cwd: Path, *args: str) -> tuple[float, float, subprocess.CompletedProcess[str]]:
    """``python -m pytest ARGS`` in ``cwd``: its wall time, its CPU time (with its workers') and its result."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers are pytest's children, reaped by it
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, result


def load() -> str:
    return "load average {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def side_by_side(what: str, rounds: int, workers: int, run: Callable[[list[str]], tuple[float, float]]) -> None:
    """``run`` serially and with ``-n workers``, in turns, ``rounds`` times; the best wall time of each."""
    best: dict[str, float] = {}
    for n in range(rounds):
        line = []
        for label, extra in (("-n 0", ["-n", "0"]), (f"-n {workers}", ["-n", str(workers)])):
            wall, cpu = run(extra)
            best[label] = min(best.get(label, wall), wall)
            line.append(f"{label}: {wall:6.1f} s wall, {cpu:6.1f} s CPU")
        print(f"  round {n + 1}: {' | '.join(line)}  ({load()})")
    serial, parallel = best["-n 0"], best[f"-n {workers}"]
    print(f"  {what}: best -n 0 {serial:.1f} s, best -n {workers} {parallel:.1f} s: {serial / parallel:.2f}x")


def bench_check(tmp: Path, files: int, packets: int, workers: int, rounds: int, cli: bool) -> None:
    data = tmp / "captures"
    data.mkdir()
    start = time.perf_counter()
    for i in range(files):
        pcapng = i % 2 == 1
        generate(data / f"field-{i:02d}.{'pcapng' if pcapng else 'pcap'}", packets, 4, pcapng)
    size = sum(p.stat().st_size for p in data.iterdir()) / 1e6
    took = time.perf_counter() - start
    print(f"check: {files} files of {packets:,} packets ({size:.0f} MB), written in {took:.1f} s")

    def run(extra: list[str]) -> tuple[float, float]:
        summary = tmp / "summary.json"
        summary.unlink(missing_ok=True)
        wall, cpu, result = pytest_run(tmp, *extra, f"--proto-probe-check={data}", f"--proto-probe-summary={summary}")
        total = json.loads(summary.read_text())["total"] if summary.exists() else {}
        if result.returncode != 0 or total.get("pass") != files:
            raise SystemExit(f"pytest {' '.join(extra)} failed ({result.returncode}):\n{result.stdout[-3000:]}")
        return wall, cpu

    side_by_side("check", rounds, workers, run)
    if cli:
        start = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "proto_probe", "check", "--quiet", *map(str, sorted(data.iterdir()))],
            env=ENV,
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise SystemExit(f"proto-probe check failed ({done.returncode}): {done.stdout}{done.stderr}")
        print(f"  proto-probe check of the same files, one process: {time.perf_counter() - start:.1f} s wall")


def start_sim() -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "proto_probe", "sim", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=ENV,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    line = proc.stdout.readline() if ready else ""
    if not line.startswith("sim listening on "):
        proc.kill()
        raise SystemExit(f"the sim did not start: {line!r}")
    return proc, line.split()[-1]


def bench_certify(tmp: Path, sims: int, workers: int, examples: int, rounds: int) -> None:
    procs = [start_sim() for _ in range(sims)]
    try:
        targets = [a for _, address in procs for a in ("--proto-probe-target", address)]
        options = [*targets, "--proto-probe-seed", "1", "--proto-probe-examples", str(examples)]
        print(f"certify: {sims} sims, {examples} exploration examples each")
        runs = 0

        def run(extra: list[str]) -> tuple[float, float]:
            nonlocal runs
            runs += 1
            folder = tmp / f"certify{runs}"
            folder.mkdir()
            record = f"--proto-probe-record={folder / 'run.mcap'}"
            wall, cpu, result = pytest_run(folder, *extra, *options, record, f"--junitxml={folder / 'certify.xml'}")
            last = result.stdout.strip().splitlines()[-1] if result.stdout.strip() else ""
            if result.returncode != 0 or "failed" in last:
                raise SystemExit(f"pytest {' '.join(extra)} failed ({result.returncode}):\n{result.stdout[-3000:]}")
            return wall, cpu

        side_by_side("certify", rounds, workers, run)
    finally:
        for proc, _ in procs:
            proc.terminate()
            proc.wait(30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=16, help="capture files to check (default 16)")
    parser.add_argument("--packets", type=int, default=200_000, help="packets per capture file (default 200,000)")
    parser.add_argument("--sims", type=int, default=4, help="sims to certify (default 4)")
    parser.add_argument("--workers", type=int, default=2, help="xdist workers of the parallel runs (default 2)")
    parser.add_argument("--examples", type=int, default=100, help="certify's exploration examples (default 100)")
    parser.add_argument("--rounds", type=int, default=1, help="serial and parallel runs in turns, N times (default 1)")
    parser.add_argument("--cli", action="store_true", help="also time proto-probe check of the same files")
    parser.add_argument("--skip-check", action="store_true")
    parser.add_argument("--skip-certify", action="store_true")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores, {load()}")
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as folder:
        tmp = Path(folder)
        if not args.skip_check:
            bench_check(tmp, args.files, args.packets, args.workers, args.rounds, args.cli)
        if not args.skip_certify:
            bench_certify(tmp, args.sims, args.workers, args.examples, args.rounds)
    print(load())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
