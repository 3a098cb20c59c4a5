"""An MCAP file written chunk by chunk, with a fast path for messages.

The mcap library's ``Writer`` builds every message as a dataclass and serialises it field by
field: too slow for a recording proxy, which writes two messages per frame at the relay's full
speed (figures: docs/performance.md).  `McapFile` packs a message with one
``struct.pack`` into the chunk in progress and keeps each channel's message index as the bytes
of its record (`add_frames` packs whole runs of frames the same way in C, `native`); every
other record (header, schemas, channels, metadata, chunk and message indexes, statistics,
summary, footer) is serialised by the library's own record classes, so the file's layout is
the library's and its reader, Foxglove and the ``mcap`` CLI read it as theirs.

Chunks are compressed and written by a thread of the file's own (zstd and the file's writes
release the GIL), in the order they were closed, with every other record; the caller goes on
filling the next chunk meanwhile, at most `QUEUED` records ahead.  `flush()` returns once all
of it is in the stream (flushed), and a write error comes back from the next call.

Layout: magic, header; then, in the order registered or flushed, schema, channel and metadata
records (outside chunks, so that a channel always precedes its first message) and chunks, each
followed by the message index records of its channels; at `finish()`, data end, the summary
(schemas, channels, statistics, metadata indexes, chunk indexes), summary offsets, footer and
magic.  A file cut before `finish()` (the process killed) reads front to back up to its last
whole chunk.
"""

from __future__ import annotations

import os
import queue
import struct
import threading
import zlib
from collections.abc import Callable, Mapping
from typing import IO, Any, Final

import lz4.frame  # type: ignore[import-untyped]
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from ..native import NATIVE
from .layout import MCAP_MAGIC

_MESSAGE = struct.Struct("<BQHIQQ")  #: opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED: Final = 2 + 4 + 8 + 8
#: zstd at fast (negative) levels: its window spans a whole chunk, so a payload recorded twice (the
#: raw bytes and the JSON message) costs little the second time, where lz4's 64 KiB window misses
#: it.  Chunks of small messages (repeated keys from message to message) get a finer search than
#: chunks of large ones, where the repeat of each payload is most of what compression gains and a
#: coarse search finds it nearly as well, much faster (figures: docs/performance.md).
ZSTD_LEVEL: Final = -7
ZSTD_LEVEL_LARGE: Final = -60
LARGE_MESSAGE: Final = 4096  #: bytes per message, on average over the chunk, from which it is "large"
Compressor = Callable[[bytearray, int], bytes | bytearray]  #: (records, message count) -> compressed


def _zstd() -> Compressor:
    fine = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    coarse = zstandard.ZstdCompressor(level=ZSTD_LEVEL_LARGE).compress

    def compress(data: bytearray, messages: int) -> bytes:
        large = len(data) >= LARGE_MESSAGE * max(messages, 1)
        out: bytes = (coarse if large else fine)(data)
        return out

    return compress


#: per file: a compressor is used by one thread at a time
_COMPRESSORS: Final[dict[str, Callable[[], Compressor]]] = {
    "zstd": _zstd,
    "lz4": lambda: lambda data, messages: lz4.frame.compress(data, compression_level=-8),
    "": lambda: lambda data, messages: data,
}
_CHUNK_HEAD = struct.Struct("<BQQQQI")  #: opcode, record length, start time, end time, uncompressed size and CRC
_U32, _U64 = struct.Struct("<I"), struct.Struct("<Q")
CRC_STEP: Final = 64 << 10  #: the chunk's CRC is brought up to date every this many bytes packed
LET_GO_EVERY: Final = 16 << 20
KEEP_CACHED: Final = 32 << 20
QUEUED: Final = 4  #: chunks (or other records) waiting for the writing thread before the caller waits
#: CRC-32 of the file's records: the native one (faster than zlib's: docs/performance.md) when it is built
_crc32: Final[Callable[[bytes | bytearray | memoryview, int], int]] = zlib.crc32 if NATIVE is None else NATIVE.crc32


_INDEX_ENTRY = struct.Struct("<QQ")  #: log time, offset of the message in the chunk's records
_INDEX_HEAD = struct.Struct("<BQHI")  #: opcode, record length, channel, length of the entries


def _message_index(channel: int, entries: bytearray) -> bytes:
    """The Message Index record of one channel in a chunk (what ``MessageIndex.write`` gives, packed at once:
    the library's writes two fields per message, one call each)."""
    return _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(entries), channel, len(entries)) + entries


