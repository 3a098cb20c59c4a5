"""MCAP recordings of sessions: written by the proxy and by certify, read back by decode and check.

Layout (every message's ``sequence`` is the record's seq, ``log_time`` = ``publish_time`` =
the time the bytes were received, in ns since the epoch)::

    topic           encoding                  schema                 one message per
    /c2s, /s2c      json                      the command's catalog  frame: its JSON payload as sent
                                              JSON Schema            (an empty payload as {})
    /raw/c2s,       application/octet-stream  none                   frame or decode error: its exact
    /raw/s2c                                                         wire bytes; or, with ``raw_chunks``
                                                                     (the proxy), chunk of bytes as
                                                                     received (`add_raw`)
    /errors         json                      proto-probe.DecodeError  decode error: kind, message,
                                                                     offset, expected, actual, raw hex
    /connections    json                      proto-probe.ConnEvent  connection event
    /certify/       json                      proto-probe.Deliberate robustness case of certify: the
    deliberate                                                       records it broke on purpose
                                                                     (`deliberate.Deliberate`)

/c2s and /s2c have one channel per command word (its schema and spec name in the channel's
metadata); the raw topics have one channel per connection and direction (``conn`` in the
metadata), so that a raw channel's messages, concatenated, are that direction's byte stream:
a recording re-decodes exactly (`mcapread` reads a ``raw_chunks`` recording by doing so).
The ``proto-probe`` metadata record holds the tool version, profile, start time, the raw
layout (``raw`` = ``chunks``) and what the writer adds (listen and upstream addresses).

Crash safety: the chunk in progress is closed and written at least every ``flush_interval``
seconds (`add()` checks, and a caller with idle periods calls `flush_if_due()` on a timer), so
a process killed with SIGKILL loses at most that much traffic.  `read_mcap` reads a file
without summary (killed while recording) up to its last whole record and warns.
"""

from __future__ import annotations

import json
import struct
import time
import zlib
from collections.abc import Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, Final

from .. import __version__
from ..errors import UsageError
from ..native import NATIVE
from ..protocol.catalog import Profile, hexword
from ..trace.marks import Deliberate
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import (
    SYNC,
    CrcMismatch,
    DecodeError,
    Frame,
    GarbageSkipped,
    LengthExceeded,
    PayloadError,
    PayloadNotJson,
    PayloadNotUtf8,
    Truncated,
)
from .chunked import McapFile

METADATA_NAME: Final = "proto-probe"
RAW_ENCODING: Final = "application/octet-stream"
ERRORS_TOPIC: Final = "/errors"
CONNECTIONS_TOPIC: Final = "/connections"
DELIBERATE_TOPIC: Final = "/certify/deliberate"
RAW_PREFIX: Final = "/raw/"
MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
RAW_LAYOUT: Final = "raw"  #: metadata key saying what a raw topic's message is
RAW_CHUNKS: Final = "chunks"  #: ... a chunk of bytes as received (proxy), not a frame or an error

#: DecodeError subclasses by their ``kind``, to rebuild the exact error on reading
ERROR_KINDS: Final[Mapping[str, type[DecodeError]]] = {
    cls.kind: cls
    for cls in (
        DecodeError,
        GarbageSkipped,
        LengthExceeded,
        CrcMismatch,
        Truncated,
        PayloadError,
        PayloadNotUtf8,
        PayloadNotJson,
    )
}

ERROR_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe decode error",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "conn": {"type": "integer"},
        "dir": {"enum": ["c2s", "s2c"]},
        "kind": {"enum": sorted(ERROR_KINDS)},
        "error": {"type": "string"},
        "offset": {"type": "integer"},
        "expected": {"type": "string"},
        "actual": {"type": "string"},
        "command": {"type": ["string", "null"]},
        "raw": {"type": "string"},
    },
    "required": ["seq", "conn", "dir", "kind", "error", "offset", "expected", "actual", "raw"],
}
EVENT_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe connection event",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "conn": {"type": "integer"},
        "dir": {"enum": ["c2s", "s2c", None]},
        "event": {"enum": ["open", "close", "half_close", "refused", "gap"]},
        "detail": {"type": "string"},
        "missing": {"type": "integer"},
    },
    "required": ["seq", "conn", "dir", "event", "detail", "missing"],
}
DELIBERATE_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe deliberately broken frames",
    "type": "object",
    "properties": {
        "case": {"type": "string"},
        "command": {"type": ["string", "null"]},
        "frames": {"type": "array", "items": {"type": "integer"}},
    },
    "required": ["case", "command", "frames"],
}


