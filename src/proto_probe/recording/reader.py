"""Reading MCAP recordings back as records (`read_mcap`), the marks certify left (`read_deliberate`) and the
metadata (`mcap_metadata`).

Two layouts of the raw topics (see `recording.layout`): one message per frame or decode error
(certify, converted captures), rebuilt message by message; or, in a proxy's recording
(metadata ``raw`` = ``chunks``), one message per chunk of bytes as received, from which the
records are decoded again, exactly as the recorder decoded them.  A file without summary
(killed while recording) is read front to back up to its last whole chunk, with a warning.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Final

import fastjsonschema

from ..errors import InputError, UsageError
from ..native import cut_frames, fill, json_valid
from ..trace.marks import Deliberate
from ..trace.observer import Observer
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import ERROR_CLASSES, MAX_PAYLOAD, DecodeError, Frame, PayloadError
from .layout import (
    CONNECTIONS_TOPIC,
    DELIBERATE_TOPIC,
    ERROR_SCHEMA,
    ERRORS_TOPIC,
    EVENT_SCHEMA,
    METADATA_NAME,
    RAW_CHUNKS,
    RAW_LAYOUT,
    RAW_PREFIX,
    from_ns,
)
from .parse import Channel, ChunkStart, Damaged, Message, Metadata, Scan

log = logging.getLogger("proto_probe")


def read_mcap(path: str | Path) -> Iterator[Record]:
    """The records of a recording, exactly as written (same seq numbers, items and offsets)."""
    return _records(Path(path))


def _records(path: Path) -> Iterator[Record]:
    meta = mcap_metadata(path)
    if meta.get(RAW_LAYOUT) == RAW_CHUNKS:
        max_payload = meta.get("max_payload", str(MAX_PAYLOAD))
        if not max_payload.isdigit() or not 0 < int(max_payload) <= MAX_PAYLOAD:
            raise InputError(f"cannot read {path}: damaged MCAP recording: max_payload {max_payload!r} in its metadata")
        replay = _Replay(path, int(max_payload))
        for channel, message in _messages(path):
            yield from replay.records(channel, message)
        return
    rebuild = _Rebuild(path)
    for channel, message in _messages(path):
        record = rebuild.record(channel, message)
        if record is not None:
            yield record


def read_deliberate(path: str | Path) -> list[Deliberate]:
    """The marks certify wrote of the records it broke on purpose ([] in any other recording)."""
    path = Path(path)
    if mcap_metadata(path).get("command") != "certify":
        return []
    out = []
    for channel, message in _messages(path, (DELIBERATE_TOPIC,)):
        if channel.topic == DELIBERATE_TOPIC:
            try:
                out.append(Deliberate.from_json(json.loads(message.data)))
            except (ValueError, KeyError, TypeError):  # a damaged mark: its frames are judged as any
                log.warning("warning: %s: an unreadable %s message is ignored", path, DELIBERATE_TOPIC)
    return out


def mcap_metadata(path: str | Path) -> dict[str, str]:
    """The ``proto-probe`` metadata record of a recording ({} when it has none, or before a damaged part)."""
    with _open(Path(path)) as f:
        try:
            for item in Scan(f).items():
                if isinstance(item, Metadata) and item.name == METADATA_NAME:
                    return dict(item.metadata)
                if isinstance(item, ChunkStart):  # our writer puts the metadata before any chunk
                    break
        except Damaged:  # the reader of the records says so
            pass
    return {}


def _open(path: Path) -> IO[bytes]:
    try:
        return path.open("rb")
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None


def _messages(path: Path, topics: tuple[str, ...] | None = None) -> Iterator[tuple[Channel, Message]]:
    """Every message (of ``topics`` when given), front to back (`parse.Scan`: every length checked).
    A damaged file ends in an `InputError` after what was read before the damage; a file cut off
    (killed while recording) ends with a warning."""
    with _open(path) as f:
        scan = Scan(f)
        channels: dict[int, Channel] = {}
        count = 0
        try:
            for item in scan.items():
                if type(item) is Message:
                    channel = channels.get(item.channel_id)
                    if channel is not None:
                        count += 1
                        yield channel, item
                elif isinstance(item, Channel) and (topics is None or item.topic in topics):
                    channels[item.id] = item
        except Damaged as exc:
            if scan.records == 0:
                raise UsageError(f"cannot read {path}: not a readable MCAP recording ({exc})") from None
            raise InputError(f"cannot read {path}: damaged MCAP recording {exc} (after {count} messages)") from None
        if scan.truncated:
            log.warning(
                "warning: %s is truncated (recording killed?): read %d messages up to the last whole chunk",
                path,
                count,
            )


def _unreadable(path: Path, topic: str, exc: Exception) -> InputError:
    what = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return InputError(f"cannot read {path}: damaged MCAP recording: an unreadable {topic} message ({what})")


_DOCUMENTS: Final = {
    ERRORS_TOPIC: fastjsonschema.compile(ERROR_SCHEMA),
    CONNECTIONS_TOPIC: fastjsonschema.compile(EVENT_SCHEMA),
}


def _document(path: Path, topic: str, data: bytes) -> dict[str, Any]:
    """An /errors or /connections message: JSON of its schema (`layout`), else the file is damaged."""
    try:
        doc = json.loads(data)
        _DOCUMENTS[topic](doc)
    except (ValueError, RecursionError, fastjsonschema.JsonSchemaException) as exc:
        raise _unreadable(path, topic, exc) from None
    out: dict[str, Any] = doc
    return out


def _side(path: Path, channel: Channel) -> tuple[int, Direction]:
    """The connection and direction of a raw channel, from its metadata."""
    try:
        return int(channel.metadata["conn"]), Direction(channel.metadata["dir"])
    except (KeyError, ValueError) as exc:
        raise _unreadable(path, channel.topic, exc) from None


class _Rebuild:
    """Turns messages back into records: errors from /errors, frames from the raw channels."""

    def __init__(self, path: Path) -> None:
        self._path = path
        self._last_error_seq: int | None = None
        self._offsets: dict[tuple[int, Direction], int] = {}

    def record(self, channel: Channel, message: Message) -> Record | None:
        t = from_ns(message.log_time)
        topic = channel.topic
        if topic.startswith(RAW_PREFIX):
            if self._last_error_seq is not None and message.sequence == self._last_error_seq & 0xFFFFFFFF:
                return None  # the bytes of the error just read from /errors
            conn, direction = _side(self._path, channel)
            data = message.data
            key = (conn, direction)
            offset = self._offsets.get(key, 0)
            self._offsets[key] = offset + len(data)
            return Record(message.sequence, t, conn, direction, Frame.from_wire(data, offset))
        if topic == ERRORS_TOPIC:
            doc = _document(self._path, topic, message.data)
            cls = ERROR_CLASSES.get(doc["kind"], DecodeError)
            try:
                raw = bytes.fromhex(doc["raw"])
                command = int(doc["command"], 16) if doc.get("command") else 0
            except ValueError as exc:
                raise _unreadable(self._path, topic, exc) from None
            args: list[Any] = [doc["offset"], raw, doc["expected"], doc["actual"]]
            if issubclass(cls, PayloadError):
                args.append(command)
            direction = Direction(doc["dir"])
            self._offsets[(doc["conn"], direction)] = doc["offset"] + len(raw)
            self._last_error_seq = doc["seq"]
            return Record(doc["seq"], t, doc["conn"], direction, cls(*args))
        if topic == CONNECTIONS_TOPIC:
            doc = _document(self._path, topic, message.data)
            side = None if doc["dir"] is None else Direction(doc["dir"])
            if doc["event"] == "gap" and side is not None:
                key = (doc["conn"], side)
                self._offsets[key] = self._offsets.get(key, 0) + doc["missing"]
            return Record(doc["seq"], t, doc["conn"], side, ConnEvent(doc["event"], doc["detail"], doc["missing"]))
        return None


class _Replay:
    """The records of a proxy recording, whose raw topics hold the bytes as received: the
    recorder's `Observer` run again over the same bytes and connection events, in the same
    order, numbers the same records the same way (it is deterministic)."""

    def __init__(self, path: Path, max_payload: int) -> None:
        self._path = path
        self._out: list[Record] = []
        self._observer = Observer(
            [self._out.append], max_payload, certainly_json=json_valid, cut_frames=cut_frames, fill=fill
        )

    def records(self, channel: Channel, message: Message) -> list[Record]:
        topic = channel.topic
        t = from_ns(message.log_time)
        observer = self._observer
        if topic.startswith(RAW_PREFIX):
            observer.data(t, *_side(self._path, channel), message.data)
        elif topic == CONNECTIONS_TOPIC:
            doc = _document(self._path, topic, message.data)
            event, conn = doc["event"], doc["conn"]
            if event == "open":
                observer.open(t, conn, doc["detail"])
            elif event == "half_close":
                observer.end(t, conn, Direction(doc["dir"]))
            elif event in ("close", "refused"):
                observer.close(t, conn, doc["detail"], refused=event == "refused")
        else:  # the frame and error topics are what the recorder derived: the same again
            return []
        out = self._out[:]
        self._out.clear()
        return out
