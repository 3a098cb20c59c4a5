"""Checking throughput on one core: frames per second through the whole rule engine.

Target (issue: checker): a 1,000,000-frame recording checked in under a minute, i.e. >= 20,000
frames/s, schema validation included.  The session is a realistic mix built by encoding frames:
an HMI polling the belt (0x4807/0x4808 with a moving encoder, so payloads rarely repeat), its
heartbeat, parameter inquiries (0x4802, 0x4831 with its 7 taught poses, 0x480E, 0x483B), and
now and then a set, on two connections, every request answered in time.

Three measurements:

- engine: records already in memory (the rule engine alone, as certify feeds it);
- decode + engine: the same bytes decoded by `FrameDecoder` first;
- MCAP: the recording written with the recorder's `McapWriter`, then ``proto-probe check`` of it as
  its own process (read, decode, check): the figure a user sees.

    python bench/bench_check.py [--frames N] [--mcap PATH] [--keep]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from proto_probe.check.run import check_records
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import FrameDecoder, encode

TARGET_FPS = 20_000
T0 = 1765600000.0
C2S, S2C = Direction.C2S, Direction.S2C


def _dumps(value: object) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def _examples() -> dict[int, object]:
    root = Path(__file__).resolve().parents[1] / "schemas" / "rtl-22.07"
    out: dict[int, object] = {}
    for path in root.glob("0x*.json"):
        examples = json.loads(path.read_text("utf-8")).get("examples")
        if examples:
            out[int(path.stem, 16)] = examples[0]
    return out


def session_bytes(pairs: int) -> Iterator[tuple[float, int, Direction, bytes]]:
    """(time, conn, direction, frame bytes) of a session with about ``2 * pairs`` frames."""
    ex = _examples()
    frame_user = dict(ex[0x480F])  # type: ignore[call-overload]
    frame_user["userFrameDeg"] = [*frame_user["userFrame"][:3], *map(math.degrees, frame_user["userFrame"][3:])]
    wait = ex[0x483A]
    wait_reply = {
        **wait,
        "pos": [*wait["pos"], None],  # type: ignore[dict-item]
        "posDeg": [*wait["pos"][:3], *map(math.degrees, wait["pos"][3:]), 0.0],
    }  # type: ignore[index]
    conveyor = ex[0x4801]
    conveyor_reply = json.loads(json.dumps(conveyor))
    fixed = {
        0x4802: (_dumps({"robot": 1, "conveyorID": 1}), 0x4803),
        0x4831: (_dumps({"robot": 1, "conveyorID": 1}), 0x4832),
        0x480E: (_dumps({"robot": 1, "conveyorID": 1}), 0x480F),
        0x483B: (_dumps({"robot": 1, "conveyorID": 1}), 0x483C),
    }
    replies = {0x4832: _dumps(ex[0x4832]), 0x480F: _dumps(frame_user), 0x483C: _dumps(wait_reply)}
    t = T0
    encoder = 72361.0
    for i in range(pairs):
        conn = 1 + (i % 7 == 0)
        t += 0.005
        k = i % 50
        if k < 36:  # belt polling
            encoder += 37.0
            yield t, conn, C2S, encode(0x4807, b'{"robot":1,"conveyorID":1}')
            yield (
                t + 0.001,
                conn,
                S2C,
                encode(
                    0x4808, _dumps({"conveyor": {"encoderValue": encoder, "speed": 12.5}, "conveyorID": 1, "robot": 1})
                ),
            )
        elif k < 42:  # heartbeat
            stamp = int(t * 1000)
            yield t, conn, C2S, encode(0x7266, _dumps({"time": stamp}))
            yield t + 0.001, conn, S2C, encode(0x7267, _dumps({"time": stamp}))
        elif k == 42:  # a set, then its inquiry (no reply to the set: one frame)
            yield t, conn, C2S, encode(0x4801, _dumps(conveyor))
        elif k == 43:
            conveyor_reply["conveyor"]["encoderValue"] = encoder
            yield t, conn, C2S, encode(0x4802, fixed[0x4802][0])
            yield t + 0.001, conn, S2C, encode(0x4803, _dumps(conveyor_reply))
        elif k == 44:
            yield t, conn, C2S, encode(0x483A, _dumps(wait))
        else:
            command = (0x4831, 0x480E, 0x483B, 0x4802, 0x4831)[k - 45]
            request, reply = fixed[command]
            yield t, conn, C2S, encode(command, request)
            if reply == 0x4803:
                conveyor_reply["conveyor"]["encoderValue"] = encoder
                yield t + 0.001, conn, S2C, encode(0x4803, _dumps(conveyor_reply))
            else:
                yield t + 0.001, conn, S2C, encode(reply, replies[reply])


def session_records(frames: int) -> list[Record]:
    out: list[Record] = [Record(0, T0, 1, None, ConnEvent("open")), Record(1, T0, 2, None, ConnEvent("open"))]
    decoders = {(c, d): FrameDecoder(check_payload=True) for c in (1, 2) for d in (C2S, S2C)}
    for t, conn, d, data in session_bytes(frames // 2 + frames // 50):
        for item in decoders[(conn, d)].feed(data):
            out.append(Record(len(out), t, conn, d, item))
        if len(out) >= frames + 2:
            break
    return out


def measure(label: str, frames: int, seconds: float, findings: int) -> float:
    fps = frames / seconds
    print(
        f"{label:>16}: {frames:,} frames in {seconds:6.2f} s = {fps:10,.0f} frames/s "
        f"({fps / TARGET_FPS:4.1f}x the target), {findings} findings"
    )
    return fps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--mcap", type=Path, default=None, help="where to write the recording (default: a temp file)")
    parser.add_argument("--keep", action="store_true", help="keep the recording")
    parser.add_argument("--skip-mcap", action="store_true", help="only the in-memory measurements")
    args = parser.parse_args()
    profile = load_profile()

    t0 = time.perf_counter()
    records = session_records(args.frames)
    frames = len(records) - 2
    print(f"built {frames:,} frames in {time.perf_counter() - t0:.1f} s")

    t0 = time.perf_counter()
    result, engine = check_records(records, profile, recording="bench")
    engine_fps = measure("engine", frames, time.perf_counter() - t0, len(result.findings))
    checked = engine.coverage.rules["REPLY-SCHEMA"]["checked"] + engine.coverage.rules["REQUEST-SCHEMA"]["checked"]
    print(f"{'':>16}  schema-validated {checked:,} frames; findings must be 0 on this clean session")

    def decoded() -> Iterator[Record]:
        decoders = {(c, d): FrameDecoder(check_payload=True) for c in (1, 2) for d in (C2S, S2C)}
        seq = 0
        for r in records:
            if r.dir is None:
                yield r
                continue
            for item in decoders[(r.conn, r.dir)].feed(r.item.raw):  # type: ignore[union-attr]
                yield Record(seq, r.t, r.conn, r.dir, item)
                seq += 1

    t0 = time.perf_counter()
    result, _ = check_records(decoded(), profile, recording="bench")
    measure("decode + engine", frames, time.perf_counter() - t0, len(result.findings))

    ok = engine_fps >= TARGET_FPS and not result.findings
    if not args.skip_mcap:
        from proto_probe.recording.writer import McapWriter

        tmp = None
        path = args.mcap
        if path is None:
            tmp = tempfile.TemporaryDirectory()
            path = Path(tmp.name) / "bench.mcap"
        t0 = time.perf_counter()
        with McapWriter(path, profile) as writer:
            for r in records:
                writer.add(r)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
        # as a user runs it: its own process (not beside this one's million records in memory, whose
        # heap the cyclic collector's passes would cross), its verdict line read back
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "proto_probe", "check", str(path), "--quiet"], capture_output=True, text=True
        )
        elapsed = time.perf_counter() - t0
        clean = proc.returncode == 0 and proc.stdout.startswith("verdict: PASS: 0 errors, 0 warnings")
        mcap_fps = measure("MCAP check", frames, elapsed, 0 if clean else 1)
        print(
            f"{'':>16}  `proto-probe check` of it: {elapsed:.1f} s for {frames:,} frames (target: under "
            f"{frames / TARGET_FPS:.0f} s); {proc.stdout.strip() or proc.stderr.strip()}"
        )
        ok = ok and mcap_fps >= TARGET_FPS and clean
        if tmp is not None and not args.keep:
            tmp.cleanup()
    print(f"target >= {TARGET_FPS:,} frames/s with schema validation: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
