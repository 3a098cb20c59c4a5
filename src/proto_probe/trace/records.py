"""The observed session: one record per frame, decode error or connection event.

Every source of traffic (the recording proxy, the certifier's client, an MCAP recording, a
pcap capture, a single hex string) produces `Record`s; every consumer (decode output, the
checker, reports) reads them.  ``seq`` numbers records in the order they were observed and is
what a finding's evidence points at.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Literal

from ..protocol.catalog import Profile, hexword
from ..wire.frame import DecodeError, Frame, FrameDecoder, PayloadError, json_text, parse_payload


class Direction(StrEnum):
    C2S = "c2s"  #: client (HMI, host PC, certifier) to controller
    S2C = "s2c"  #: controller to client

    @property
    def other(self) -> Direction:
        return Direction.S2C if self is Direction.C2S else Direction.C2S


ConnKind = Literal["open", "close", "half_close", "refused", "gap"]


@dataclass(frozen=True, slots=True)
class ConnEvent:
    """Something that happened to a connection rather than inside its byte stream.

    ``gap`` (with ``dir`` set on the record) says ``missing`` bytes of that direction were
    never seen (a capture lost segments); decoding resumes at the next sync after it.  A gap
    with ``missing`` 0 marks a direction whose capture started mid-stream (what came before
    is unknown; the bytes up to the first sync belong to a frame not captured).
    """

    kind: ConnKind
    detail: str = ""
    missing: int = 0


Item = Frame | DecodeError | ConnEvent


@dataclass(frozen=True, slots=True)
class Record:
    seq: int
    t: float  #: seconds since the epoch when the bytes were received / captured
    conn: int  #: 1, 2, ... in order of first appearance
    dir: Direction | None  #: None for open/close events of the whole connection
    item: Item

    @property
    def frame(self) -> Frame | None:
        return self.item if isinstance(self.item, Frame) else None

    @property
    def command(self) -> int | None:
        if isinstance(self.item, Frame):
            return self.item.command
        if isinstance(self.item, PayloadError):
            return self.item.command
        return None


_new_object = object.__new__
_SET_SEQ, _SET_T, _SET_CONN, _SET_DIR, _SET_ITEM = (
    getattr(Record, name).__set__ for name in ("seq", "t", "conn", "dir", "item")
)


def new_record(seq: int, t: float, conn: int, direction: Direction | None, item: Item) -> Record:
    """``Record(seq, t, conn, direction, item)``, made without the frozen ``__init__``'s five
    ``object.__setattr__`` calls (half its cost; a capture's reader makes one per frame)."""
    record = _new_object(Record)
    _SET_SEQ(record, seq)
    _SET_T(record, t)
    _SET_CONN(record, conn)
    _SET_DIR(record, direction)
    _SET_ITEM(record, item)
    return record


def decode_stream(
    data: bytes,
    *,
    t: float = 0.0,
    conn: int = 1,
    direction: Direction = Direction.C2S,
    max_payload: int = 65535,
    first_seq: int = 0,
) -> list[Record]:
    """All records of one direction's complete byte stream (payload JSON checked)."""
    decoder = FrameDecoder(max_payload, check_payload=True)
    items = decoder.feed(data) + decoder.close()
    return [Record(first_seq + i, t, conn, direction, item) for i, item in enumerate(items)]


def record_json(record: Record, profile: Profile) -> dict[str, Any]:
    """The ``decode --format jsonl`` object of one record (see INTERFACE.md)."""
    out: dict[str, Any] = {"t": record.t, "conn": record.conn, "dir": None if record.dir is None else str(record.dir)}
    item = record.item
    if isinstance(item, Frame):
        payload, error = parse_payload(item)
        out.update(
            command=hexword(item.command),
            name=profile.name_of(item.command),
            payload=payload,
            error=None if error is None else error.message,
        )
        if error is not None:
            out["raw"] = item.raw.hex()
    elif isinstance(item, PayloadError):
        out.update(
            command=hexword(item.command),
            name=profile.name_of(item.command),
            payload=None,
            error=item.message,
            raw=item.raw.hex(),
        )
    elif isinstance(item, DecodeError):
        out.update(command=None, name=None, payload=None, error=item.message, raw=item.raw.hex(), offset=item.offset)
    else:
        out.update(command=None, name=None, payload=None, error=None, event=item.kind)
        if item.detail:
            out["detail"] = item.detail
        if item.kind == "gap":
            # missing 0: the capture started mid-stream, how much came before is unknown
            if item.missing:
                out["error"] = f"gap: {item.missing} bytes missing from the capture"
            out["missing"] = item.missing
    out["seq"] = record.seq
    return out


#: a native writer of a frame's jsonl line: (t, conn, dir, head, payload, seq) -> the line, or None
#: when it leaves the frame to `record_json` (`native.frame_row`; the shell hands it in)
FrameRow = Callable[[float, int, str, str, bytes, int], "str | None"]
#: a native writer of a run of frame records' lines: (records, start, Record, Frame, directions' texts,
#: heads) -> (where it stopped, the lines of records[start:there], each with its newline)
#: (`native.frame_rows`; it stops at a record it leaves to `JsonlRows.line`)
FrameRows = Callable[
    [list["Record"], int, type, type, tuple[tuple["Direction", str], ...], dict[int, str]], tuple[int, str]
]


class JsonlRows:
    """The ``decode --format jsonl`` lines of records: `record_json` written by `json_text`, or, for a
    frame with a JSON payload and ``frame_row`` given, the same line written by ``frame_row`` (and by
    ``frame_rows`` for runs of such records, when given)."""

    __slots__ = ("_dirs", "_frame_row", "_frame_rows", "_heads", "_profile")

    def __init__(
        self, profile: Profile, frame_row: FrameRow | None = None, frame_rows: FrameRows | None = None
    ) -> None:
        self._profile = profile
        self._frame_row = frame_row
        self._frame_rows = frame_rows if frame_row is not None else None
        self._heads: dict[int, str] = {}  #: command word -> ',"command":"0x....","name":...'
        self._dirs = tuple((d, d.value) for d in Direction)

    def line(self, record: Record) -> tuple[str, bool]:
        """The record's line, and whether the record is clean (no decode error, no gap)."""
        item = record.item
        if (
            self._frame_row is not None
            and type(item) is Frame
            and record.dir is not None
            and type(record.t) is float
            and type(record.conn) is int
            and type(record.seq) is int
        ):
            head = self._head(item.command)
            try:
                text = self._frame_row(record.t, record.conn, record.dir.value, head, item.payload, record.seq)
            except OverflowError:  # a number beyond 64 bits (no reader makes one): Python writes it
                text = None
            if text is not None:
                return text, True
        return self._python_line(record)

    def _python_line(self, record: Record) -> tuple[str, bool]:
        doc = record_json(record, self._profile)
        return json_text(doc, nan="write"), doc["error"] is None

    def write(self, records: Iterable[Record], write: Callable[[str], object], batch: int = 2048) -> bool:
        """Every record's line (`line`, and a newline) to ``write``, ``batch`` lines a call; true when
        every record was clean.  The lines of the records read are written even when reading them
        fails on (a damaged file)."""
        clean = True
        pending: list[Record] = []
        try:
            for record in records:
                pending.append(record)
                if len(pending) >= batch:
                    full, pending = pending, []
                    clean &= self._put(full, write)
        finally:
            if pending:
                full, pending = pending, []
                clean &= self._put(full, write)
        return clean

    def _put(self, records: list[Record], write: Callable[[str], object]) -> bool:
        """The lines of ``records`` in one ``write``; true when all were clean."""
        rows, parts, clean = self._frame_rows, [], True
        i, n = 0, len(records)
        try:
            while i < n:
                if rows is not None:  # the run of frames from i on, at once (clean: their payloads are JSON)
                    i, text = rows(records, i, Record, Frame, self._dirs, self._heads)
                    parts.append(text)
                    if i >= n:
                        break
                text, ok = self.line(records[i])  # the one it left (a new command word's head is made here)
                clean &= ok
                parts.append(text + "\n")
                i += 1
        finally:  # the lines made before a record whose own line fails are written too
            write("".join(parts))
        return clean

    def _head(self, command: int) -> str:
        head = self._heads.get(command)
        if head is None:
            name = json_text(self._profile.name_of(command), nan="write")
            head = self._heads[command] = f',"command":"{hexword(command)}","name":{name}'
        return head


def when_text(t: float) -> str:
    """A receive time for people: UTC ISO 8601 to the microsecond (seconds as such before 2001,
    e.g. the 0.0 of ``decode --hex``)."""
    if t < 1e9:
        return f"{t:.6f}"
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def record_text(record: Record, profile: Profile) -> str:
    """One human-readable line: time, seq, connection, direction, command word, spec name, payload."""
    d = record_json(record, profile)
    head = f"{when_text(record.t)} {record.seq:>6} #{record.conn:<3} {d['dir'] or '---':3}"
    if "event" in d:
        tail = d.get("error") or d.get("detail") or ""
        return f"{head} [{d['event']}] {tail}".rstrip()
    if d["command"] is None:
        return f"{head} !! {d['error']} raw={_short_hex(d['raw'])}"
    payload = "" if d["payload"] is None else json_text(d["payload"], nan="write")
    text = f"{head} {d['command']} {d['name'] or '(unknown command)'} {payload}".rstrip()
    if d["error"]:
        text += f" !! {d['error']}"
    return text


def _short_hex(raw: str, limit: int = 64) -> str:
    return raw if len(raw) <= limit else f"{raw[:limit]}...({len(raw) // 2} bytes)"


def renumber(records: Iterable[Record], first: int = 0) -> Iterator[Record]:
    """The same records with consecutive sequence numbers (after merging sources)."""
    for i, r in enumerate(records, first):
        yield Record(i, r.t, r.conn, r.dir, r.item)
