"""Request/reply pairing over a stream of messages with timestamps: pure, no clocks.

Per connection, requests that the profile says are answered wait in a FIFO.  A frame from the
controller matches the oldest pending request whose documented replies include its command word
(matching is by command first; whether the reply echoes robot/conveyorID is a rule's business,
not the pairing's).  Time comes only from the records: `advance(now)` expires the requests whose
timeout has passed, so a recording is paired exactly as the live session was.

Decisions:

- Among several pending (or timed-out) requests a reply may answer, it answers the oldest whose
  identity (`IDENTITY_FIELDS`) it echoes; when none matches, the oldest (its echo is then
  PAIR-ECHO's business).  A late reply thus goes to its own request, not to a newer one of the same command.
- A controller frame of a reply (or unknown) command that no pending request expects, while a
  request is pending, is that oldest request's *wrong* reply (0x4805 answered by 0x4803): it is
  consumed, so the request is reported once (wrong reply), not twice (wrong + timeout).
- A reply arriving after its request timed out is `Late` (the timeout was already reported), not
  unsolicited.  Once a newer request of the same command (and identity) waits, its first reply
  is in doubt the same way as after an invalid request (below): the timed-out request's late
  reply, if a second reply follows; the newer request's own, at its deadline or when the
  controller moves on.  A controller that answers in order but late is paired exactly; one that
  lost the old reply costs the newer request a wait until its deadline, and the old request is
  forgotten (the controller answered past it) unless a reply echoing its identity, and none of the
  requests that reply could answer, comes later: that is its reply, `Late` (the last ``LATE_MEMORY``
  such requests are remembered, each for ``FORGET_AFTER`` timeouts after its deadline: a wrong echo
  later than that is PAIR-ECHO's, not a late reply).  Such an answer, and one given to a newer
  request while an older valid one of its command and identity has timed out with no reply yet, is
  ``doubtful`` (an invalid request's timeout is not: it was most likely ignored): a controller may
  answer a slow command late while it answers others at once (the spec says nothing of the order of
  replies), so the reply may be the older request's.  It answers the newer request all the same (no
  timeout is reported for it), but the rules that judge what a reply says (state, teaching,
  workflow; certify's model) do not judge a doubtful one.  The doubt lasts while the older reply has
  not come (a controller slow on one command answers each request while the next
  one waits); where the controller lost it instead, later read-backs go unjudged, not misjudged.
- A reply that arrives with a bad CRC but a readable header answers its request as `Corrupted`.
- A request whose payload breaks its schema or is not JSON may be answered or not (the
  controller's reaction is undocumented): it is paired like any other, but its timeout is not a
  failure (`optional`).  While such a request waits, replies that could answer it or the valid
  requests of that command after it are *in doubt*: in order, they answer either the valid
  requests (the invalid one was ignored) or the invalid one first and then the valid ones.  A
  reply more than the valid requests waiting shows the latter; the last valid request's
  deadline, a reply to a newer request, a wrong reply or the end of the connection settle it
  the former way (the benefit of the doubt goes to the controller).  Their events come when
  the doubt is settled.  There is no doubt when a request newer than the invalid (or
  timed-out) one was already answered: a controller answers in order, so it moved past it.
- A request still pending when the capture ends, less than the timeout after it was sent, is
  `Unanswered("end")`: not checked.  One pending when the connection closes is
  `Unanswered("closed")`, or ``"client_closed"`` when the client had ended its side first; one
  pending across a gap in the controller's stream becomes optional (its reply may be lost), and
  once a reply could answer a request sent after the gap it is given up (`Unanswered("gap")`):
  the controller answered past the gap, where that reply most likely was; a reply no request
  takes then is unsolicited "after a gap" (the one given up was answered after all).
- A run of replies in doubt is settled the controller's way once it holds `DOUBT_RUN` replies
  (a controller answering at once extends it with every request; its pairs wait meanwhile).
- After a gap in the client's stream, a reply matching no pending request is unsolicited only
  "after a gap" (it most likely answers a lost request) until the controller answers a request
  sent after the gap.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Final, Literal

from ..wire.frame import DecodeError, Fill, Frame, PayloadError, header_command
from .messages import Message, MessageReader
from .records import ConnEvent, Direction, Record

#: late replies are matched against this many timed-out requests per connection
LATE_MEMORY = 32
#: a request taken as answered past is remembered (`_Conn.forgotten`) for this many of its timeouts
#: after its deadline: a reply later than that is not taken for its late one
FORGET_AFTER = 10
#: a run of replies in doubt is settled (the rival ignored) once it holds this many: a controller
#: answering every request at once keeps extending it, and its pairs wait while it lasts
DOUBT_RUN = 32


class Pending:
    """A request waiting for its reply (mutable: resolved in place, expired lazily)."""

    __slots__ = ("deadline", "doubt", "expects", "gap", "optional", "request", "resolved")

    def __init__(self, request: Message, expects: tuple[int, ...], deadline: float, optional: bool) -> None:
        self.request = request
        self.expects = expects
        self.deadline = deadline
        self.optional = optional
        self.resolved = False
        self.doubt: Doubt | None = None
        #: the capture lost controller bytes while it waited: its reply may be among them
        self.gap = False


class Doubt:
    """Replies that answer either ``valid`` in order, or ``rival`` (an older invalid or timed-out request)
    first and then ``valid`` (the last of which still waits for its own)."""

    __slots__ = ("replies", "rival", "valid")

    def __init__(self, rival: Pending, first: Pending, reply: Message) -> None:
        self.rival = rival
        self.valid = [first]
        self.replies = [reply]
        rival.doubt = first.doubt = self


@dataclass(frozen=True, slots=True)
class Answered:
    request: Message
    reply: Message
    delay: float
    #: an older request of the same command and identity timed out and its reply never came: this
    #: reply may be that one's, late (a controller that answers a slow command late while answering
    #: others at once).  The pairing holds (the request was answered in time either way), but what
    #: the reply says is not known to be the state when this request was read: rules that judge
    #: its content leave it alone.
    doubtful: bool = False


@dataclass(frozen=True, slots=True)
class Late:
    request: Message
    reply: Message
    delay: float


@dataclass(frozen=True, slots=True)
class WrongReply:
    request: Message
    reply: Message
    expected: tuple[int, ...]
    optional: bool


@dataclass(frozen=True, slots=True)
class TimedOut:
    request: Message
    expected: tuple[int, ...]
    waited: float
    optional: bool


@dataclass(frozen=True, slots=True)
class Corrupted:
    request: Message
    record: Record  #: the decode error record holding the reply's bytes
    expected: tuple[int, ...]
    error: DecodeError


UnansweredReason = Literal["end", "closed", "client_closed", "gap"]


@dataclass(frozen=True, slots=True)
class Unanswered:
    request: Message
    expected: tuple[int, ...]
    reason: UnansweredReason
    waited: float
    optional: bool


@dataclass(frozen=True, slots=True)
class Unsolicited:
    reply: Message
    #: the client's stream lost bytes earlier: the request may simply not be in the capture
    after_gap: bool


PairEvent = Answered | Late | WrongReply | TimedOut | Corrupted | Unanswered | Unsolicited

#: the fields by which a reply names the request it answers, where it carries them (0x4813
#: carries no robot/conveyorID but the point number, 0x4834 the limit type, 0x7267 the time)
IDENTITY_FIELDS = ("robot", "conveyorID", "posNum", "type", "time")


def _same_identity(request: Message, reply: Message) -> bool:
    """The reply carries the request's identity fields back (those both payloads have)."""
    asked, told = request.payload, reply.payload
    if not isinstance(asked, dict) or not isinstance(told, dict):
        return False
    return all(asked[f] == told[f] for f in IDENTITY_FIELDS if f in asked and f in told)


