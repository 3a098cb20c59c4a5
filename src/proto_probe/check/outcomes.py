"""What each request of a session got: its reply, none, a corrupt one, or unknown (pure).

`Pairer` feeds records to a `pairing.Session` exactly as the rule engine feeds it (requests,
replies, corrupt replies, connection events, time from the records) and keeps, per request, the
`Seen` outcome the Session settles, and the unsolicited replies after each client frame.  Replay
uses it on the recorded session and live on the new one; the mock controller of ``sim --from``
indexes recordings with it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

from ..protocol.catalog import Profile
from ..trace.messages import Message, MessageReader
from ..trace.pairing import (
    Answered,
    Corrupted,
    PairEvent,
    Session,
    TimedOut,
    Unanswered,
    Unsolicited,
    WrongReply,
    feed,
)
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError, Frame, header_command

SeenKind = Literal["reply", "none", "corrupt", "unknown"]


@dataclass(frozen=True, slots=True)
class Seen:
    """What a controller did with one request: replied (``command``, ``payload``), nothing
    (timed out, or closed first), a reply with a bad CRC, or unknown (the capture ended first)."""

    kind: SeenKind
    command: int | None = None
    payload: Any = None
    seq: int | None = None  #: the reply's record number, in its own session
    raw: bytes = b""


UNKNOWN = Seen("unknown")


class Pairer:
    """Feeds records to a `Session` as the rule engine does; keeps what each request got."""

    def __init__(self, profile: Profile, timeout: float, reader: MessageReader | None = None) -> None:
        self.reader = reader if reader is not None else MessageReader(profile)
        self.session = Session(timeout)
        self.seen: dict[int, Seen] = {}  #: request seq -> its outcome
        self.extra: dict[int, list[Seen]] = {}  #: last request seq before -> unsolicited replies
        self.awaited: set[int] = set()
        self._last: dict[int, int] = {}

    def feed(self, record: Record, timeout: float | None = None, message: Message | None = None) -> None:
        """One record of the session (``message``: a reply's, already read; see `pairing.feed`)."""
        if record.dir == Direction.C2S and not isinstance(record.item, ConnEvent):
            self._last[record.conn] = record.seq
        self.take(feed(self.session, self.reader, record, timeout, self.awaited, message))

    def finish(self, now: float | None = None) -> None:
        self.take(self.session.finish(now))

    def advance(self, now: float) -> None:
        self.take(self.session.advance(now))

    def take(self, events: Iterable[PairEvent]) -> None:
        for e in events:
            if isinstance(e, Answered | WrongReply):
                r = e.reply
                raw = r.record.item.raw if isinstance(r.record.item, Frame | DecodeError) else b""
                self.seen[e.request.seq] = Seen("reply", r.command, r.payload, r.seq, raw)
            elif isinstance(e, Corrupted):
                self.seen[e.request.seq] = Seen("corrupt", header_command(e.error), None, e.record.seq, e.error.raw)
            elif isinstance(e, TimedOut):
                self.seen[e.request.seq] = Seen("none")
            elif isinstance(e, Unanswered):
                self.seen[e.request.seq] = UNKNOWN if e.reason in ("end", "gap") else Seen("none")
            elif isinstance(e, Unsolicited):
                r = e.reply
                raw = r.record.item.raw if isinstance(r.record.item, Frame | DecodeError) else b""
                before = self._last.get(r.conn, -1)
                self.extra.setdefault(before, []).append(Seen("reply", r.command, r.payload, r.seq, raw))
