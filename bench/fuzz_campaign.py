"""Fuzz campaign: N mutated recordings and captures through ``decode`` and ``check``, in process.

Seeds (tests/helpers/hostile.py, shared with the fuzz tests): one short session as MCAP of frames (zstd,
lz4), a proxy's MCAP of raw chunks, an MCAP and a pcap of payload bombs (JSON nested 32,767 deep, a
5000-digit number, 1e400), pcap, pcapng and gzipped pcap.  Each input is a seed with 1-4 byte mutations
(flip, set, insert, delete, splice, a length field overwritten, a cut, a duplicated range) or, for an
MCAP seed, one chunk's records mutated and packed again with a valid CRC (so the damage reaches the
reader's documents, past the CRC).  Each goes through ``proto-probe decode F --format jsonl`` and
``proto-probe check F`` in process, as their commands run them (`commands.decode.emit` of
`read_records`; `check_files` and the terminal report; output to /dev/null), the rules file read once
per worker as a long-running process would (reading it is most of a tiny check's time).  An input
decode cannot read (a one-line error, exit 2) goes through check one time in ten: check reads it the
same way.

Outcomes: each command's exit code (0, 1, 2 are clean: a verdict, or a one-line error), the kinds of
one-line errors, crashes (any other exception: the command line's exit 3, an internal error), and hangs (an input
over ``--hang`` seconds, 5 by default: a watchdog timer interrupts it).  Crashing and hanging inputs
are saved to ``--save`` (default ./fuzz-findings).  The bar: 0 crashes, 0 hangs.

    python bench/fuzz_campaign.py 1000000 --workers 2          # the documented run
    python bench/fuzz_campaign.py 100000 --workers 2 --seed 1  # a shorter one
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import multiprocessing
import os
import random
import re
import resource
import signal
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the seeds and mutations of the fuzz tests (tests/helpers/hostile.py)

from tests.helpers.hostile import mutate, remix_chunk, write_seeds  # noqa: E402

from proto_probe.capture.sources import read_records  # noqa: E402
from proto_probe.check import engine  # noqa: E402
from proto_probe.check.files import check_files  # noqa: E402
from proto_probe.commands import decode  # noqa: E402
from proto_probe.errors import InputError, UsageError  # noqa: E402
from proto_probe.protocol.catalog import load_profile  # noqa: E402
from proto_probe.report.terminal import render_terminal  # noqa: E402


class Hang(Exception):
    """The watchdog's interruption of an input that ran too long."""


_SEEDS: list[tuple[str, bytes]] = []
_WORK: Path = Path()
_HANG = 5.0
_SEED = 0
_SAVE = Path()
_PROFILE = load_profile()


def _init(seed_dir: str, work: str, hang: float, seed: int, save: str) -> None:
    global _WORK, _HANG, _SEED, _SAVE
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the campaign's process alone is interrupted
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # and ends its workers with SIGTERM (Pool.terminate)
    logging.getLogger("scapy.runtime").setLevel(logging.CRITICAL)
    _SEEDS.extend((p.name, p.read_bytes()) for p in sorted(Path(seed_dir).iterdir()))
    _WORK, _HANG, _SEED, _SAVE = Path(work), hang, seed, Path(save)
    setattr(engine, "load_rules_file", cache(engine.load_rules_file))  # type: ignore[attr-defined]  # noqa: B010
    quiet = logging.getLogger("proto_probe")  # warnings are outcomes of no interest here: the exit codes are
    quiet.addHandler(logging.NullHandler())
    quiet.propagate = False

    def alarm(signum: int, frame: Any) -> None:
        raise Hang

    signal.signal(signal.SIGALRM, alarm)


def _decode(path: Path) -> int:
    """``proto-probe decode F --format jsonl``: its exit code (what `commands.decode.run` returns)."""
    with open(os.devnull, "w") as out, contextlib.redirect_stdout(out):
        return 0 if decode.emit(read_records(path, _PROFILE), _PROFILE, "jsonl") else 1


def _check(path: Path) -> int:
    """``proto-probe check F``: the report's exit code, its terminal rendering written (to /dev/null)."""
    result = check_files([path], _PROFILE)
    with open(os.devnull, "w") as out:
        out.write(render_terminal(result.report, result.rules, records=result.records))
    return result.report.exit_code


_COMMANDS: dict[str, Callable[[Path], int]] = {"decode": _decode, "check": _check}


def _kind(message: str) -> str:
    """The kind of a one-line error: its words without paths and numbers."""
    text = re.sub(r"/\S+", "F", message)
    text = re.sub(r"\(.*", "", text)
    return re.sub(r"\d+|0x[0-9a-f]+", "N", text).strip()[:90]


