"""The MCAP writer of sessions: records in, a recording out (its layout: `recording.layout`), written by
the proxy and by certify, read back by `recording.reader`.

Crash safety: the chunk in progress is closed and written at least every ``flush_interval``
seconds (`add()` checks, and a caller with idle periods calls `flush_if_due()` on a timer), so
a process killed with SIGKILL loses at most that much traffic.  `reader.read_mcap` reads a file
without summary (killed while recording) up to its last whole record and warns.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Final

from .. import __version__
from ..errors import UsageError
from ..native import NATIVE
from ..protocol.catalog import Profile, hexword
from ..trace.marks import Deliberate
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError, Frame, PayloadError, json_bytes, wire_bytes
from .chunked import McapFile
from .layout import (
    CONNECTIONS_TOPIC,
    DELIBERATE_SCHEMA,
    DELIBERATE_SCHEMA_NAME,
    DELIBERATE_TOPIC,
    ERROR_SCHEMA,
    ERROR_SCHEMA_NAME,
    ERRORS_TOPIC,
    EVENT_SCHEMA,
    EVENT_SCHEMA_NAME,
    JSON_ENCODING,
    METADATA_NAME,
    RAW_CHUNKS,
    RAW_ENCODING,
    RAW_LAYOUT,
    SCHEMA_ENCODING,
    frame_topic,
    raw_topic,
    to_ns,
)

_CHANNEL: Final = -1 if NATIVE is None else NATIVE.CHANNEL


def _json(value: object) -> bytes:
    """A document of the recording as JSON (a recording writes what it is given: NaN too, as Python spells it)."""
    return json_bytes(value, nan="write")


class McapWriter:
    """Records in, an MCAP file out; ``.add(record)``, ``.close()``, or use it as a context manager."""

    def __init__(
        self,
        path: str | Path,
        profile: Profile,
        metadata: Mapping[str, str] | None = None,
        *,
        flush_interval: float = 0.5,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        stream: IO[bytes] | None = None,
        raw_chunks: bool = False,
        start_time: float | None = None,
    ) -> None:
        """``start_time``: the recording's start in seconds since the epoch (its metadata), default now;
        with a fixed one and ``flush_interval=math.inf`` (chunks cut by size alone) the file's bytes
        are a function of what is written (the fuzz seeds, reproducible from run to run)."""
        self.path = Path(path)
        self.profile = profile
        self.flush_interval = flush_interval
        self.raw_chunks = raw_chunks  #: the caller writes the raw topics with `add_raw`, chunk by chunk
        if stream is None:
            stream = open_recording(self.path)
        self._file = stream
        self._writer = McapFile(
            self._file, library=f"proto-probe {__version__}", chunk_size=chunk_size, compression=compression
        )
        start_ns = time.time_ns() if start_time is None else round(start_time * 1e9)
        self.started = start_ns / 1e9
        self.metadata = {
            "tool": "proto-probe",
            "version": __version__,
            "profile": profile.name,
            "start_time": datetime.fromtimestamp(self.started, UTC).isoformat(),
            "start_time_ns": str(start_ns),
            **(metadata or {}),
        }
        if raw_chunks:
            self.metadata[RAW_LAYOUT] = RAW_CHUNKS
        self._writer.add_metadata(METADATA_NAME, dict(self.metadata))
        w = self._writer
        self._errors = w.register_channel(
            ERRORS_TOPIC, JSON_ENCODING, w.register_schema(ERROR_SCHEMA_NAME, SCHEMA_ENCODING, _json(ERROR_SCHEMA))
        )
        self._events = w.register_channel(
            CONNECTIONS_TOPIC, JSON_ENCODING, w.register_schema(EVENT_SCHEMA_NAME, SCHEMA_ENCODING, _json(EVENT_SCHEMA))
        )
        self._deliberate = 0  #: its channel, registered with the first mark
        self._schemas: dict[int, int] = {}
        self._frames: dict[tuple[Direction, int], int] = {}
        self._raw: dict[tuple[int, Direction], int] = {}
        self._frame_channels: dict[tuple[int, Direction | None, int], tuple[int, int]] = {}
        #: per direction, command word -> its JSON channel (uint16 each, 0: none yet), for `add_frames`
        self._tables = {d: bytearray(65536 * 2) for d in Direction}
        self._dirty = False
        self._last_flush = time.monotonic()
        self.count = 0
        self._closed = False
        self.flush()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add(self, record: Record) -> None:
        ns = to_ns(record.t)
        seq = record.seq & 0xFFFFFFFF
        item = record.item
        add = self._writer.add_message
        if type(item) is Frame:  # the common case first
            key = (record.conn, record.dir, item.command)
            channels = self._frame_channels.get(key) or self._channels_of(key)
            add(channels[0], ns, item.payload or b"{}", seq)
            if channels[1]:
                add(channels[1], ns, wire_bytes(item.command, item.payload), seq)
        elif isinstance(item, ConnEvent):
            add(
                self._events,
                ns,
                _json(
                    {
                        "seq": record.seq,
                        "conn": record.conn,
                        "dir": None if record.dir is None else str(record.dir),
                        "event": item.kind,
                        "detail": item.detail,
                        "missing": item.missing,
                    }
                ),
                seq,
            )
        else:
            assert record.dir is not None and isinstance(item, DecodeError), "an error belongs to a direction"
            command = item.command if isinstance(item, PayloadError) else None
            add(
                self._errors,
                ns,
                _json(
                    {
                        "seq": record.seq,
                        "conn": record.conn,
                        "dir": str(record.dir),
                        "kind": item.kind,
                        "error": item.message,
                        "offset": item.offset,
                        "expected": item.expected,
                        "actual": item.actual,
                        "command": None if command is None else hexword(command),
                        "raw": item.raw.hex(),
                    }
                ),
                seq,
            )
            if not self.raw_chunks:
                add(self._raw_channel(record.conn, record.dir), ns, item.raw, seq)
        self.count += 1
        self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def add_deliberate(self, t: float, mark: Deliberate) -> None:
        """Mark records certify broke on purpose (after them: ``t`` no earlier than theirs)."""
        if not self._deliberate:
            w = self._writer
            self._deliberate = w.register_channel(
                DELIBERATE_TOPIC,
                JSON_ENCODING,
                w.register_schema(DELIBERATE_SCHEMA_NAME, SCHEMA_ENCODING, _json(DELIBERATE_SCHEMA)),
            )
        self._writer.add_message(self._deliberate, to_ns(t), _json(mark.to_json()), 0)
        self._dirty = True

    def add_frames(
        self, t: float, direction: Direction, data: bytes | memoryview, pos: int, seq: int, max_payload: int
    ) -> tuple[int, int, int, int]:
        """Whole valid frames of one direction's ``data`` from ``pos`` (``raw_chunks`` recordings only: their
        bytes are recorded with `add_raw`), recorded as `add` records them, numbered from ``seq`` (the
        native fast path: only when it is there).  Returns
        ``(pos, count, status, command)``: how far it got, how many frames it recorded and why it
        stopped there (`native`'s status; never CHANNEL)."""
        assert self.raw_chunks, "frames without their raw bytes: only in a raw_chunks recording"
        table = self._tables[direction]
        ns = to_ns(t)
        total = 0
        while True:
            pos, count, status, command = self._writer.add_frames(
                data, pos, table, 0, max_payload, ns, (seq + total) & 0xFFFFFFFF
            )
            total += count
            if status != _CHANNEL:
                break
            channel = self._frame_channel(direction, command)  # a command not seen yet: its channel, then on
            struct.pack_into("=H", table, 2 * command, channel)
        if total:
            self.count += total
            self._dirty = True
            if time.monotonic() - self._last_flush >= self.flush_interval:
                self.flush()
        return pos, total, status, command

    def due_in(self) -> float | None:
        """Seconds until the chunk in progress must be written (None: nothing to write)."""
        if not self._dirty or self._closed:
            return None
        return max(0.0, self._last_flush + self.flush_interval - time.monotonic())

    def add_raw(self, t: float, conn: int, direction: Direction, data: bytes | memoryview, seq: int) -> None:
        """Bytes of one direction as received (``raw_chunks`` recordings); ``seq``: the next record's."""
        channel = self._raw.get((conn, direction)) or self._raw_channel(conn, direction)
        self._writer.add_message(channel, to_ns(t), data, seq & 0xFFFFFFFF)
        self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush_if_due(self) -> None:
        """Write the chunk in progress when the flush interval has passed (call it on a timer)."""
        if self._dirty and time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        if self._closed:
            return
        self._writer.flush()
        self._dirty = False
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def abandon(self) -> None:
        """Write what is held and close the file without summary: the end of a session that crashed."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self._writer.flush()
            finally:
                self._writer.stop()
        finally:
            self._file.close()

    def _channels_of(self, key: tuple[int, Direction | None, int]) -> tuple[int, int]:
        """A frame's JSON channel and raw channel, by connection, direction and command."""
        conn, direction, command = key
        assert direction is not None, "a frame belongs to a direction"
        raw = 0 if self.raw_chunks else self._raw_channel(conn, direction)
        channels = self._frame_channels[key] = (self._frame_channel(direction, command), raw)
        return channels

    def _frame_channel(self, direction: Direction, command: int) -> int:
        key = (direction, command)
        channel = self._frames.get(key)
        if channel is None:
            spec = self.profile.get(command)
            schema = 0
            if spec is not None:
                schema = self._schemas.get(command, 0)
                if not schema:
                    schema = self._schemas[command] = self._writer.register_schema(
                        spec.name, SCHEMA_ENCODING, _json(spec.schema)
                    )
            meta = {"command": hexword(command), "name": "" if spec is None else spec.name, "dir": str(direction)}
            channel = self._frames[key] = self._writer.register_channel(
                frame_topic(direction), JSON_ENCODING, schema, meta
            )
        return channel

    def _raw_channel(self, conn: int, direction: Direction) -> int:
        key = (conn, direction)
        channel = self._raw.get(key)
        if channel is None:
            channel = self._raw[key] = self._writer.register_channel(
                raw_topic(direction), RAW_ENCODING, 0, {"conn": str(conn), "dir": str(direction)}
            )
        return channel


def open_recording(path: Path) -> IO[bytes]:
    """The file a recording is written to; UsageError when it cannot be created."""
    try:
        return path.open("wb")
    except OSError as exc:
        raise UsageError(f"cannot write recording {path}: {exc.strerror or exc}") from None
