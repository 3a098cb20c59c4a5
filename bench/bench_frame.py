"""Frame decoding throughput on one core, as a ratio to zlib.crc32 alone over the same bytes.

Targets (issue: foundation): >= 300,000 frames/s for ~90-byte frames without JSON, and
>= 1 GB/s for 60 kB frames.  The stream is fed in 64 KiB chunks, as a socket read delivers it,
and every frame is consumed (counted) and dropped, as a real observer does.

    python bench/bench_frame.py [--seconds S]
"""

from __future__ import annotations

import argparse
import time
import zlib
from collections.abc import Callable

from proto_probe.wire.frame import FrameDecoder, encode

CHUNK = 1 << 16


def best_of(fn: Callable[[], int], repeat: int) -> tuple[float, int]:
    best = float("inf")
    result = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def decode_chunks(stream: memoryview) -> int:
    decoder = FrameDecoder()
    frames = 0
    for i in range(0, len(stream), CHUNK):
        frames += len(decoder.feed(stream[i : i + CHUNK]))
    return frames + len(decoder.close())


def crc_chunks(stream: memoryview) -> int:
    crc = 0
    for i in range(0, len(stream), CHUNK):
        crc = zlib.crc32(stream[i : i + CHUNK], crc)
    return crc


def run_case(label: str, frame: bytes, count: int, repeat: int) -> dict[str, float]:
    stream = memoryview(frame * count)
    t_dec, frames = best_of(lambda: decode_chunks(stream), repeat)
    t_crc, _ = best_of(lambda: crc_chunks(stream), repeat)
    assert frames == count, (frames, count)
    fps = frames / t_dec
    gbps = len(stream) / t_dec / 1e9
    crc_gbps = len(stream) / t_crc / 1e9
    print(
        f"{label:>14}: {len(frame):6d} B/frame  {fps:12,.0f} frames/s  {gbps:6.3f} GB/s  "
        f"crc32 alone {crc_gbps:6.3f} GB/s  ratio to crc32 {gbps / crc_gbps:5.1%}"
    )
    return {"frames_per_s": fps, "gb_per_s": gbps, "crc_gb_per_s": crc_gbps}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    small = encode(0x4808, b'{"conveyor":{"encoderValue":72361.0,"speed":12.5},"conveyorID":1,"robot":1}')
    large = encode(0x4832, b'{"p":"' + b"x" * (60000 - 8) + b'"}')
    s = run_case("small frames", small, 300_000, args.repeat)
    big = run_case("60 kB frames", large, 2_000, args.repeat)
    ok_small = s["frames_per_s"] >= 300_000
    ok_big = big["gb_per_s"] >= 1.0
    print(
        f"target small >= 300,000 frames/s: {'met' if ok_small else 'NOT met'}; "
        f"target large >= 1 GB/s: {'met' if ok_big else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
