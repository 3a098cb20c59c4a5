"""Hostile input: seed files of every kind the readers take, byte mutations of them, and crafted bombs.

The seeds are one short session (requests, replies, garbage on the wire, a close) written the ways
proto-probe meets it: MCAP of frames (zstd, lz4, several small chunks), a proxy's MCAP of raw chunks,
pcap, pcapng and a gzipped pcap.  `mutate` applies random byte mutations (flip, set, insert, delete,
splice, a length field overwritten with an interesting value, a cut); `remix_chunk` mutates the records
inside an MCAP chunk and packs them again with a valid CRC, so that mutations reach past the chunk's CRC
into the reader's documents.  The fuzz tests (tests/test_hostile_fuzz.py) and bench/fuzz_campaign.py
share them.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Attachment, Chunk, Footer, Header, Metadata

from proto_probe.native import json_valid
from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.writer import McapWriter
from proto_probe.trace.observer import Observer
from proto_probe.trace.records import Direction
from proto_probe.wire.frame import encode
from tests.helpers.cli import REPO, SRC
from tests.helpers.pcapbuild import Capture, write
from tests.helpers.traces import ident, payload

MAGIC: Final = b"\x89MCAP0\r\n"
T0: Final = 1765600000.0
C2S, S2C = Direction.C2S, Direction.S2C
#: values a length field is overwritten with: the edges of every width, and "about the file's size"
INTERESTING: Final = (0, 1, 7, 8, 9, 0x7F, 0x80, 0xFF, 0xFFFF, 0x10000, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 32, 1 << 63, -1)


def session() -> list[tuple[Direction, bytes]]:
    """The bytes of a short session, one direction's piece at a time, as a proxy reads them."""
    out: list[tuple[Direction, bytes]] = []
    for request, reply in ((0x4802, 0x4803), (0x4807, 0x4808), (0x4810, 0x3C02), (0x7266, 0x7267)):
        out.append((C2S, encode(request, json.dumps(ident()).encode())))
        out.append((S2C, encode(reply, json.dumps(payload(reply)).encode())))
    out.append((C2S, b"\xde\xad" + encode(0x4811, json.dumps(ident(posNum=1)).encode())[:9]))  # garbage, a cut frame
    out.append((C2S, encode(0x4811, b'{"robot":1,')))  # a payload that is not JSON
    return out


#: payloads that are findings, never crashes: a nesting bomb as deep as a frame holds (100,000 levels do not
#: fit in the 16-bit length), a number of 5000 digits and 1e400 (beyond a double), in a frame each
NESTING_BOMB: Final = b"[" * 32767 + b"]" * 32767
HUGE_INTEGER: Final = b'{"robot":1,"conveyor":' + b"9" * 5000 + b"}"
HUGE_FLOAT: Final = b'{"robot":1,"conveyor":1e400}'
OPEN_NESTING: Final = b"[" * 65535  #: never closed: the longest payload there is, all nesting


def payload_bombs() -> list[tuple[Direction, bytes]]:
    """Frames of the payloads above, each answered by a reply, as a client could send them."""
    reply = encode(0x4803, json.dumps(payload(0x4803)).encode())
    out: list[tuple[Direction, bytes]] = []
    for body in (NESTING_BOMB, HUGE_INTEGER, HUGE_FLOAT, OPEN_NESTING):
        out += [(C2S, encode(0x4802, body)), (S2C, reply)]
    return out


def write_seeds(directory: Path) -> dict[str, Path]:
    """Every seed file, by name, written into ``directory``."""
    profile = load_profile()
    directory.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name, compression, raw, pieces in (
        ("frames", "zstd", False, session()),
        ("frames-lz4", "lz4", False, session()),
        ("proxy", "zstd", True, session()),
        ("payloads", "zstd", True, payload_bombs()),
    ):
        path = directory / f"{name}.mcap"
        # a fixed start and chunks cut by size alone: the same bytes in every run (a campaign is reproducible)
        writer = McapWriter(
            path,
            profile,
            chunk_size=700,
            compression=compression,
            raw_chunks=raw,
            start_time=T0,
            flush_interval=math.inf,
        )
        with writer as w:
            observer = Observer([w.add], profile.max_payload, certainly_json=json_valid)
            observer.open(T0, 1, "127.0.0.1:40000")
            for i, (direction, data) in enumerate(pieces):
                t = T0 + 0.01 * (i + 1)
                if raw:
                    w.add_raw(t, 1, direction, data, observer.seq)
                observer.data(t, 1, direction, data)
            observer.close(T0 + 1, 1, "closed")
        paths[name] = path
    capture = Capture()
    tcp = capture.session().handshake()
    for direction, data in session():
        tcp.send(tcp.c if direction is C2S else tcp.s, data)
    tcp.fin(tcp.c)
    tcp.fin(tcp.s)
    paths["pcap"] = capture.write(directory / "session.pcap")
    paths["pcapng"] = write(directory / "session.pcapng", capture.packets, pcapng=True)
    gz = directory / "session.pcap.gz"
    gz.write_bytes(gzip.compress(paths["pcap"].read_bytes(), mtime=0))
    paths["pcap.gz"] = gz
    bombs = Capture()
    tcp = bombs.session().handshake()
    for direction, data in payload_bombs():
        for at in range(0, len(data), 1400):  # segments of an Ethernet MTU
            tcp.send(tcp.c if direction is C2S else tcp.s, data[at : at + 1400])
    paths["payloads.pcap"] = bombs.write(directory / "payloads.pcap")
    return paths


