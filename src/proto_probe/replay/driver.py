"""The replay's IO shell: one TCP connection per recorded connection, frames re-sent in order.

Single-threaded on purpose (no reader thread, no hand-off per reply): a request is written, then
the socket is read until the pairing (`check/outcomes.Pairer`, the one `Session` policy) settles it, the
reply timeout passes or the target closes.  While waiting (``--timing recorded``, or a slow
reply) the heartbeat goes out whenever nothing was written for the profile's client interval,
so an idle recording does not make the target drop the connection.  Every frame written or read
becomes a `Record` of the new session, numbered in order (the rule engine and ``--record`` read
them).

Lean per request, since this is replay's own cost on the wire (docs/replay.md, "Performance"):
a recorded frame is recorded as the plan's `Step.frame`, not decoded again; a read that holds
whole frames is cut into them directly (the decoder only for the rest); each reply's payload is
parsed once, through the reader's cache (`MessageReader.parse`: a reply the recording holds
byte for byte is not parsed at all, and its parse is the recorded one, which `compare` then
knows equal at once), and that parse is the pairing's and the comparison's (a reply needs no
schema verdict to be paired; the rule engine judges it after the wire part);
the socket is non-blocking, so a read is one ``poll`` and one ``recv`` and a write one ``send``;
and the cyclic garbage collector is paused for the wire part (`collector_paused`).
"""

from __future__ import annotations

import contextlib
import gc
import json
import select
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from ..protocol.catalog import Profile
from ..trace.messages import Message, MessageReader
from ..trace.records import ConnEvent, Direction, Item, Record
from ..wire.frame import (
    CRC,
    HEADER_SIZE,
    OVERHEAD,
    Decoded,
    Frame,
    FrameDecoder,
    encode,
    header_at,
    is_whole_frame,
    parse_payload,
)
from .plan import UNKNOWN, ConnPlan, Pairer, Seen