def _one(index: int) -> tuple[int, list[tuple[str, int, str, float]], int]:
    """Input ``index``: (index, [(command, exit code or -1 for a crash, kind, seconds)], max RSS in KiB)."""
    rng = random.Random(_SEED * 1_000_000_007 + index)
    name, data = rng.choice(_SEEDS)
    if name.endswith(".mcap") and rng.random() < 0.3:
        data = remix_chunk(data, rng)
    else:
        data = mutate(data, rng, [d for _, d in _SEEDS])
    path = _WORK / f"input-{os.getpid()}"
    path.write_bytes(data)
    results: list[tuple[str, int, str, float]] = []
    for command in ("decode", "check"):
        if command == "check" and results[0][1] == 2 and rng.random() < 0.9:
            break  # an input decode cannot read, check cannot either (it reads it the same way): one in ten is tried
        start = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, _HANG)
        kind = ""
        try:
            code = _COMMANDS[command](path)
        except Hang:
            code, kind = -2, "hang"
        except (UsageError, InputError) as exc:
            code, kind = 2, _kind(str(exc))
        except BaseException as exc:  # anything else is a crash (the command line's exit 3)
            code, kind = -1, f"{type(exc).__name__}: {exc}"[:90]
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        seconds = time.perf_counter() - start
        if seconds > _HANG and code != -1:
            code, kind = -2, "hang"
        if code in (-1, -2):
            _SAVE.mkdir(parents=True, exist_ok=True)
            (_SAVE / f"{command}-{code}-{index}-{name}").write_bytes(data)
        results.append((command, code, kind, seconds))
    return index, results, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", type=int, help="mutated inputs to try")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="the campaign's seed (input i is a function of it and i)")
    parser.add_argument("--hang", type=float, default=5.0, help="seconds after which an input is a hang")
    parser.add_argument("--save", default="fuzz-findings", help="where crashing and hanging inputs are saved")
    parser.add_argument("--every", type=int, default=10_000, help="print progress every this many inputs")
    args = parser.parse_args()
    outcomes: Counter[tuple[str, int]] = Counter()
    kinds: Counter[tuple[str, str]] = Counter()
    crashes = hangs = 0
    slowest = (0.0, -1, "")
    peak = 0
    started = time.monotonic()
    # Ctrl-C, or SIGINT / SIGTERM to this process (a shell starts a background job with SIGINT ignored): the figures
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        seeds = Path(tmp) / "seeds"
        write_seeds(seeds)
        init = (str(seeds), tmp, args.hang, args.seed, str(Path(args.save).resolve()))
        done = 0
        pool = multiprocessing.get_context("fork").Pool(args.workers, _init, init, maxtasksperchild=20_000)
        try:
            for index, results, rss in pool.imap_unordered(_one, range(args.n), chunksize=64):
                done += 1
                peak = max(peak, rss)
                for command, code, kind, seconds in results:
                    outcomes[command, code] += 1
                    if kind:
                        kinds[command, kind] += 1
                    crashes += code == -1
                    hangs += code == -2
                    if seconds > slowest[0]:
                        slowest = (seconds, index, command)
                if done % args.every == 0:
                    rate = done / (time.monotonic() - started)
                    print(f"{done} inputs, {rate:.0f}/s, {crashes} crashes, {hangs} hangs", flush=True)
            pool.close()
        except KeyboardInterrupt:  # the figures of the inputs done so far
            print(f"interrupted after {done} inputs", flush=True)
            pool.terminate()
        pool.join()
    wall = time.monotonic() - started
    peak = max(peak, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    print(f"inputs tried: {done} (seed {args.seed}, {args.workers} workers) in {wall:.0f} s, {done / wall:.0f}/s")
    names = {0: "exit 0", 1: "exit 1", 2: "exit 2", -1: "crash", -2: "hang"}
    for command in ("decode", "check"):
        counts = ", ".join(f"{names[c]}: {n}" for (cmd, c), n in sorted(outcomes.items()) if cmd == command)
        print(f"{command}: {counts}")
    print("one-line errors by kind:")
    for (command, kind), n in kinds.most_common(25):
        print(f"  {n:8d}  {command}: {kind}")
    print(f"crashes: {crashes}; hangs (> {args.hang:g} s): {hangs}")
    print(f"slowest input: {slowest[0]:.2f} s (input {slowest[1]}, {slowest[2]})")
    print(f"peak RSS of a worker: {peak / 1024:.0f} MiB")
    return 1 if crashes or hangs else 0


if __name__ == "__main__":
    sys.exit(main())