# -- mutations ---------------------------------------------------------------------------------------------


def _length_field(data: bytearray, rng: random.Random) -> None:
    """Overwrite 1, 2, 4 or 8 bytes (either byte order) with an interesting value or one near the size."""
    width = rng.choice((1, 2, 4, 8))
    if len(data) < width:
        return
    value = rng.choice((*INTERESTING, len(data), len(data) - rng.randrange(64), rng.getrandbits(8 * width)))
    value &= (1 << (8 * width)) - 1
    pos = rng.randrange(len(data) - width + 1)
    data[pos : pos + width] = value.to_bytes(width, rng.choice(("little", "big")))


def mutate(data: bytes, rng: random.Random, others: list[bytes] | None = None, rounds: int = 0) -> bytes:
    """``data`` with 1 to 4 random mutations (``rounds``: exactly that many), ``others`` to splice from."""
    out = bytearray(data)
    for _ in range(rounds or rng.randint(1, 4)):
        op = rng.randrange(8)
        pos = rng.randrange(len(out) + 1)
        if op == 0 and out:  # flip a bit
            i = rng.randrange(len(out))
            out[i] ^= 1 << rng.randrange(8)
        elif op == 1 and out:  # set a byte
            out[rng.randrange(len(out))] = rng.choice((0, 0xFF, 0x7F, 0x80, rng.randrange(256)))
        elif op == 2:  # insert bytes
            out[pos:pos] = rng.randbytes(rng.choice((1, 2, 4, 8, rng.randrange(200))))
        elif op == 3 and out:  # delete a range
            del out[pos : pos + rng.choice((1, 2, 4, 8, rng.randrange(200)))]
        elif op == 4 and others:  # splice a piece of another seed (or of itself)
            other = rng.choice(others)
            start = rng.randrange(len(other))
            out[pos : pos + rng.randrange(64)] = other[start : start + rng.randrange(1, 400)]
        elif op == 5:
            _length_field(out, rng)
        elif op == 6 and out:  # cut off
            del out[rng.randrange(len(out)) :]
        elif op == 7 and len(out) > 8:  # duplicate a range
            start = rng.randrange(len(out) - 1)
            out[pos:pos] = out[start : start + rng.randrange(1, 300)]
    return bytes(out)


_CHUNK_FIELDS = struct.Struct("<QQQI")


def _built(builder: RecordBuilder) -> bytes:
    """The bytes of the records written to ``builder`` so far (the library's ``end`` is untyped)."""
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data