def _echoes(request: Message, reply: Message) -> bool:
    """The reply carries the request's identity back, and carries some of it (not vacuously)."""
    asked, told = request.payload, reply.payload
    if not isinstance(asked, dict) or not isinstance(told, dict):
        return False
    shared = [f for f in IDENTITY_FIELDS if f in asked and f in told]
    return bool(shared) and all(asked[f] == told[f] for f in shared)


def _remembered(p: Pending, now: float) -> bool:
    """A request taken as answered past may still get its late reply at ``now`` (`FORGET_AFTER`)."""
    return now <= p.deadline + FORGET_AFTER * (p.deadline - p.request.t)


class _Conn:
    __slots__ = ("answered", "client_closed", "doubts", "expired", "forgotten", "gap_seq", "lost", "pending")

    def __init__(self) -> None:
        self.pending: list[Pending] = []
        self.doubts: list[Doubt] = []
        self.expired: deque[Pending] = deque()
        #: timed-out requests taken as answered past (a doubt settled, or more than LATE_MEMORY
        #: expired): a reply that echoes one of them, and none of the requests it could answer,
        #: is that one's, late
        self.forgotten: deque[Pending] = deque(maxlen=LATE_MEMORY)
        self.client_closed = False
        self.answered = -1  #: seq of the newest request answered (the controller has moved past the older ones)
        #: seq of the last gap in the client's stream while its replies may still come
        self.gap_seq: int | None = None
        #: requests given up at a gap in the controller's stream whose replies may yet come
        self.lost = 0


