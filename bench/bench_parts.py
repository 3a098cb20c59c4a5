"""The parts behind four design choices, each beside what it was chosen over (one core).

- MCAP messages: `McapFile.add_message` (one ``struct.pack`` into the chunk in progress) against
  the mcap library's ``Writer.add_message`` (a dataclass per message, serialised field by field);
  both without compression, so that only the packing is timed.
- Packet headers: `pcap.tcp_segment` (``struct`` over the link, IP and TCP headers) against
  dissecting the same packet with scapy's layers down to its TCP payload.
- CRC-32: the native module's (carry-less multiplication) against ``zlib.crc32``; skipped when
  the native module is not built.
- Chunk compression: zstd at the level for chunks of small messages and at the coarser one for
  chunks of large messages, and lz4, on a 1 MiB chunk of distinct 60 kB number arrays, each payload in it
  twice (in the raw bytes of a read and as its JSON message), as the recorder's chunks hold them.

docs/performance.md keeps the figures and which code rests on them.

    python bench/bench_parts.py [--repeat N]
"""

from __future__ import annotations

import argparse
import functools
import io
import random
import struct
import time
import zlib
from collections.abc import Callable

import lz4.frame
import zstandard
from mcap.writer import CompressionType, Writer
from scapy.layers.inet import IP, TCP
from scapy.layers.l2 import Ether

from proto_probe.capture.pcap import LINKTYPE_ETHERNET, Stats, tcp_segment
from proto_probe.native import NATIVE
from proto_probe.recording.chunked import ZSTD_LEVEL, ZSTD_LEVEL_LARGE, McapFile
from proto_probe.wire.frame import encode


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """The shortest of ``repeat`` runs of ``fn``, in seconds."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def mcap_messages(repeat: int, count: int = 200_000) -> None:
    payload = encode(0x4808, b'{"conveyor":{"encoderValue":72361.0,"speed":12.5},"conveyorID":1,"robot":1}')

    def library() -> None:
        writer = Writer(io.BytesIO(), compression=CompressionType.NONE)
        writer.start()
        channel = writer.register_channel("/raw/c2s", "application/octet-stream", 0)
        for i in range(count):
            writer.add_message(channel, i, payload, i, i)
        writer.finish()

    def ours() -> None:
        mcap = McapFile(io.BytesIO(), library="bench", compression="")
        channel = mcap.register_channel("/raw/c2s", "application/octet-stream")
        for i in range(count):
            mcap.add_message(channel, i, payload, i)
        mcap.finish()

    t_library, t_ours = best_of(library, repeat), best_of(ours, repeat)
    print(
        f"MCAP message: mcap Writer {t_library / count * 1e6:.2f} µs, McapFile {t_ours / count * 1e6:.2f} µs "
        f"({t_library / t_ours:.1f} times)"
    )


def packet_headers(repeat: int, count: int = 2_000) -> None:
    frame = encode(0x4803, b'{"robot":1,"conveyorID":1}')
    packet = bytes(
        Ether(src="02:00:00:00:00:01", dst="02:00:00:00:00:02")
        / IP(src="10.0.0.1", dst="10.0.0.2")
        / TCP(sport=40000, dport=6001, seq=1, ack=1, flags="PA")
        / frame
    )

    def scapy_layers() -> None:
        for _ in range(count):
            tcp = Ether(packet)[TCP]
            bytes(tcp.payload)

    def ours() -> None:
        stats = Stats()
        for _ in range(count):
            tcp_segment(LINKTYPE_ETHERNET, packet, stats)

    t_scapy, t_ours = best_of(scapy_layers, repeat), best_of(ours, repeat)
    print(
        f"TCP packet headers: scapy layers {t_scapy / count * 1e6:.1f} µs, tcp_segment "
        f"{t_ours / count * 1e6:.2f} µs ({t_scapy / t_ours:.0f} times)"
    )


def crc32(repeat: int, rounds: int = 64) -> None:
    """Over a 1 MiB chunk's worth of bytes, as the MCAP writer computes them."""
    if NATIVE is None:
        print("CRC-32: the native module is not built (skipped)")
        return
    data = random.Random(1).randbytes(1 << 20)
    size = len(data) * rounds

    def over(crc: Callable[[bytes, int], int]) -> None:
        for _ in range(rounds):
            crc(data, 0)

    t_zlib = best_of(lambda: over(zlib.crc32), repeat)
    t_native = best_of(lambda: over(NATIVE.crc32), repeat)
    print(
        f"CRC-32: zlib {size / t_zlib / 1e9:.1f} GB/s, native {size / t_native / 1e9:.1f} GB/s "
        f"({t_zlib / t_native:.1f} times)"
    )


def large_chunk() -> bytes:
    """About 1 MiB as the proxy's chunks hold 60 kB frames: a raw message of what one read brought
    (four frames), then the four frames' JSON messages, so that a payload repeats some 240 kB on."""
    rng = random.Random(2)
    out = bytearray()
    while len(out) < 1 << 20:
        payloads = [
            f'{{"positions":[{",".join(f"{rng.uniform(-2000, 2000):.3f}" for _ in range(6500))}]}}'.encode()
            for _ in range(4)
        ]
        raw = b"".join(encode(0x4832, p) for p in payloads)
        out += struct.pack("<I", len(raw)) + raw
        for p in payloads:
            out += struct.pack("<I", len(p)) + p
    return bytes(out)


def chunk_compression(repeat: int) -> None:
    chunk = large_chunk()
    compressors: list[tuple[str, Callable[[bytes], bytes]]] = [
        (f"zstd {ZSTD_LEVEL} (small-message level)", zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress),
        (f"zstd {ZSTD_LEVEL_LARGE} (large-message level)", zstandard.ZstdCompressor(level=ZSTD_LEVEL_LARGE).compress),
        ("lz4 fast (McapFile's other choice)", functools.partial(lz4.frame.compress, compression_level=-8)),
    ]
    for label, compress in compressors:
        took = best_of(functools.partial(compress, chunk), repeat)
        ratio = len(compress(chunk)) / len(chunk)
        print(f"{label} on a chunk of 60 kB messages: {len(chunk) / took / 1e9:.1f} GB/s, compressed to {ratio:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    mcap_messages(args.repeat)
    packet_headers(args.repeat)
    crc32(args.repeat)
    chunk_compression(args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