def to_ns(t: float) -> int:
    """Seconds since the epoch to integer ns, exactly enough that `from_ns` gives ``t`` back
    (``t * 1e9`` alone is off by up to 128 ns: doubles near 1.8e18 are 256 apart)."""
    sec = int(t)
    return sec * 1_000_000_000 + round((t - sec) * 1e9)


def from_ns(ns: int) -> float:
    return ns // 1_000_000_000 + (ns % 1_000_000_000) / 1e9


_LEN_CMD = struct.Struct(">HH")
_CRC = struct.Struct(">I")
_CHANNEL: Final = -1 if NATIVE is None else NATIVE.CHANNEL


def _wire(frame: Frame) -> bytes:
    """``frame.raw`` without its argument checks (a decoded frame passed them on the wire)."""
    body = _LEN_CMD.pack(len(frame.payload), frame.command) + frame.payload
    return SYNC + body + _CRC.pack(zlib.crc32(body))


def _json(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False).encode("utf-8")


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
    ) -> None:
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
        self.started = time.time()
        self.metadata = {
            "tool": "proto-probe",
            "version": __version__,
            "profile": profile.name,
            "start_time": datetime.fromtimestamp(self.started, UTC).isoformat(),
            "start_time_ns": str(time.time_ns()),
            **(metadata or {}),
        }
        if raw_chunks:
            self.metadata[RAW_LAYOUT] = RAW_CHUNKS
        self._writer.add_metadata(METADATA_NAME, dict(self.metadata))
        w = self._writer
        self._errors = w.register_channel(
            ERRORS_TOPIC, "json", w.register_schema("proto-probe.DecodeError", "jsonschema", _json(ERROR_SCHEMA))
        )
        self._events = w.register_channel(
            CONNECTIONS_TOPIC, "json", w.register_schema("proto-probe.ConnEvent", "jsonschema", _json(EVENT_SCHEMA))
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
                add(channels[1], ns, _wire(item), seq)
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
                "json",
                w.register_schema("proto-probe.Deliberate", "jsonschema", _json(DELIBERATE_SCHEMA)),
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
                        spec.name, "jsonschema", _json(spec.schema)
                    )
            meta = {"command": hexword(command), "name": "" if spec is None else spec.name, "dir": str(direction)}
            channel = self._frames[key] = self._writer.register_channel(f"/{direction}", "json", schema, meta)
        return channel

    def _raw_channel(self, conn: int, direction: Direction) -> int:
        key = (conn, direction)
        channel = self._raw.get(key)
        if channel is None:
            channel = self._raw[key] = self._writer.register_channel(
                f"{RAW_PREFIX}{direction}", RAW_ENCODING, 0, {"conn": str(conn), "dir": str(direction)}
            )
        return channel


def open_recording(path: Path) -> IO[bytes]:
    """The file a recording is written to; UsageError when it cannot be created."""
    try:
        return path.open("wb")
    except OSError as exc:
        raise UsageError(f"cannot write recording {path}: {exc.strerror or exc}") from None


# -- reading (in mcapread.py) -----------------------------------------------------------------


def read_mcap(path: str | Path) -> Iterator[Record]:
    """The records of a recording, exactly as written (same seq numbers, items and offsets)."""
    from .reader import read_records

    return read_records(Path(path))


def read_deliberate(path: str | Path) -> list[Deliberate]:
    """The marks of the records certify broke on purpose ([] in any other recording)."""
    from .reader import deliberate_of

    return deliberate_of(Path(path))


def mcap_metadata(path: str | Path) -> dict[str, str]:
    """The ``proto-probe`` metadata record of a recording ({} when it has none)."""
    from .reader import metadata_of

    return metadata_of(Path(path))