class Session:
    """Pairs the requests and replies of every connection of one capture."""

    def __init__(self, timeout: float, *, fill: Fill | None = None) -> None:
        """``fill``: the native module's (`wire.frame.Fill`), to make the events of answered requests."""
        if timeout <= 0:
            raise ValueError(f"reply timeout must be positive, got {timeout}")
        self.timeout = timeout
        self._answered: Callable[[Message, Message, float, bool], Answered] = (
            Answered if fill is None else partial(fill, Answered)
        )
        self._fill = fill
        self._conns: dict[int, _Conn] = {}
        self._deadlines: deque[Pending] = deque()
        self._now = float("-inf")

    def _conn(self, conn: int) -> _Conn:
        c = self._conns.get(conn)
        if c is None:
            c = self._conns[conn] = _Conn()
        return c

    def moved(self, now: float) -> None:
        """Time moved to ``now`` with every deadline that passed on the way settled already (the
        check engine's lane, which drops the answered ones as `advance` does and stops before one
        still waiting): only the clock moves.  (`advance` here would time out a request sent at a
        time before ``now``, as records of a connection decided late are, before its time came.)"""
        if now > self._now:
            self._now = now

    def lane_state(self) -> tuple[dict[int, _Conn], deque[Pending], float]:
        """The connections' states, the deadlines in order and the reply timeout: what the check
        engine's native lane reads and changes as `sent` and `received`'s lone fast path do."""
        return self._conns, self._deadlines, float(self.timeout)

    @property
    def pending(self) -> int:
        return sum(len(c.pending) for c in self._conns.values())

    def advance(self, now: float) -> list[PairEvent]:
        """Time moved to ``now``: every request whose deadline has passed times out."""
        if now > self._now:
            self._now = now
        deadlines = self._deadlines
        if not deadlines or deadlines[0].deadline >= self._now:
            return []  # nothing due (the common case: called for every record)
        out: list[PairEvent] = []
        while deadlines and deadlines[0].deadline < self._now:
            p = deadlines.popleft()
            if p.resolved:
                continue
            conn = self._conns.get(p.request.conn)
            doubt = p.doubt
            if doubt is not None and conn is not None and p is not doubt.rival:
                if p is doubt.valid[-1]:  # no reply beyond the valid requests': the rival was ignored
                    out.extend(self._decide(conn, doubt))
                continue  # answered either way
            p.resolved = True
            if conn is not None:
                conn.pending.remove(p)
                if len(conn.expired) >= LATE_MEMORY:
                    conn.forgotten.append(conn.expired.popleft())
                conn.expired.append(p)
            out.append(TimedOut(p.request, p.expects, self._now - p.request.t, p.optional))
        return out

    def sent(self, request: Message, expects: tuple[int, ...], timeout: float | None = None) -> None:
        """The client sent a request documented to be answered by one of ``expects`` (within
        ``timeout``, default the session's)."""
        record = request.record
        conn = self._conns.get(record.conn) or self._conn(record.conn)
        # whether a controller answers a request that breaks its schema, or deviates from its
        # documented shape (fields left out or added), is undocumented: its reply is optional
        optional = not request.valid or bool(request.deviations)
        deadline = record.t + (self.timeout if timeout is None else timeout)
        fill = self._fill
        if fill is None:
            p = Pending(request, expects, deadline, optional)
        else:  # the same object in its slots' order (`Pending.__slots__`), without the constructor's code
            p = fill(Pending, deadline, None, expects, False, optional, request, False)
        conn.pending.append(p)
        self._deadlines.append(p)

    def received(self, reply: Message) -> list[PairEvent]:
        """The controller sent ``reply`` (a reply, push or unknown command): what it settles."""
        conn = self._conns.get(reply.record.conn) or self._conn(reply.record.conn)
        command = reply.command
        forgotten = conn.forgotten
        while forgotten and not _remembered(forgotten[0], reply.t):
            forgotten.popleft()
        waiting = conn.pending
        if len(waiting) == 1 and command in waiting[0].expects and not (conn.expired or conn.doubts or forgotten):
            # the one request waiting, answered, nothing late or in doubt (a client waiting for each
            # reply): what the general path below decides, without its searches
            return [self._answer(conn, waiting[0], reply)]
        pending = [p for p in waiting if command in p.expects]
        candidates = pending + [p for p in conn.expired if command in p.expects]
        if conn.forgotten and not any(_same_identity(p.request, reply) for p in candidates):
            old = next(
                (
                    q
                    for q in conn.forgotten
                    if command in q.expects and _remembered(q, reply.t) and _echoes(q.request, reply)
                ),
                None,
            )
            if old is not None:  # the late reply of a request taken as answered past
                conn.forgotten.remove(old)
                return [Late(old.request, reply, reply.t - old.request.t)]
        if len(candidates) > 1:
            # several requests this reply may answer: the oldest whose identity it echoes
            same = [p for p in candidates if _same_identity(p.request, reply)]
            if same:
                candidates = same
        out: list[PairEvent] = []
        if (
            len(candidates) > 1
            and any(p.gap for p in candidates)
            and any(not p.gap and not p.resolved for p in candidates)
        ):
            # it may answer a request sent after a gap in the controller's stream: the controller
            # answered past the gap, where the older ones' replies most likely were (taking it for
            # theirs would shift every later pair by one)
            out, candidates = self._given_up(conn, candidates, reply.t)
        if candidates:
            p = candidates[0]
            doubt = next((q.doubt for q in candidates if q.doubt is not None), None)
            if doubt is not None and (
                p.doubt is not None or p.resolved or not p.request.valid or p.request.seq > doubt.rival.request.seq
            ):
                return out + self._doubted(conn, doubt, candidates, reply)
            if not p.resolved and not p.request.valid:
                valid = next((q for q in candidates if not q.resolved and q.request.valid), None)
                if valid is not None and conn.answered > p.request.seq:
                    p = valid  # a newer request was answered: the invalid one was ignored
                elif valid is not None:  # the invalid request's reply, or the valid one's: not known yet
                    conn.doubts.append(Doubt(p, valid, reply))
                    return out
            if not p.resolved:
                rival = next(
                    (q for q in candidates if q.resolved and conn.answered < q.request.seq < p.request.seq), None
                )
                if rival is not None:  # the late reply of the timed-out request, or this one's
                    conn.doubts.append(Doubt(rival, p, reply))
                    return out
                doubtful = any(q.resolved and q.request.valid and q.request.seq < p.request.seq for q in candidates)
                return [
                    *out,
                    *self._settle(conn, before=p.request.seq),
                    self._answer(conn, p, reply, doubtful=doubtful),
                ]
            conn.expired.remove(p)
            return [*out, Late(p.request, reply, reply.t - p.request.t)]
        spec = reply.spec
        if spec is not None and spec.kind == "push":
            return []
        if conn.gap_seq is not None:
            # most likely the answer to a request the capture lost
            return [Unsolicited(reply, True)]
        if conn.lost and spec is not None and spec.kind == "reply":
            conn.lost -= 1  # most likely the reply of a request given up at a gap in the controller's stream
            return [Unsolicited(reply, True)]
        if conn.pending and (spec is None or spec.kind == "reply"):
            out = self._settle(conn)  # the controller moved on: what was in doubt is settled
            if conn.pending:
                p = self._resolve(conn, conn.pending[0])
                out.append(WrongReply(p.request, reply, p.expects, p.optional))
            else:
                out.append(Unsolicited(reply, False))
            return out
        return [Unsolicited(reply, False)]

    def corrupted(self, record: Record, error: DecodeError, command: int) -> PairEvent | None:
        """A controller frame with a readable header but a bad CRC: it answers its request (not one
        held in a doubt: which request it answers depends on how the doubt settles, as for
        `_given_up`; the broken frame is the controller's error either way)."""
        conn = self._conns.get(record.conn)
        if conn is None:
            return None
        for p in conn.pending:
            if command in p.expects and p.doubt is None:
                return Corrupted(self._resolve(conn, p).request, record, p.expects, error)
        return None

    def connection(self, record: Record, event: ConnEvent) -> list[PairEvent]:
        """An open/close/half_close/gap event of one connection."""
        kind = event.kind
        if kind == "gap" and record.dir == Direction.C2S:
            self._conn(record.conn).gap_seq = record.seq
            return []
        conn = self._conns.get(record.conn)
        if conn is None:
            return []
        if kind == "half_close" and record.dir == Direction.C2S:
            conn.client_closed = True
            return []
        if kind == "gap":
            # the reply may be in the lost bytes: waiting requests can no longer fail
            for p in conn.pending:
                p.optional = p.gap = True
            return []
        if kind in ("close", "half_close", "refused"):
            reason: UnansweredReason = "client_closed" if conn.client_closed else "closed"
            return self._drop(record.conn, conn, reason, record.t, keep=kind == "half_close")
        return []

    def finish(self, now: float | None = None) -> list[PairEvent]:
        """End of the capture (at ``now``, default the last time seen)."""
        end = self._now if now is None else max(now, self._now)
        out = self.advance(end) if now is not None else []
        for number in list(self._conns):
            out.extend(self._drop(number, self._conns[number], "end", end, keep=False))
        return out

    def _resolve(self, conn: _Conn, p: Pending) -> Pending:
        p.resolved = True
        conn.pending.remove(p)
        return p

    def _answer(self, conn: _Conn, p: Pending, reply: Message, *, doubtful: bool = False) -> Answered:
        if conn.gap_seq is not None and p.request.seq > conn.gap_seq:
            conn.gap_seq = None  # answering requests sent after the gap: all are seen again
        self._resolve(conn, p)
        request = p.request
        if request.record.seq > conn.answered:
            conn.answered = request.record.seq
        return self._answered(request, reply, reply.record.t - request.record.t, doubtful)

    def _doubted(self, conn: _Conn, doubt: Doubt, candidates: list[Pending], reply: Message) -> list[PairEvent]:
        """Another reply of a run in doubt: the next valid request's either way, or one too many."""
        last = doubt.valid[-1].request.seq
        after = next(
            (q for q in candidates if not q.resolved and q.request.valid and q.doubt is None and q.request.seq > last),
            None,
        )
        if after is not None:
            after.doubt = doubt
            doubt.valid.append(after)
            doubt.replies.append(reply)
            if len(doubt.valid) >= DOUBT_RUN:  # the controller answers on and on: the rival was ignored
                return self._decide(conn, doubt)
            return []
        return self._decide(conn, doubt, extra=reply)

    def _decide(self, conn: _Conn, doubt: Doubt, extra: Message | None = None) -> list[PairEvent]:
        """Settle a doubt: without ``extra`` the rival was ignored; with it, the rival was answered."""
        conn.doubts.remove(doubt)
        rival, valid, replies = doubt.rival, doubt.valid, doubt.replies
        for p in (rival, *valid):
            p.doubt = None
        if extra is None:
            timed_out = rival.resolved and rival.request.valid  # its late reply may be the first of these
            if timed_out and rival in conn.expired:  # answered past: its reply is not expected to come
                conn.expired.remove(rival)
                conn.forgotten.append(rival)
            return [self._answer(conn, p, r, doubtful=timed_out) for p, r in zip(valid, replies, strict=True)]
        first = replies[0]
        out: list[PairEvent] = []
        if rival.resolved:  # its (optional) timeout was already settled
            if rival in conn.expired:
                conn.expired.remove(rival)
            out.append(Late(rival.request, first, first.t - rival.request.t))
        else:
            out.append(self._answer(conn, rival, first))
        out += [self._answer(conn, p, r) for p, r in zip(valid, [*replies[1:], extra], strict=True)]
        return out

    def _given_up(self, conn: _Conn, candidates: list[Pending], now: float) -> tuple[list[PairEvent], list[Pending]]:
        """The candidates that waited across a gap in the controller's stream, older than one sent
        after it, are given up (``Unanswered("gap")``, optional); the others remain."""
        out: list[PairEvent] = []
        kept: list[Pending] = []
        for p in candidates:
            if p.gap and p.doubt is None:
                if not p.resolved:
                    self._resolve(conn, p)
                    out.append(Unanswered(p.request, p.expects, "gap", now - p.request.t, True))
                elif p in conn.expired:  # its optional timeout was reported already
                    conn.expired.remove(p)
                conn.lost += 1
            else:
                kept.append(p)
        return out, kept

    def _settle(self, conn: _Conn, before: int | None = None) -> list[PairEvent]:
        """Doubts whose valid requests are all older than ``before`` (all: None): the controller
        answers in order and has moved on past them, so the rival was ignored."""
        out: list[PairEvent] = []
        for doubt in list(conn.doubts):
            if before is None or doubt.valid[-1].request.seq < before:
                out += self._decide(conn, doubt)
        return out

    def _drop(self, number: int, conn: _Conn, reason: UnansweredReason, now: float, *, keep: bool) -> list[PairEvent]:
        out: list[PairEvent] = self._settle(conn)
        for p in conn.pending:
            p.resolved = True
            out.append(Unanswered(p.request, p.expects, reason, now - p.request.t, p.optional))
        conn.pending.clear()
        conn.expired.clear()
        conn.forgotten.clear()
        if not keep:
            del self._conns[number]
        return out


