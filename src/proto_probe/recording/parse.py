"""MCAP records read front to back from a file that may be cut off, damaged or hostile, every length checked.

The mcap library's readers believe a file's lengths: a chunk that claims 512 MiB of zeros is
decompressed whole (the size it claims allocated at once) and its zeros read as some 60 million
empty records of an unknown kind, for minutes.  `Scan` believes nothing it cannot check:

- the file starts with the MCAP magic and a Header record; a record's opcode is one of the
  format's (0x01-0x0F) or a private one (0x80-0xFF): 0x00 and 0x10-0x7F are no record;
- a record is at least as long as its fixed fields, at most what is left of the file (or of
  its chunk), and a record read into memory at most `MAX_RECORD` bytes; every length prefix
  inside it (strings, maps, byte fields) stays inside it;
- a chunk holds only schemas, channels and messages; it claims at most `MAX_CHUNK` bytes
  uncompressed and at most what its compression can produce from its compressed bytes
  (`MAX_RATIO`: zstd 32768 times, lz4 256, none 1); it is decompressed with its
  claim as the bound on output (zstd's stream reader, lz4's frame decompressor with a maximum
  length), must hold exactly what it claims and match its CRC;
- more than `MAX_EMPTY_RUN` zero-length records in a row (only private records may be empty)
  are an error, not a loop;
- attachments, indexes, statistics and summary offsets are skipped by their length, never
  followed by the offsets they hold; the footer's offsets must point inside the file, and the
  magic must follow it.

What breaks a rule raises `Damaged` (where, and what was expected): the reader makes it one line
and exit 2.  A file that just ends (inside a record, or before its footer) is what a recording
killed while writing leaves: `Scan.truncated` says so and what was read stands, unless the file
ends with the magic (it was finished, so a record running past its end is damage).  Nothing
here writes anything or takes a path from the file: names of metadata and attachments are data.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Final, NamedTuple

import lz4.frame  # type: ignore[import-untyped]
import zstandard
from mcap.opcode import Opcode

from .layout import MCAP_MAGIC

MAX_CHUNK: Final = 64 << 20  #: bytes a chunk may hold uncompressed (our writer's are 1 MiB; the mcap CLI's 4 MiB)
#: the most a chunk's records can expand, by compression: zstd's best is a 4-byte block of one repeated byte
#: (128 KiB, 32768 times), lz4's a match whose length grows by 255 per byte; a recording of ours compresses 2 to
#: 9 times, but one of a peer sending zeros does come near those bounds (docs/reliability/hostile-input.md)
MAX_RATIO: Final[dict[str, int]] = {"zstd": 1 << 15, "lz4": 256, "": 1}
MAX_RECORD: Final = MAX_CHUNK + (1 << 20)  #: bytes of a record read into memory (a chunk with its fields)
MAX_EMPTY_RUN: Final = 64  #: zero-length records in a row that are still believed

#: the shortest body of each record of the format: the bytes of its fixed fields and length prefixes
MIN_BODY: Final[dict[int, int]] = {
    Opcode.HEADER: 8,
    Opcode.FOOTER: 20,
    Opcode.SCHEMA: 14,
    Opcode.CHANNEL: 16,
    Opcode.MESSAGE: 22,
    Opcode.CHUNK: 40,
    Opcode.MESSAGE_INDEX: 6,
    Opcode.CHUNK_INDEX: 64,
    Opcode.ATTACHMENT: 36,
    Opcode.ATTACHMENT_INDEX: 48,
    Opcode.STATISTICS: 46,
    Opcode.METADATA: 8,
    Opcode.METADATA_INDEX: 20,
    Opcode.SUMMARY_OFFSET: 17,
    Opcode.DATA_END: 4,
}
PRIVATE: Final = 0x80  #: opcodes from here on are private records: skipped
#: the records read into memory; every other one is skipped by its length
_READ: Final = frozenset({Opcode.HEADER, Opcode.FOOTER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA})
_IN_CHUNK: Final = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})
_HEAD: Final = struct.Struct("<BQ")  #: opcode, record length
_MESSAGE: Final = struct.Struct("<HIQQ")  #: channel, sequence, log time, publish time
_CHUNK: Final = struct.Struct("<QQQI")  #: start time, end time, uncompressed size, uncompressed CRC
_FOOTER: Final = struct.Struct("<QQI")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_DECOMPRESS_STEP: Final = 1 << 20


class Damaged(Exception):
    """A file that breaks the format where it can be checked: ``offset`` (of the record) and ``reason``."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(f"at byte {offset}: {reason}")
        self.offset = offset
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Channel:
    """A Channel record: what a message's channel id stands for."""

    id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


class Message(NamedTuple):
    """A Message record (its publish time, always its log time in ours, is not kept)."""

    channel_id: int
    sequence: int
    log_time: int
    data: bytes


class Metadata(NamedTuple):
    """A Metadata record: a name and its string map (data, never a path)."""

    name: str
    metadata: dict[str, str]


class ChunkStart(NamedTuple):
    """A chunk is next (yielded before it is decompressed: a reader that wants none stops here)."""

    offset: int


