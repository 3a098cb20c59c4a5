"""A blocking TCP client of one controller: the certifier's IO shell.

Everything it writes and reads becomes `trace.Record`s handed, in order, to the observers of a
`TraceSink` (the MCAP recorder, the rule engine): what is sent is decoded by a c2s
`FrameDecoder` exactly as written, so a deliberately broken frame is recorded as the decode
error it is.  A background reader thread decodes the controller's bytes and sends the heartbeat
(0x7266 with the epoch-ms time) whenever nothing was written for the heartbeat interval, so a
connection stays open across idle periods longer than the controller's timeout.

`Client.request()` sends a request and waits for what `session.Session` (the pairing `check`
uses) says of it: every record the client makes or reads is fed, as it is numbered and with its
own time, to one Session, and a request's `Answer` is the `PairEvent` the Session gives for that
request (answered, wrong reply, corrupt reply, timed out, unanswered when the connection
closed), never a reply the Session paired with another request (a late one, say).
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any, Literal

from ..errors import UsageError
from ..protocol.catalog import Profile
from ..trace.messages import MessageReader
from ..trace.observer import RecordSink
from ..trace.pairing import Answered, Corrupted, PairEvent, Session, TimedOut, Unanswered, WrongReply, feed
from ..trace.records import ConnEvent, Direction, Item, Record
from ..wire.frame import (
    Frame,
    FrameDecoder,
    encode,
    parse_payload,
    payload_bytes,
)

Outcome = Literal["answered", "wrong", "corrupt", "timeout", "closed", "sent"]
_READ_SIZE = 65536
_POLL = 0.1  #: longest uninterrupted wait (Ctrl-C and heartbeats are looked at this often)
_INBOX = 4096  #: s2c records kept for the next answer's `seen`


class Interrupted(KeyboardInterrupt):
    """The user asked to stop (the stop event was set); raised at the next safe point.

    The first Ctrl-C itself, deferred: a KeyboardInterrupt like the second one, not an error."""


class TargetUnreachable(UsageError, ConnectionError):
    """The controller did not accept the connection: a usage error (an unreachable target)."""


class NotConnected(UsageError, ConnectionError):
    """A request while no connection is open (the controller closed it): a usage error should it
    ever end a run (an unreachable target); the driver reconnects."""


class TraceSink:
    """Numbers records and hands them to every observer in order (thread-safe).

    Records emitted before `attach` are held and replayed to the observers it attaches.
    """

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self.clock = clock
        self._lock = threading.Lock()
        self._observers: list[RecordSink] = []
        self._held: list[Record] | None = []
        self._seq = 0
        self._conn = 0

    def attach(self, observers: Iterable[RecordSink]) -> None:
        with self._lock:
            self._observers.extend(observers)
            held, self._held = self._held or [], None
            for record in held:
                for observer in self._observers:
                    observer(record)

    def next_conn(self) -> int:
        with self._lock:
            self._conn += 1
            return self._conn

    @property
    def count(self) -> int:
        return self._seq

    def emit(self, conn: int, direction: Direction | None, item: Item) -> Record:
        with self._lock:
            record = Record(self._seq, self.clock(), conn, direction, item)
            self._seq += 1
            if self._held is not None:
                self._held.append(record)
            for observer in self._observers:
                observer(record)
            return record


@dataclass(frozen=True, slots=True)
class Answer:
    """How one request went: the Session's event for it, in the driver's words."""

    request: Record  #: the request's c2s record
    outcome: Outcome
    reply: Record | None = None  #: the reply (or what was meant to be it: a corrupt frame)
    payload: Any = None  #: the reply's parsed payload, when answered
    #: every s2c record and connection event since the previous answer, up to this one's reply
    seen: tuple[Record, ...] = ()
    waited: float = 0.0
    sent: tuple[Record, ...] = ()  #: every c2s record the request's bytes made (a broken frame before it)
    event: PairEvent | None = None  #: what the Session said of the request (None: nothing to wait for)

    @property
    def doubtful(self) -> bool:
        """Answered, but maybe by an older request's late reply (`pairing.Answered.doubtful`): what
        the reply says is not judged."""
        return isinstance(self.event, Answered) and self.event.doubtful

    @property
    def frames(self) -> tuple[int, ...]:
        return (self.request.seq,) if self.reply is None else (self.request.seq, self.reply.seq)


@dataclass(slots=True)
class Heartbeat:
    """One automatic heartbeat: when it went out and what answered it."""

    time_ms: int
    sent: Record | None
    sent_at: float
    answer: Record | None = None
    wrong: list[Record] | None = None  #: 0x7267s carrying another time


class Client:
    def __init__(
        self,
        host: str,
        port: int,
        profile: Profile,
        sink: TraceSink,
        *,
        timeout: float | None = None,
        rate: float | None = None,
        heartbeat_interval: float | None = None,
        connect_timeout: float = 5.0,
        guard: Callable[[int, bytes], None] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        hb = profile.heartbeat
        self.host, self.port = host, port
        self.profile = profile
        self.sink = sink
        self.timeout = profile.reply_timeout if timeout is None else timeout
        self.min_gap = 0.0 if not rate else 1.0 / rate
        self.heartbeat_interval = float(
            heartbeat_interval if heartbeat_interval is not None else hb.get("client_interval_s", 1.5)
        )
        self.heartbeat_request = int(hb.get("request", 0x7266))
        self.heartbeat_reply = int(hb.get("reply", 0x7267))
        self.heartbeat_field = str(hb.get("field", "time"))
        self.connect_timeout = connect_timeout
        self.guard = guard
        self.stop = stop
        self.conn = 0
        self.heartbeats: list[Heartbeat] = []
        self._sock: socket.socket | None = None
        self._reader: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._inbox: list[Record] = []
        self._ended = True
        self._closing = False
        self._c2s = FrameDecoder(profile.max_payload, check_payload=True)
        self._s2c = FrameDecoder(profile.max_payload, check_payload=True)
        self._last_write = 0.0
        self._last_request = 0.0
        self._messages = MessageReader(profile)
        self._session = Session(self.timeout)
        #: request seq -> what the Session said of it, until `request()` takes it (or the next starts)
        self._events: dict[int, PairEvent] = {}
        self._awaited: set[int] = set()  #: the requests the Session waits for a reply to (since the last request)

    # -- connection -------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return not self._ended

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def connect(self) -> None:
        """Open a (new) connection; `TargetUnreachable` when the controller does not accept it."""
        self.close()
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except OSError as exc:
            raise TargetUnreachable(f"cannot connect to {self.address}: {exc.strerror or exc}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(max(self.timeout, 5.0))  # bounds a blocked write; reads wait in select()
        self.conn = self.sink.next_conn()
        self._c2s = FrameDecoder(self.profile.max_payload, check_payload=True)
        self._s2c = FrameDecoder(self.profile.max_payload, check_payload=True)
        self._sock, self._ended, self._closing = sock, False, False
        self._emit(None, ConnEvent("open", self.address))
        self._last_write = time.monotonic()
        self._reader = threading.Thread(target=self._read_loop, name=f"proto-probe-client-{self.conn}", daemon=True)
        self._reader.start()

    def close(self) -> None:
        """Close our side (a no-op when not connected); the reader thread is joined."""
        sock, reader = self._sock, self._reader
        if sock is None:
            return
        self._closing = True
        if not self._ended:  # our side ends first: an observer must not take it for the controller's doing
            with self._send_lock:
                self._emit(Direction.C2S, ConnEvent("half_close", "certify closed its side"))
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
        if reader is not None and reader is not threading.current_thread():
            reader.join(5.0)
        sock.close()
        self._sock = self._reader = None
        self._end("closed by certify")

    def _end(self, why: str) -> None:
        with self._send_lock, self._cond:
            if self._ended:
                return
            self._ended = True
            for item in self._c2s.close():
                self._emit(Direction.C2S, item)
            for item in self._s2c.close():
                self._emit(Direction.S2C, item)
            self._emit(None, ConnEvent("close", why))

    # -- sending ----------------------------------------------------------------------------------

    def send(
        self, command: int, payload: Any = None, *, raw: bytes | None = None, timeout: float | None = None
    ) -> list[Record]:
        """Send one frame (``raw``: these payload bytes as they are); the c2s records it made.

        A request is paired all the same (``timeout``: its reply timeout, default the client's).
        """
        body = payload_bytes(payload) if raw is None else raw
        if self.guard is not None:
            self.guard(command, body)
        self._pace()
        value = payload.get(self.heartbeat_field) if isinstance(payload, dict) else None
        if command == self.heartbeat_request and isinstance(value, int):
            return self._write_heartbeat(value, encode(command, body), blocking=True, timeout=timeout)
        return self._write(encode(command, body), timeout=timeout)

    def _write_heartbeat(
        self, time_ms: int, data: bytes, *, blocking: bool, timeout: float | None = None
    ) -> list[Record]:
        # listed before the bytes leave: the answer may arrive before _write returns
        hb = Heartbeat(time_ms, None, time.monotonic())
        self.heartbeats.append(hb)
        records = self._write(data, blocking=blocking, timeout=timeout)
        if records:
            hb.sent = records[-1]
        else:
            self.heartbeats.remove(hb)
        return records

    def send_bytes(self, data: bytes) -> list[Record]:
        """Send arbitrary bytes (a broken frame, garbage): the caller vouches they are safe."""
        self._pace()
        return self._write(data)

    def _pace(self) -> None:
        self._check_stop()
        if self.min_gap:
            wait = self._last_request + self.min_gap - time.monotonic()
            if wait > 0:
                self._sleep(wait)
            self._last_request = time.monotonic()

    def _write(self, data: bytes, *, blocking: bool = True, timeout: float | None = None) -> list[Record]:
        if not self._send_lock.acquire(blocking=blocking):
            return []
        try:
            sock = self._sock
            if sock is None or self._ended:
                return []
            # records before the bytes leave: a reply can never be numbered before its request
            records = [self._emit(Direction.C2S, item, timeout) for item in self._c2s.feed(data)]
            self._last_write = time.monotonic()
            with contextlib.suppress(OSError):  # the reader sees the connection end and records it
                sock.sendall(data)
            return records
        finally:
            self._send_lock.release()

    # -- requests and their pairing ---------------------------------------------------------------

    def request(
        self, command: int, payload: Any = None, *, timeout: float | None = None, raw: bytes | None = None
    ) -> Answer:
        """Send a request and wait for what the Session says of it (``timeout``: its own)."""
        if not self.connected:
            raise NotConnected(f"not connected to {self.address}")
        wait = self.timeout if timeout is None else timeout
        with self._cond:  # older requests' events: nobody waits for them any more
            self._events.clear()
            self._awaited.clear()
        records = self.send(command, payload, raw=raw, timeout=wait)
        request = next((r for r in records if r.command == command), records[-1] if records else None)
        if request is None:
            raise NotConnected(f"not connected to {self.address}")
        with self._cond:
            awaited = request.seq in self._awaited
        if not awaited:  # no reply documented: nothing to wait for
            return Answer(request, "sent", sent=tuple(records))
        return replace(self._wait(request, wait), sent=tuple(records))

    def _wait(self, request: Record, timeout: float) -> Answer:
        start = time.monotonic()
        while True:
            with self._cond:
                event = self._events.pop(request.seq, None)
                now = self.sink.clock()
                left = request.t + timeout - now
                if event is None and left < 0:  # the deadline passed with no record to say so
                    for e in self._session.advance(now):
                        self._settled(e)
                    event = self._events.pop(request.seq, None)
                    if event is None and left < -timeout:  # never: the Session settles every deadline
                        return Answer(request, "timeout", None, None, (), time.monotonic() - start)
                if event is not None:
                    return self._answer(request, event, time.monotonic() - start)
                self._cond.wait(min(max(left, 0.001), _POLL))
            self._check_stop()

    def _answer(self, request: Record, event: PairEvent, waited: float) -> Answer:
        reply: Record | None = None
        payload = None
        if isinstance(event, Answered):
            reply = event.reply.record
            outcome: Outcome = "answered" if event.reply.error is None else "corrupt"
            if outcome == "answered" and isinstance(reply.item, Frame):
                payload = parse_payload(reply.item)[0]  # our own copy: the Session's is shared
        elif isinstance(event, WrongReply):
            outcome, reply = "wrong", event.reply.record
        elif isinstance(event, Corrupted):
            outcome, reply = "corrupt", event.record
        elif isinstance(event, TimedOut):
            outcome = "timeout"
        else:
            outcome = "closed"
        last = reply.seq if reply is not None else self.sink.count
        seen = tuple(r for r in self._inbox if r.seq <= last)
        del self._inbox[: len(seen)]
        return Answer(request, outcome, reply, payload, seen, waited, event=event)

    def _emit(self, direction: Direction | None, item: Item, timeout: float | None = None) -> Record:
        """Number a record, hand it to the observers and to the Session, in one step (so that
        the Session sees the records in order and no later than the time they were made)."""
        with self._cond:
            record = self.sink.emit(self.conn, direction, item)
            for event in self._pair(record, timeout):
                self._settled(event)
            if direction != Direction.C2S:
                self._inbox.append(record)
                if len(self._inbox) > _INBOX:  # nobody asked for a while: the oldest go
                    del self._inbox[: len(self._inbox) - _INBOX]
            self._cond.notify_all()
            return record

    def _pair(self, record: Record, timeout: float | None) -> list[PairEvent]:
        """Feed one record to the Session as the rule engine feeds it (`pairing.feed`)."""
        return feed(self._session, self._messages, record, timeout, self._awaited)

    def _settled(self, event: PairEvent) -> None:
        if isinstance(event, Answered | WrongReply | TimedOut | Corrupted | Unanswered):
            self._events[event.request.seq] = event

    # -- idling and the heartbeat -----------------------------------------------------------------

    def idle(self, seconds: float) -> None:
        """Stay connected and quiet (but for heartbeats) for ``seconds``."""
        self._sleep(seconds)

    def _sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self._check_stop()
            if self.stop is not None:
                self.stop.wait(min(left, _POLL))
            else:
                time.sleep(min(left, _POLL))
        self._check_stop()

    def _check_stop(self) -> None:
        if self.stop is not None and self.stop.is_set():
            raise Interrupted("stopped")

    def _read_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        why = "closed by the controller"
        while not self._closing:
            due = self._last_write + self.heartbeat_interval - time.monotonic()
            try:
                readable, _, _ = select.select([sock], [], [], max(0.01, min(due, _POLL)))
                data = sock.recv(_READ_SIZE) if readable else None
            except (OSError, ValueError) as exc:
                data, why = b"", f"connection error: {exc}"
            if data == b"":
                if not self._closing:
                    self._end(why)
                return
            if data:
                self._received(data)
            if self._last_write + self.heartbeat_interval <= time.monotonic():
                self._heartbeat()

    def _received(self, data: bytes) -> None:
        for item in self._s2c.feed(data):
            record = self._emit(Direction.S2C, item)
            if isinstance(item, Frame) and item.command == self.heartbeat_reply:
                self._heartbeat_answered(record, item)

    def _heartbeat(self) -> None:
        now_ms = int(time.time() * 1000)
        if self.heartbeats and self.heartbeats[-1].time_ms >= now_ms:
            now_ms = self.heartbeats[-1].time_ms + 1  # distinct times, so answers match one heartbeat
        self._write_heartbeat(
            now_ms, encode(self.heartbeat_request, payload_bytes({self.heartbeat_field: now_ms})), blocking=False
        )

    def _heartbeat_answered(self, record: Record, frame: Frame) -> None:
        payload, _ = parse_payload(frame)
        value = payload.get(self.heartbeat_field) if isinstance(payload, dict) else None
        for hb in reversed(self.heartbeats):
            if hb.answer is None and hb.time_ms == value:
                hb.answer = record
                return
        pending = next((hb for hb in self.heartbeats if hb.answer is None), None)
        if pending is not None:
            pending.wrong = [*(pending.wrong or []), record]

    def unanswered_heartbeats(self, older_than: float | None = None) -> list[Heartbeat]:
        """Heartbeats sent at least ``older_than`` (default the reply timeout) ago and not answered."""
        limit = time.monotonic() - (self.timeout if older_than is None else older_than)
        return [hb for hb in list(self.heartbeats) if hb.answer is None and hb.sent is not None and hb.sent_at <= limit]