#: the items that are messages (a tuple: `isinstance` with it is cheaper than with a union, per record)
_MESSAGE_ITEMS: Final = (Frame, PayloadError)


def feed(
    session: Session,
    reader: MessageReader,
    record: Record,
    timeout: float | None = None,
    awaited: set[int] | None = None,
    message: Message | None = None,
) -> list[PairEvent]:
    """Feed one record to ``session`` as the rule engine does, after the time it was made; the
    events it settles.

    Requests (read by ``reader``) whose profile entry documents a reply are sent to the session,
    with ``timeout`` (default the session's); their numbers go into ``awaited`` when given.
    Replies, controller frames with a bad CRC and connection events are handed on.  ``message``:
    the record's message when the caller has read it already (a reply needs no schema verdict:
    the pairing looks at a request's validity only).
    """
    events = session.advance(record.t)
    item = record.item
    if isinstance(item, _MESSAGE_ITEMS):
        msg = reader.read(record, item) if message is None else message
        if record.dir == Direction.C2S:
            spec = msg.spec
            expects = spec.replies_for(msg.payload) if spec is not None and spec.kind == "request" else ()
            if expects:
                session.sent(msg, expects, timeout)
                if awaited is not None:
                    awaited.add(record.seq)
        else:
            events += session.received(msg)
    elif isinstance(item, DecodeError):
        command = header_command(item) if record.dir == Direction.S2C and item.kind == "crc" else None
        broken = None if command is None else session.corrupted(record, item, command)
        if broken is not None:
            events.append(broken)
    elif isinstance(item, ConnEvent):
        events += session.connection(record, item)
    return events
