"""`decode` and `check` of a capture against tshark, as whole processes, side by side in one run.

Targets (issue 15, "Performance"): ``proto-probe decode F --format jsonl`` at least 10 times faster
than ``tshark -r F -T fields -e tcp.payload`` on a 200,000-packet capture; ``proto-probe check F`` within
1.3 times decode's time; the peak RSS of ``check`` on a 1 GB capture under 300 MB.

The package is compiled to bytecode first (as ``pip install`` leaves it; an editable install under
PYTHONDONTWRITEBYTECODE would compile its sources in every process).  The captures are written here,
record by record with `struct` (the traffic of bench/bench_pcap.py:
``--conns`` connections doing request/reply, each frame in its own segment, every data segment
followed by the peer's pure ACK, as on a real link), in a temporary directory deleted at the end.
Each command runs as its own process, ``--repeat`` times in turn (decode, check, tshark, decode, ...);
the best wall time of each is compared, and so is its best CPU time (user + system, from
``getrusage`` of the child), which swings less on a shared machine; and, since a shared machine's
speed drifts from one run to the next, the ratios of CPU times within each round and their median.
The peak RSS of each process is
its ``ru_maxrss``.  ``--big-gb 0`` skips the 1 GB capture (writing it takes about a minute, checking
it a few).

    python bench/bench_decode.py [--packets N] [--conns N] [--repeat N] [--big-gb G] [--python]
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_pcap import link_traffic  # a script beside this one (bench/ is on sys.path when run as a script)

_REC = struct.Struct("<IIII")
PCAP_HEADER = struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 262144, 1)  # microseconds, Ethernet


def write_capture(path: Path, packets: int, conns: int) -> int:
    """A classic pcap of bench_pcap's `link_traffic` (at least ``packets`` packets), written record by
    record with `struct`; returns the count."""
    usec = 1765600000 * 1_000_000
    n = 0
    with path.open("wb") as f:
        f.write(PCAP_HEADER)
        out: list[bytes] = []
        for data in link_traffic(packets, conns):
            usec += 100
            n += 1
            out.append(_REC.pack(usec // 1_000_000, usec % 1_000_000, len(data), len(data)))
            out.append(data)
            if len(out) > 20_000:
                f.write(b"".join(out))
                out.clear()
        f.write(b"".join(out))
    return n


_CHILD = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)\n"
    "wall = time.perf_counter() - t\n"
    "u = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
    "print(json.dumps([p.returncode, wall, u.ru_utime + u.ru_stime, u.ru_maxrss, p.stderr.decode()[-300:]]))\n"
)


def measure(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, int]:
    """(wall s, CPU s, peak RSS in MB) of one run of ``cmd`` as a child of a fresh process (its own rusage)."""
    out = subprocess.run([sys.executable, "-c", _CHILD, *cmd], capture_output=True, text=True, check=True, env=env)
    rc, wall, cpu, rss_kb, err = json.loads(out.stdout)
    if rc not in (0, 1):
        raise SystemExit(f"{cmd[0]} failed (exit {rc}): {err}")
    return wall, cpu, rss_kb // 1024


def compile_package() -> str:
    """The package's modules compiled to bytecode, as ``pip install`` leaves them: with
    PYTHONDONTWRITEBYTECODE set (this machine sets it) an editable install would compile its
    sources again in every process, and more of them for check than for decode."""
    import proto_probe

    where = Path(proto_probe.__file__).parent
    ok = compileall.compile_dir(where, quiet=2, force=False)
    return f"bytecode of {where}: {'up to date' if ok else 'NOT all written (timings include compiling)'}"


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--packets", type=int, default=200_000)
    ap.add_argument("--conns", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--big-gb", type=float, default=1.0, help="size of the capture for check's peak RSS (0: skip)")
    ap.add_argument("--python", action="store_true", help="also time decode with the native module off")
    args = ap.parse_args()
    probe = shutil.which("proto-probe") or "proto-probe"
    tshark = shutil.which("tshark")
    print(f"before: {load()}")
    print(compile_package())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.pcap"
        count = write_capture(path, args.packets, args.conns)
        per_packet = path.stat().st_size / count
        print(f"capture: {count:,} packets, {path.stat().st_size / 1e6:.1f} MB, {args.conns} connections")
        runs: dict[str, tuple[list[str], dict[str, str] | None]] = {
            "decode": ([probe, "decode", str(path), "--format", "jsonl"], None),
            "check": ([probe, "check", str(path), "--quiet"], None),
        }
        if args.python:
            runs["decode (no native)"] = (runs["decode"][0], {**os.environ, "PROTO_PROBE_NATIVE": "0"})
        if tshark:
            runs["tshark"] = ([tshark, "-r", str(path), "-T", "fields", "-e", "tcp.payload"], None)
        else:
            print("tshark not found: no comparison with it")
        best: dict[str, tuple[float, float, int]] = {}
        rounds: list[dict[str, float]] = []  #: each round's CPU times, for ratios within a round
        for _ in range(args.repeat):
            rounds.append({})
            for name, (cmd, env) in runs.items():
                wall, cpu, rss = measure(cmd, env)
                rounds[-1][name] = cpu
                w0, c0, r0 = best.get(name, (float("inf"), float("inf"), 0))
                best[name] = (min(w0, wall), min(c0, cpu), max(r0, rss))
        print(f"{'':20} {'wall s':>8} {'CPU s':>8} {'peak RSS':>9}")
        for name, (wall, cpu, rss) in best.items():
            print(f"{name:20} {wall:8.2f} {cpu:8.2f} {rss:6d} MB")
        dw, dc, _ = best["decode"]
        cw, cc, _ = best["check"]
        if "tshark" in best:
            tw, tc, _ = best["tshark"]
            print(
                f"tshark / decode: {tw / dw:.1f}x wall, {tc / dc:.1f}x CPU (target >= 10x: "
                f"{'meets' if tw / dw >= 10 else 'MISSES'})"
            )
        print(
            f"check / decode: {cw / dw:.2f}x wall, {cc / dc:.2f}x CPU "
            f"(target <= 1.3x: {'meets' if cw / dw <= 1.3 else 'MISSES'})"
        )
        # a shared machine's speed drifts between runs: the ratio within each round, and their median
        for a, b in (("tshark", "decode"), ("check", "decode")):
            if a in best:
                each = sorted(r[a] / r[b] for r in rounds)
                print(
                    f"{a} / decode in CPU time, round by round: {', '.join(f'{x:.2f}' for x in each)} "
                    f"(median {statistics.median(each):.2f})"
                )
        print(f"after the 200k runs: {load()}")
        path.unlink()
        if args.big_gb > 0:
            big = Path(tmp) / "big.pcap"
            t0 = time.perf_counter()
            n = write_capture(big, int(args.big_gb * 1e9 / per_packet), args.conns)
            size = big.stat().st_size
            print(f"big capture: {n:,} packets, {size / 1e9:.2f} GB (written in {time.perf_counter() - t0:.0f} s)")
            wall, cpu, rss = measure([probe, "check", str(big), "--quiet"])
            print(
                f"check of {size / 1e9:.2f} GB: {wall:.0f} s wall, {cpu:.0f} s CPU, peak RSS {rss} MB "
                f"(target < 300 MB: {'meets' if rss < 300 else 'MISSES'}); 200k capture: {best['check'][2]} MB"
            )
            big.unlink()
            print(f"after: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