def chunk_head(start: int, end: int, size: int, crc: int, compression: str, compressed_size: int) -> bytes:
    """A Chunk record up to its compressed records, which follow (``compressed_size`` bytes): what the
    library's ``Chunk.write`` gives, without copying the records into the record first."""
    name = compression.encode()
    length = 8 + 8 + 8 + 4 + 4 + len(name) + 8 + compressed_size
    return (
        _CHUNK_HEAD.pack(Opcode.CHUNK, length, start, end, size, crc)
        + _U32.pack(len(name))
        + name
        + _U64.pack(compressed_size)
    )


def _serialised(*records: Any) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data


class McapFile:
    """``register_schema``/``register_channel``/``add_metadata``, ``add_message``, ``flush()``, ``finish()``."""

    def __init__(
        self, stream: IO[bytes], *, library: str, chunk_size: int = 1 << 20, compression: str = "zstd"
    ) -> None:
        if compression not in _COMPRESSORS:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSORS)}, got {compression!r}")
        self._stream = stream
        self._compression = compression
        self._compress = _COMPRESSORS[compression]()
        self.chunk_size = chunk_size
        self._offset = 0
        self._chunk_crc = 0  #: CRC of the chunk in progress up to `_crc_at`
        self._crc_at = 0
        self.let_go = 1  #: 0: not done (not a file); else 1 + how often the written part was let go of
        self._let_go_at = 0
        self._data_crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._first_time: int | None = None
        self._last_time = 0
        self._finished = False
        # the chunk in progress: its records, and per channel id its index entries (<QQ each)
        self._chunk = bytearray()
        self._index: list[bytearray | None] = [None]
        self._chunk_start = 0
        self._chunk_end = 0
        # the writing thread: it alone touches the stream, the offsets and the CRC of the data section
        self._queue: queue.Queue[Callable[[], None] | None] = queue.Queue(QUEUED)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()
        self._write(MCAP_MAGIC + _serialised(Header(profile="", library=library)))

    @property
    def pending(self) -> int:
        """Bytes of messages in the chunk in progress (not yet in the file)."""
        return len(self._chunk)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(_serialised(schema))
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int = 0, metadata: Mapping[str, str] | None = None
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels.append(channel)
        self._index.append(bytearray())
        self._write(_serialised(channel))
        return channel.id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        record = _serialised(Metadata(name=name, metadata=dict(data)))

        def write() -> None:
            self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(record), name=name))
            self._write_now(record)

        self._put(write)

    def add_message(self, channel: int, log_time: int, data: bytes | bytearray | memoryview, sequence: int = 0) -> None:
        """One message (``publish_time`` = ``log_time``) into the chunk in progress."""
        chunk = self._chunk
        index = self._index[channel]
        assert index is not None, "a message on a registered channel"
        self._times(log_time)
        index += _INDEX_ENTRY.pack(log_time, len(chunk))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel, sequence, log_time, log_time)
        chunk += data
        if len(chunk) - self._crc_at >= CRC_STEP:
            self._crc_tail()
        if len(chunk) >= self.chunk_size:
            self._finish_chunk()

    def _crc_tail(self) -> None:
        """The chunk's CRC over what was packed since the last time, while it is still in the cache
        (the writing thread would read it from memory again)."""
        chunk = self._chunk
        if self._crc_at < len(chunk):
            self._chunk_crc = _crc32(memoryview(chunk)[self._crc_at :], self._chunk_crc)
            self._crc_at = len(chunk)

    def add_frames(
        self,
        data: bytes | memoryview,
        pos: int,
        table: bytearray,
        raw_channel: int,
        max_payload: int,
        log_time: int,
        sequence: int,
    ) -> tuple[int, int, int, int]:
        """Whole valid frames of ``data`` from ``pos``, each as a message, as `add_message` would write it:
        its payload on its command's channel in ``table`` (65536 uint16), preceded by its wire bytes on
        ``raw_channel`` unless that is 0 (`native`; only when it is there).
        Returns ``(pos, count, status, command)``: where and why it stopped (not FULL: a full chunk is
        written and packing goes on)."""
        assert NATIVE is not None, "the native fast path is not built"
        total = 0
        while True:
            if not self._chunk:
                self._chunk_start = self._chunk_end = log_time
            pos, count, status, command = NATIVE.add_frames(
                data,
                pos,
                table,
                raw_channel,
                max_payload,
                log_time,
                sequence + total,
                self._chunk,
                self._index,
                self.chunk_size,
            )
            if count:
                self._times(log_time)
                if len(self._chunk) - self._crc_at >= CRC_STEP:
                    self._crc_tail()
            total += count
            if status != NATIVE.FULL:
                return pos, total, status, command
            self._finish_chunk()

    def _times(self, log_time: int) -> None:
        if not self._chunk:
            self._chunk_start = self._chunk_end = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time

    def flush(self) -> None:
        """Write the chunk in progress, if any, and flush the stream (not fsync); returns once done."""
        self._finish_chunk()
        self._put(self._stream.flush)
        self._queue.join()
        self._raise()

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer (the stream stays open); the writing thread ends."""
        if self._finished:
            return
        self._finished = True
        try:
            self._finish_chunk()
            self._put(self._write_summary)
        finally:
            self.stop()

    def stop(self) -> None:
        """End the writing thread once it has written everything handed to it (and say how it failed, if it did)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self._raise()

    # -- the writing thread ------------------------------------------------------------------

    def _put(self, op: Callable[[], None]) -> None:
        self._raise()
        self._queue.put(op)

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _run(self) -> None:
        failed = False
        while True:
            op = self._queue.get()
            try:
                if op is None:
                    return
                if not failed:
                    op()
            except BaseException as exc:  # a full disk: the caller hears of it at its next call
                failed = True
                self._error = exc
            finally:
                self._queue.task_done()

    def _write_summary(self) -> None:
        self._write_now(_serialised(DataEnd(data_section_crc=self._data_crc)))
        summary_start = self._offset
        stats = Statistics(
            message_count=self._message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._first_time or 0,
            message_end_time=self._last_time,
            channel_message_counts=dict(self._counts),
        )
        groups: list[tuple[int, list[Any]]] = [
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [stats]),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
        ]
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            if records:
                data = _serialised(*records)
                offsets.append(
                    SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary), group_length=len(data))
                )
                summary += data
        summary_offset_start = summary_start + len(summary)
        summary += _serialised(*offsets)
        head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        crc = zlib.crc32(head, zlib.crc32(summary))
        footer = _serialised(
            Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc)
        )
        self._stream.write(bytes(summary) + footer + MCAP_MAGIC)
        self._stream.flush()

    def _write(self, data: bytes) -> None:
        self._put(lambda: self._write_now(data))

    def _let_go(self) -> None:
        """Every `LET_GO_EVERY` bytes, ask the kernel to write back and drop from its page cache what
        was written more than `KEEP_CACHED` bytes ago: a long recording then reuses a few MiB of
        cache instead of filling memory, where every page is a new one to allocate (on this machine
        the file's writes took a quarter more CPU after a gigabyte without it).  Each range is asked
        twice, `LET_GO_EVERY` apart: the first starts its writeback, the second drops it, clean by
        then.  Files only: on a pipe, or where the call does not exist, it is not tried again."""
        if not self.let_go or self._offset - self._let_go_at < LET_GO_EVERY:
            return
        self._let_go_at = self._offset
        end = self._offset - KEEP_CACHED
        if end <= 0:
            return
        start = max(0, end - 2 * LET_GO_EVERY)
        try:
            os.posix_fadvise(self._stream.fileno(), start, end - start, os.POSIX_FADV_DONTNEED)
        except (AttributeError, OSError, ValueError):
            self.let_go = 0
            return
        self.let_go += 1

    def _write_now(self, *pieces: bytes | bytearray) -> None:
        for data in pieces:
            self._stream.write(data)
            self._data_crc = _crc32(data, self._data_crc)
            self._offset += len(data)

    def _finish_chunk(self) -> None:
        """Close the chunk in progress: counted here, compressed and written by the writing thread."""
        data, index = self._chunk, self._index
        if not data:
            return
        start, end = self._chunk_start, self._chunk_end
        messages = 0
        for channel, entries in enumerate(index):
            if entries:
                count = len(entries) // _INDEX_ENTRY.size
                self._counts[channel] = self._counts.get(channel, 0) + count
                messages += count
        self._message_count += messages
        if self._first_time is None or start < self._first_time:
            self._first_time = start
        self._last_time = max(self._last_time, end)
        self._crc_tail()
        crc = self._chunk_crc
        self._chunk = bytearray()
        self._chunk_crc = self._crc_at = 0
        self._index = [None] + [bytearray() for _ in self._channels]
        self._put(lambda: self._write_chunk(data, index, start, end, messages, crc))

    def _write_chunk(
        self, data: bytearray, index: list[bytearray | None], start: int, end: int, messages: int, crc: int
    ) -> None:
        compression = self._compression
        compressed = self._compress(data, messages)
        head = chunk_head(start, end, len(data), crc, compression, len(compressed))
        chunk_offset = self._offset
        chunk_length = len(head) + len(compressed)
        indexes = []
        offsets = {}
        position = chunk_offset + chunk_length
        for channel, entries in enumerate(index):
            if entries:
                record = _message_index(channel, entries)
                offsets[channel] = position
                position += len(record)
                indexes.append(record)
        self._write_now(head, compressed, b"".join(indexes))
        self._let_go()
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=chunk_offset,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=position - chunk_offset - chunk_length,
                compression=compression,
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
