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
from typing import IO, Any

from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from ..errors import UsageError
from ..native import json_valid
from ..trace.marks import Deliberate
from ..trace.observer import Observer
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import ERROR_CLASSES, MAX_PAYLOAD, DecodeError, Frame, PayloadError
from .layout import (
    CONNECTIONS_TOPIC,
    DELIBERATE_TOPIC,
    ERRORS_TOPIC,
    MCAP_MAGIC,
    METADATA_NAME,
    RAW_CHUNKS,
    RAW_LAYOUT,
    RAW_PREFIX,
    from_ns,
)

log = logging.getLogger("proto_probe")


def read_mcap(path: str | Path) -> Iterator[Record]:
    """The records of a recording, exactly as written (same seq numbers, items and offsets)."""
    return _records(Path(path))


def _records(path: Path) -> Iterator[Record]:
    meta = mcap_metadata(path)
    if meta.get(RAW_LAYOUT) == RAW_CHUNKS:
        replay = _Replay(int(meta.get("max_payload", MAX_PAYLOAD)))
        for channel, message in _messages(path):
            yield from replay.records(channel, message)
        return
    rebuild = _Rebuild()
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
    """The ``proto-probe`` metadata record of a recording ({} when it has none)."""
    with _open(Path(path)) as f:
        try:
            records: Iterator[Any] = StreamReader(f, skip_magic=False).records
            for rec in records:
                if isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                    return dict(rec.metadata)
                if isinstance(rec, Message):  # our writer puts the metadata before any message
                    break
        except Exception:  # a damaged file: no metadata, the reader of the records will warn
            pass
    return {}


def _open(path: Path) -> IO[bytes]:
    try:
        return path.open("rb")
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None


def _messages(path: Path, topics: tuple[str, ...] | None = None) -> Iterator[tuple[Channel, Message]]:
    """Every message (of ``topics`` when given: the indexed reader skips the other chunks)."""
    with _open(path) as f:
        summary = None
        if _ends_with_magic(f):
            try:
                reader = make_reader(f)
                summary = reader.get_summary()
            except Exception:  # a damaged summary: read the file front to back instead
                summary = None
        if summary is not None and summary.chunk_indexes:
            count = 0
            try:
                for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                    count += 1
                    yield channel, message
            except Exception as exc:
                log.warning("warning: %s is damaged (%s): read %d messages up to there", path, exc, count)
            return
        f.seek(0)
        yield from _linear(path, f)


def _ends_with_magic(f: IO[bytes]) -> bool:
    """A finished recording ends with the MCAP magic; one killed while recording does not."""
    f.seek(0, 2)
    if f.tell() < 2 * len(MCAP_MAGIC):
        return False
    f.seek(-len(MCAP_MAGIC), 2)
    magic = f.read(len(MCAP_MAGIC))
    f.seek(0)
    return magic == MCAP_MAGIC


def _linear(path: Path, f: IO[bytes]) -> Iterator[tuple[Channel, Message]]:
    """Every whole message of a file read front to back; stops with a warning where it is cut."""
    channels: dict[int, Channel] = {}
    count = 0
    started = False
    try:
        for rec in StreamReader(f, skip_magic=False).records:
            started = True
            if isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message) and rec.channel_id in channels:
                count += 1
                yield channels[rec.channel_id], rec
    except Exception as exc:  # cut off or damaged: keep what was read, never a traceback
        if not started:
            raise UsageError(f"cannot read {path}: not a readable MCAP recording ({exc})") from None
        log.warning(
            "warning: %s is truncated (recording killed?): read %d messages up to the last whole chunk", path, count
        )


class _Rebuild:
    """Turns messages back into records: errors from /errors, frames from the raw channels."""

    def __init__(self) -> None:
        self._last_error_seq: int | None = None
        self._offsets: dict[tuple[int, Direction], int] = {}

    def record(self, channel: Channel, message: Message) -> Record | None:
        t = from_ns(message.log_time)
        topic = channel.topic
        if topic.startswith(RAW_PREFIX):
            if self._last_error_seq is not None and message.sequence == self._last_error_seq & 0xFFFFFFFF:
                return None  # the bytes of the error just read from /errors
            conn, direction = int(channel.metadata["conn"]), Direction(channel.metadata["dir"])
            data = message.data
            key = (conn, direction)
            offset = self._offsets.get(key, 0)
            self._offsets[key] = offset + len(data)
            return Record(message.sequence, t, conn, direction, Frame.from_wire(data, offset))
        if topic == ERRORS_TOPIC:
            doc = json.loads(message.data)
            cls = ERROR_CLASSES.get(doc["kind"], DecodeError)
            raw = bytes.fromhex(doc["raw"])
            args: list[Any] = [doc["offset"], raw, doc["expected"], doc["actual"]]
            if issubclass(cls, PayloadError):
                args.append(int(doc["command"], 16) if doc.get("command") else 0)
            direction = Direction(doc["dir"])
            self._offsets[(doc["conn"], direction)] = doc["offset"] + len(raw)
            self._last_error_seq = doc["seq"]
            return Record(doc["seq"], t, doc["conn"], direction, cls(*args))
        if topic == CONNECTIONS_TOPIC:
            doc = json.loads(message.data)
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

    def __init__(self, max_payload: int) -> None:
        self._out: list[Record] = []
        self._observer = Observer([self._out.append], max_payload, certainly_json=json_valid)

    def records(self, channel: Channel, message: Message) -> list[Record]:
        topic = channel.topic
        t = from_ns(message.log_time)
        observer = self._observer
        if topic.startswith(RAW_PREFIX):
            observer.data(t, int(channel.metadata["conn"]), Direction(channel.metadata["dir"]), message.data)
        elif topic == CONNECTIONS_TOPIC:
            doc = json.loads(message.data)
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