Item = Channel | Message | Metadata | ChunkStart


class _Body:
    """One record's body, read field by field, every length prefix checked against what is left."""

    __slots__ = ("buf", "end", "offset", "pos")

    def __init__(self, buf: bytes | memoryview, pos: int, end: int, offset: int) -> None:
        self.buf, self.pos, self.end, self.offset = buf, pos, end, offset

    def take(self, n: int, what: str) -> memoryview | bytes:
        if n > self.end - self.pos:
            raise Damaged(self.offset, f"{what} of {n} bytes runs past the end of its record")
        piece = self.buf[self.pos : self.pos + n]
        self.pos += n
        return piece

    def u16(self) -> int:
        value: int = _U16.unpack(self.take(2, "a field"))[0]
        return value

    def u32(self) -> int:
        value: int = _U32.unpack(self.take(4, "a field"))[0]
        return value

    def u64(self) -> int:
        value: int = _U64.unpack(self.take(8, "a field"))[0]
        return value

    def text(self, what: str) -> str:
        raw = self.take(self.u32(), what)
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError:
            raise Damaged(self.offset, f"{what} is not UTF-8") from None

    def string_map(self, what: str) -> dict[str, str]:
        n = self.u32()
        start = self.pos
        self.take(n, what)
        inner = _Body(self.buf, start, start + n, self.offset)
        out: dict[str, str] = {}
        while inner.pos < inner.end:
            key = inner.text(f"a key of {what}")
            out[key] = inner.text(f"a value of {what}")
        return out


def _channel(body: _Body) -> Channel:
    channel_id = body.u16()
    body.u16()  # schema id: the reader knows its topics by name
    topic = body.text("a channel's topic")
    encoding = body.text("a channel's message encoding")
    return Channel(channel_id, topic, encoding, body.string_map("a channel's metadata"))


def _check_length(opcode: int, length: int, room: int, offset: int, where: str) -> None:
    if opcode == 0 or Opcode.DATA_END < opcode < PRIVATE:
        raise Damaged(offset, f"expected a record's opcode (0x01-0x0F or private 0x80-0xFF), got {opcode:#04x}")
    least = MIN_BODY.get(opcode, 0)
    if length < least:
        raise Damaged(offset, f"record {opcode:#04x} of {length} bytes: expected at least {least}")
    if length > room:
        raise Damaged(offset, f"record {opcode:#04x} of {length} bytes runs past the end of its {where}")