_READ_SIZE = 65536
#: after the last frame the client ends its side and reads until the target closes, at most this long
DRAIN_S = 0.5


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """The cyclic garbage collector off while the block runs (and on again after, if it was).

    The wire part allocates records, frames and messages that all live to the end of the replay
    and form no cycles (reference counting frees the rest): the collector's passes over that
    growing heap find nothing and took about a quarter of the driver's CPU per request.  Its
    first pass after the block collects whatever the block left.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class TargetLost(ConnectionError):
    """The target refused a connection (or vanished) before the replay was done."""


@dataclass
class ConnResult:
    """What the target did on one replayed connection."""

    conn: int  #: the connection's number in the new session
    seen: dict[int, Seen] = field(default_factory=dict)  #: recorded request seq -> what it got now
    extra: dict[int, list[Seen]] = field(default_factory=dict)  #: recorded seq -> unsolicited after it
    sent: int = 0
    #: the recorded seq of the last frame sent before the target closed (None: it did not close first)
    closed_after: int | None = None
    not_sent: int = 0  #: frames left unsent because the target closed
    heartbeats: int = 0  #: keep-alive heartbeats the driver added


class Driver:
    """Replays connection plans against one target, into one new session's records."""

    def __init__(
        self,
        host: str,
        port: int,
        profile: Profile,
        *,
        timeout: float,
        timing: str = "fast",
        connect_timeout: float = 5.0,
        clock: Callable[[], float] = time.time,
        reader: MessageReader | None = None,
    ) -> None:
        hb = profile.heartbeat
        self.host, self.port = host, port
        self.profile = profile
        self.timeout = timeout
        self.timing = timing
        self.connect_timeout = connect_timeout
        self.clock = clock
        self.heartbeat_interval = float(hb.get("client_interval_s", 1.5))
        self.heartbeat_request = int(hb.get("request", 0x7266))
        self.heartbeat_field = str(hb.get("field", "time"))
        self.records: list[Record] = []
        self.pairer = Pairer(profile, timeout, reader)
        self.specs = profile.messages
        #: bounds a write the target does not take (the socket is non-blocking)
        self.write_timeout = max(timeout, 5.0)
        self._conn = 0
        self._hb_ms = 0

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    # -- records ----------------------------------------------------------------------------------
    def _emit(self, direction: Direction | None, item: Item, message: Message | None = None) -> Record:
        record = Record(len(self.records), self.clock(), self._conn, direction, item)
        self.records.append(record)
        self.pairer.feed(record, self.timeout if direction == Direction.C2S else None, message)
        return record

    def _reply(self, item: Decoded) -> None:
        """A controller frame (or decode error) read: recorded and paired, its payload parsed once."""
        if type(item) is not Frame:
            self._emit(Direction.S2C, item)
            return
        payload, error = self.pairer.reader.parse(item)
        if error is not None:  # not JSON: the error as the decoder gives it (the cached one is an earlier frame's)
            fresh = parse_payload(item)[1]
            self._emit(Direction.S2C, error if fresh is None else fresh)
            return
        record = Record(len(self.records), self.clock(), self._conn, Direction.S2C, item)
        self.records.append(record)
        self.pairer.feed(record, None, Message(record, item.command, self.specs.get(item.command), payload))

    # -- one connection ---------------------------------------------------------------------------
    def replay(self, plan: ConnPlan) -> ConnResult:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except OSError as exc:
            raise TargetLost(f"cannot connect to {self.address}: {exc.strerror or exc}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)  # reads wait in poll(), a blocked write is bounded by write_timeout
        self._conn += 1
        conn = _Conn(self, sock, ConnResult(self._conn))
        self._emit(None, ConnEvent("open", self.address))
        try:
            conn.run(plan)
        finally:
            conn.finish()
        return conn.result


class _Conn:
    def __init__(self, driver: Driver, sock: socket.socket, result: ConnResult) -> None:
        d = driver
        self.d = d
        self.sock = sock
        self.result = result
        self.c2s = FrameDecoder(d.profile.max_payload, check_payload=True)
        self.s2c = FrameDecoder(d.profile.max_payload)  #: payloads are checked as they are parsed (`_reply`)
        self.poll = select.poll()
        self.poll.register(sock, select.POLLIN)
        self.ended = False
        self.last_write = time.monotonic()
        self.step_of: dict[int, int] = {}  #: new c2s seq -> recorded seq (heartbeats: the last step's)
        self.last_step = -1
        self.own: set[int] = set()  #: the driver's own keep-alive heartbeats
        self.closing = False  #: we ended our side: the target's close is the answer, not a loss

    def run(self, plan: ConnPlan) -> None:
        start = time.monotonic()
        steps = plan.steps
        for i, step in enumerate(steps):
            if step.skipped is not None:
                continue
            if self.ended:
                self.result.not_sent = sum(1 for s in steps[i:] if s.skipped is None)
                return
            if self.d.timing == "recorded":
                self.wait_until(start + step.offset)
                if self.ended:
                    self.result.not_sent = sum(1 for s in steps[i:] if s.skipped is None)
                    return
            self.last_step = step.seq
            seqs = self.write(step.data, step.seq, step.frame)
            self.result.sent += 1
            awaited = self.d.pairer.awaited
            for seq in seqs:
                if seq in awaited:
                    self.wait_for(seq)

    def write(self, data: bytes, step: int, whole: Frame | None = None) -> list[int]:
        """Send ``data`` (``whole``: the frame it is, which spares decoding it again)."""
        if whole is not None and self.c2s.idle:
            frame = Frame(whole.command, whole.payload, self.c2s.offset)
            self.c2s.skip(len(data))
            records = [self.d._emit(Direction.C2S, frame)]
        else:
            records = [self.d._emit(Direction.C2S, item) for item in self.c2s.feed(data)]
        for r in records:
            self.step_of[r.seq] = step
        self.last_write = time.monotonic()
        try:
            self.send(data)
        except OSError:
            self.read(0.0)  # the target is gone: its close is read and recorded
        return [r.seq for r in records]

    def send(self, data: bytes) -> None:
        """All of ``data`` on the non-blocking socket; TimeoutError when the target has not taken it
        all within ``write_timeout`` (as ``sendall`` on a socket with that timeout would)."""
        try:
            sent = self.sock.send(data)
        except BlockingIOError:  # the target's window is full: wait for it below
            sent = 0
        if sent == len(data):
            return
        view = memoryview(data)
        deadline = time.monotonic() + self.d.write_timeout
        while sent < len(data):
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [self.sock], [], left)[1]:
                raise TimeoutError(f"the target did not take the data within {self.d.write_timeout:g} s")
            with contextlib.suppress(BlockingIOError):
                sent += self.sock.send(view[sent:])

    def wait_for(self, seq: int) -> None:
        """Read until request ``seq`` is settled (replied, timed out, or the connection ended)."""
        pairer = self.d.pairer
        while seq not in pairer.seen and not self.ended:
            request_t = self.d.records[seq].t
            left = request_t + self.d.timeout - self.d.clock()
            if left < 0:
                pairer.advance(self.d.clock())
                if seq not in pairer.seen:  # never: the Session settles every deadline
                    pairer.seen[seq] = Seen("none")
                return
            self.read(left)

    def wait_until(self, due: float) -> None:
        while not self.ended and (left := due - time.monotonic()) > 0:
            self.read(left)

    def read(self, limit: float) -> None:
        """Wait up to ``limit`` seconds for bytes (heartbeating when due) and decode them."""
        due = self.last_write + self.d.heartbeat_interval - time.monotonic()
        if due <= 0:
            self.heartbeat()
            due = self.d.heartbeat_interval
        try:
            ready = self.poll.poll(max(0.0, min(limit, due)) * 1000.0)
            data = self.sock.recv(_READ_SIZE) if ready else None
        except BlockingIOError:  # readiness without data
            data = None
        except (OSError, ValueError):
            data = b""
        if data == b"":
            self.end("closed by the target")
        elif data:
            for item in self.frames(data):
                self.d._reply(item)

    def frames(self, data: bytes) -> list[Decoded]:
        """The frames and errors of ``data`` as the decoder gives them: the whole frames it starts
        with are cut out directly (the common case), the rest goes through the decoder."""
        decoder = self.s2c
        pos, n = 0, len(data)
        out: list[Decoded] = []
        if decoder.idle:
            base, max_payload = decoder.offset, self.d.profile.max_payload
            while pos < n and is_whole_frame(data, pos, max_payload):
                length, command = header_at(data, pos)
                end = pos + OVERHEAD + length
                out.append(Frame(command, data[pos + HEADER_SIZE : end - CRC.size], base + pos))
                pos = end
            decoder.skip(pos)
        if pos < n:
            out += decoder.feed(data[pos:] if pos else data)
        return out

    def heartbeat(self) -> None:
        ms = max(int(time.time() * 1000), self.d._hb_ms + 1)
        self.d._hb_ms = ms
        body = json.dumps({self.d.heartbeat_field: ms}).encode()
        self.result.heartbeats += 1
        self.own.update(self.write(encode(self.d.heartbeat_request, body), self.last_step))

    def end(self, why: str) -> None:
        if self.ended:
            return
        self.ended = True
        if self.result.closed_after is None and not self.closing:
            self.result.closed_after = self.last_step
        for item in self.s2c.close():
            self.d._reply(item)
        self.d._emit(Direction.S2C, ConnEvent("half_close", why))

    def finish(self) -> None:
        """End our side, read what the target still sends (briefly), close, collect the results."""
        d = self.d
        if not self.ended:
            self.closing = True
            for item in self.c2s.close():
                d._emit(Direction.C2S, item)
            d._emit(Direction.C2S, ConnEvent("half_close", "replay ended its side"))
            with contextlib.suppress(OSError):
                self.sock.shutdown(socket.SHUT_WR)
            deadline = time.monotonic() + DRAIN_S
            while not self.ended and (left := deadline - time.monotonic()) > 0:
                self.read(left)
            self.ended = True
        self.sock.close()
        d._emit(None, ConnEvent("close", ""))
        pairer = d.pairer
        for new_seq, step in self.step_of.items():
            if new_seq in self.own:
                pass
            elif new_seq not in pairer.awaited:
                self.result.seen.setdefault(step, Seen("none"))
            elif step not in self.result.seen or self.result.seen[step].kind == "none":
                self.result.seen[step] = pairer.seen.get(new_seq, UNKNOWN)
            for extra in pairer.extra.get(new_seq, ()):
                self.result.extra.setdefault(step, []).append(extra)
        for step_seq in set(self.step_of.values()):
            self.result.seen.setdefault(step_seq, UNKNOWN)