def chunks_of(data: bytes) -> list[tuple[int, int]]:
    """(offset, end) of every top-level Chunk record of an MCAP file of ours (front to back, no checks)."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        if opcode == 0x06:
            out.append((pos, end))
        pos = end
    return out


def remix_chunk(data: bytes, rng: random.Random) -> bytes:
    """An MCAP file of ours with the records of one chunk mutated, recompressed (zstd) and their CRC made valid."""
    chunks = chunks_of(data)
    if not chunks:
        return mutate(data, rng)
    start, end = rng.choice(chunks)
    body = data[start + 9 : end]
    name_len = struct.unpack_from("<I", body, _CHUNK_FIELDS.size)[0]
    compression = body[_CHUNK_FIELDS.size + 4 : _CHUNK_FIELDS.size + 4 + name_len].decode()
    compressed = body[_CHUNK_FIELDS.size + 4 + name_len + 8 :]
    if compression == "zstd":
        records = zstandard.ZstdDecompressor().decompress(compressed)
    elif compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        records = lz4.frame.decompress(compressed)
    else:
        records = compressed
    records = mutate(records, rng)
    b = RecordBuilder()
    packed = zstandard.compress(records)
    Chunk(
        message_start_time=0,
        message_end_time=0,
        uncompressed_size=len(records),
        uncompressed_crc=zlib.crc32(records),
        compression="zstd",
        data=packed,
    ).write(b)
    return data[:start] + _built(b) + data[end:]


# -- crafted files -----------------------------------------------------------------------------------------


def zeros_zstd(size: int) -> bytes:
    """A zstd frame of ``size`` zeros, compressed in steps (the zeros are never all in memory)."""
    compressor = zstandard.ZstdCompressor(level=1).compressobj(size=size)
    step = bytes(1 << 20)
    parts = [compressor.compress(step[: min(len(step), size - done)]) for done in range(0, size, len(step))]
    return b"".join(parts) + compressor.flush()


def mcap_file(*records: Any, finished: bool = False) -> bytes:
    """An MCAP file of a Header and ``records`` (mcap library records or raw bytes), with a footer if ``finished``."""
    b = RecordBuilder()
    Header(profile="", library="hostile").write(b)
    out = MAGIC + _built(b)
    for record in records:
        if isinstance(record, bytes):
            out += record
        else:
            record.write(b)
            out += _built(b)
    if finished:
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
        out += _built(b) + MAGIC
    return out


def chunk(records: bytes, *, claim: int | None = None, compression: str = "zstd", crc: int = 0) -> Chunk:
    """A Chunk of ``records`` (compressed as named) claiming ``claim`` bytes uncompressed (default: the truth)."""
    if compression == "zstd":
        data = zstandard.compress(records)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.compress(records)
    else:
        data = records
    size = len(records) if claim is None else claim
    return Chunk(
        message_start_time=0,
        message_end_time=0,
        uncompressed_size=size,
        uncompressed_crc=crc,
        compression=compression,
        data=data,
    )


def bomb(claim: int) -> bytes:
    """The issue's bomb: one zstd chunk of ``claim`` zeros, claiming (truthfully) that size."""
    return mcap_file(chunk(b"", claim=claim, compression="") if claim == 0 else _zeros_chunk(claim), finished=True)


def _zeros_chunk(claim: int) -> Chunk:
    return Chunk(
        message_start_time=0,
        message_end_time=0,
        uncompressed_size=claim,
        uncompressed_crc=0,
        compression="zstd",
        data=zeros_zstd(claim),
    )


def attachment(name: str, data: bytes = b"x") -> Attachment:
    return Attachment(log_time=0, create_time=0, name=name, media_type="text/plain", data=data)


def metadata(name: str, values: dict[str, str]) -> Metadata:
    return Metadata(name=name, metadata=values)


# -- a bounded run of the command line ---------------------------------------------------------------------


@dataclass(frozen=True)
class Bounded:
    """How one ``proto-probe`` process ended: exit code (-9: killed at the bound), output, seconds, peak RSS."""

    returncode: int
    stdout: str
    stderr: str
    seconds: float
    max_rss_mb: float


#: runs ``python -m proto_probe ARGS`` and, at its exit, writes the process's VmHWM (kB) to $PROTO_PROBE_TEST_HWM:
#: the peak of its own program only (a forked child's ru_maxrss also counts the parent's pages before exec, so
#: a big test worker would be measured instead of the command)
_HWM_WRAPPER: Final = """
import atexit, os, runpy, sys
def _hwm():
    with open("/proc/self/status") as status, open(os.environ["PROTO_PROBE_TEST_HWM"], "w") as out:
        out.write(next(line.split()[1] for line in status if line.startswith("VmHWM:")))
atexit.register(_hwm)
sys.argv = ["proto-probe", *sys.argv[1:]]
runpy.run_module("proto_probe", run_name="__main__", alter_sys=True)
"""


def run_bounded(*args: str, timeout: float = 60) -> Bounded:
    """``proto-probe ARGS...`` as a process of its own, killed after ``timeout`` seconds (an upper bound, not a
    pause), with its own peak RSS (its VmHWM at exit; `os.wait4`'s ru_maxrss when it was killed)."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    env.pop("PROTO_PROBE_DEBUG", None)
    with (
        tempfile.TemporaryFile("w+") as out,
        tempfile.TemporaryFile("w+") as err,
        tempfile.NamedTemporaryFile("r", suffix=".hwm") as hwm,
    ):
        env["PROTO_PROBE_TEST_HWM"] = hwm.name
        start = time.monotonic()
        proc = subprocess.Popen([sys.executable, "-c", _HWM_WRAPPER, *args], stdout=out, stderr=err, env=env, cwd=REPO)
        watchdog = threading.Timer(timeout, proc.kill)
        watchdog.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            watchdog.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
        seconds = time.monotonic() - start
        out.seek(0)
        err.seek(0)
        peak = hwm.read().strip()
        rss_mb = int(peak) / 1024 if peak.isdigit() else usage.ru_maxrss / 1024
        return Bounded(proc.returncode, out.read(), err.read(), seconds, rss_mb)