class Scan:
    """The records of one MCAP file, front to back (`items()`), with what it found out on the way."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        f.seek(0, 2)
        self.size = f.tell()  #: the file's size, the bound of every length
        f.seek(0)
        #: the file ends with the magic: it was finished, so running past its end is damage, not a cut
        self.finished = False
        if self.size >= 2 * len(MCAP_MAGIC):
            f.seek(self.size - len(MCAP_MAGIC))
            self.finished = f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
            f.seek(0)
        self.truncated = False  #: the file ended before its footer (a recording killed while writing)
        self.records = 0  #: records read so far (an empty or foreign file has none)
        self._empty_run = 0

    def items(self) -> Iterator[Item]:
        """Channels, messages (in and out of chunks), metadata and a `ChunkStart` before each chunk.
        Raises `Damaged`; returns at the footer, or early (``truncated``) where the file is cut off."""
        f, size = self._f, self.size
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise Damaged(0, "expected the MCAP magic 89 4d 43 41 50 30 0d 0a")
        offset = len(MCAP_MAGIC)
        while True:
            head = f.read(_HEAD.size)
            if len(head) < _HEAD.size:
                return self._cut(offset, "before its footer")
            opcode, length = _HEAD.unpack(head)
            room = size - offset - _HEAD.size
            if length > room and not self.finished and opcode in MIN_BODY and length <= MAX_RECORD:
                return self._cut(offset, "inside a record")
            _check_length(opcode, length, room, offset, "file")
            if self.records == 0 and opcode != Opcode.HEADER:
                raise Damaged(offset, f"expected the Header record first, got record {opcode:#04x}")
            self.records += 1
            self._count_empty(length, offset)
            body_at = offset + _HEAD.size
            if opcode == Opcode.CHUNK:
                if length > MAX_RECORD:
                    raise Damaged(offset, f"a chunk of {length} bytes: expected at most {MAX_RECORD}")
                yield ChunkStart(offset)
                yield from self._chunk(memoryview(f.read(length)), offset)
            elif opcode in _READ:
                if length > MAX_RECORD:
                    raise Damaged(offset, f"record {opcode:#04x} of {length} bytes: expected at most {MAX_RECORD}")
                buf = f.read(length)
                body = _Body(buf, 0, length, offset)
                if opcode == Opcode.CHANNEL:
                    yield _channel(body)
                elif opcode == Opcode.MESSAGE:
                    channel, sequence, log_time, _ = _MESSAGE.unpack_from(buf, 0)
                    yield Message(channel, sequence, log_time, buf[_MESSAGE.size :])
                elif opcode == Opcode.METADATA:
                    name = body.text("a metadata name")
                    yield Metadata(name, body.string_map("metadata"))
                elif opcode == Opcode.SCHEMA:
                    body.u16()
                    body.text("a schema's name")
                    body.text("a schema's encoding")
                    body.take(body.u32(), "a schema's data")
                elif opcode == Opcode.HEADER:
                    body.text("the header's profile")
                    body.text("the header's library")
                elif opcode == Opcode.FOOTER:
                    self._footer(buf, offset, body_at + length)
                    return
            else:
                f.seek(length, 1)
            offset = body_at + length

    def _cut(self, offset: int, where: str) -> None:
        if self.finished:
            raise Damaged(offset, f"the file ends {where}, though it ends with the magic of a finished file")
        self.truncated = True

    def _count_empty(self, length: int, offset: int) -> None:
        if length:
            self._empty_run = 0
            return
        self._empty_run += 1
        if self._empty_run > MAX_EMPTY_RUN:
            raise Damaged(offset, f"more than {MAX_EMPTY_RUN} empty records in a row")

    def _footer(self, buf: bytes, offset: int, end: int) -> None:
        summary_start, summary_offset_start, _ = _FOOTER.unpack_from(buf, 0)
        if summary_start > offset or summary_offset_start > offset:
            raise Damaged(
                offset,
                f"the footer points past itself (summary at {summary_start}, offsets at "
                f"{summary_offset_start}, footer at {offset})",
            )
        if summary_offset_start and summary_offset_start < summary_start:
            raise Damaged(offset, "the footer's summary offsets start before its summary")
        self._f.seek(end)
        if self._f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise Damaged(end, "expected the MCAP magic after the footer")

    def _chunk(self, buf: memoryview, offset: int) -> Iterator[Channel | Message]:
        body = _Body(buf, 0, len(buf), offset)
        _, _, size, crc = _CHUNK.unpack(body.take(_CHUNK.size, "a chunk's fields"))
        compression = body.text("a chunk's compression")
        data = body.take(body.u64(), "a chunk's records")
        records = _decompressed(compression, data, size, offset)
        if crc and zlib.crc32(records) != crc:
            raise Damaged(offset, f"chunk CRC mismatch: expected {crc:#010x}, got {zlib.crc32(records):#010x}")
        view = memoryview(records)
        pos, end = 0, len(records)
        unpack_head, unpack_message = _HEAD.unpack_from, _MESSAGE.unpack_from
        while pos < end:
            if end - pos < _HEAD.size:
                raise Damaged(offset, f"a chunk's records end inside a record header ({end - pos} bytes left)")
            opcode, length = unpack_head(view, pos)
            start = pos + _HEAD.size
            if opcode == Opcode.MESSAGE and 22 <= length <= end - start:  # the common case, checked as below
                channel, sequence, log_time, _ = unpack_message(view, start)
                yield Message(channel, sequence, log_time, bytes(view[start + 22 : start + length]))
                self._empty_run = 0
                pos = start + length
                continue
            _check_length(opcode, length, end - start, offset, "chunk")
            if opcode not in _IN_CHUNK and opcode < PRIVATE:
                raise Damaged(offset, f"record {opcode:#04x} inside a chunk: expected a schema, channel or message")
            self._count_empty(length, offset)
            if opcode == Opcode.CHANNEL:
                yield _channel(_Body(view, start, start + length, offset))
            pos = start + length


def _decompressed(compression: str, data: bytes | memoryview, size: int, offset: int) -> bytes | bytearray:
    """A chunk's records, decompressed with the size it claims as the bound: never more is produced."""
    if size > MAX_CHUNK:
        raise Damaged(offset, f"a chunk claims {size} bytes uncompressed: expected at most {MAX_CHUNK}")
    ratio = MAX_RATIO.get(compression)
    if ratio is None:
        raise Damaged(offset, f"a chunk compressed with {compression!r}: expected zstd, lz4 or none")
    if size > ratio * len(data):
        raise Damaged(
            offset,
            f"a chunk claims {size} bytes uncompressed from {len(data)} ({compression or 'uncompressed'}): "
            f"expected at most {ratio} times as many",
        )
    try:
        if compression == "":
            out: bytes | bytearray = bytes(data)
        elif compression == "zstd":
            out = bytearray(size + 1)
            view, got = memoryview(out), 0
            with zstandard.ZstdDecompressor().stream_reader(bytes(data), read_across_frames=True) as reader:
                while got <= size:
                    n = reader.readinto(view[got : got + _DECOMPRESS_STEP])
                    if not n:
                        break
                    got += n
            view.release()
            del out[got:]
        else:
            out = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data), max_length=size + 1)
    except (zstandard.ZstdError, RuntimeError, ValueError) as exc:
        raise Damaged(offset, f"a chunk does not decompress ({exc})") from None
    if len(out) != size:
        more = "more than" if len(out) > size else f"{len(out)} bytes, not"
        raise Damaged(offset, f"a chunk holds {more} the {size} bytes it claims")
    return out
