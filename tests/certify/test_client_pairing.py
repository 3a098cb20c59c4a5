"""The certifier's client pairs replies through `session.Session`: late replies, replies just
after a timeout and in-order late replies of other commands never answer the wrong request.

A scripted controller on 127.0.0.1 answers each request when its script says so, and owns the
clock the client stamps its records with: a timeout happens because the script moved time past
the deadline, not because the test slept, so every test takes the same path on any machine.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from proto_probe.certify.client import Answer, Client, TraceSink
from proto_probe.check.engine import RuleEngine
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.pairing import Answered, Late, TimedOut
from proto_probe.trace.records import Direction, Record
from proto_probe.wire.frame import Frame, FrameDecoder, encode, payload_bytes
from tests.helpers.traces import ident, payload

PROFILE = load_profile()
TIMEOUT = 2.0


class Clock:
    """The client's record clock, moved only by the scripted controller."""

    def __init__(self, now: float = 1765600000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


Script = Callable[[Frame, Callable[[int, Any], None], Clock], None]


@contextmanager
def controller(script: Script, clock: Clock) -> Iterator[tuple[str, int]]:
    """A TCP peer that calls ``script(request, send, clock)`` for every frame it receives.  What the
    script raises (a failed assert) is raised in the test's thread once the test's body is done."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    failures: list[BaseException] = []

    def serve() -> None:
        try:
            sock, _ = server.accept()
        except OSError:  # closed before a client came: the test's body says why
            return
        decoder = FrameDecoder(PROFILE.max_payload)

        def send(command: int, body: Any) -> None:
            sock.sendall(encode(command, payload_bytes(body)))

        try:
            with sock:
                while data := sock.recv(65536):
                    for item in decoder.feed(data):
                        if isinstance(item, Frame):
                            script(item, send, clock)
        except OSError:  # the client went away: what it saw is the test's to assert
            pass
        except BaseException as exc:
            failures.append(exc)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[:2]
    finally:
        server.close()
        thread.join(5)
    if failures:
        raise failures[0]


class Records:
    def __init__(self) -> None:
        self.all: list[Record] = []
        self.got = threading.Semaphore(0)  #: released for every frame the client records from the controller

    def __call__(self, record: Record) -> None:
        self.all.append(record)
        if record.dir == Direction.S2C:
            self.got.release()

    def replies(self, command: int) -> list[Record]:
        return [r for r in self.all if r.dir == Direction.S2C and r.command == command]


def connect(address: tuple[str, int], clock: Clock, records: Records) -> Client:
    sink = TraceSink(clock)
    sink.attach([records])
    client = Client(address[0], address[1], PROFILE, sink, timeout=TIMEOUT, heartbeat_interval=600.0)
    client.connect()
    return client


def inquiry_reply(mark: float) -> dict[str, Any]:
    """A 0x4832 told apart from another by one value."""
    body = {**payload(0x4832), **ident(conveyor=8)}
    body["position"] = {**body["position"], "posX": mark}
    return body


def judged_by_check(records: list[Record]) -> list[str]:
    """What `check`'s rule engine says about the same records: one policy, one verdict."""
    engine = RuleEngine(PROFILE, reply_timeout=TIMEOUT)
    return sorted({f.rule for f in engine.run(records) if f.severity == "error"})


def test_a_reply_just_after_the_timeout_is_late_and_the_next_request_gets_its_own() -> None:
    clock, records = Clock(), Records()
    asked: list[int] = []

    def script(frame: Frame, send: Callable[[int, Any], None], clock: Clock) -> None:
        asked.append(frame.command)
        if len(asked) == 1:
            clock.now += TIMEOUT + 0.001  # just past the deadline
            send(0x4832, inquiry_reply(1.0))
        else:
            send(0x4832, inquiry_reply(2.0))

    with controller(script, clock) as address:
        client = connect(address, clock, records)
        first = client.request(0x4831, ident(conveyor=8))
        second = client.request(0x4831, ident(conveyor=8))
        client.close()
    assert first.outcome == "timeout" and isinstance(first.event, TimedOut) and first.reply is None
    late, own = records.replies(0x4832)
    assert second.outcome == "answered" and second.reply is own and second.payload["position"]["posX"] == 2.0
    assert isinstance(second.event, Answered) and second.event.reply.record is own
    assert late.t > first.request.t + TIMEOUT


def test_a_reply_at_the_deadline_is_in_time() -> None:
    clock, records = Clock(), Records()

    def script(frame: Frame, send: Callable[[int, Any], None], clock: Clock) -> None:
        clock.now += TIMEOUT
        send(0x4832, inquiry_reply(1.0))

    with controller(script, clock) as address:
        client = connect(address, clock, records)
        answer = client.request(0x4831, ident(conveyor=8))
        client.close()
    assert answer.outcome == "answered" and answer.reply is records.replies(0x4832)[0]


def late_in_order(
    first: tuple[int, Any, int, Any], second: tuple[int, Any, int, Any]
) -> tuple[Answer, Answer, Records]:
    """Two requests; the controller answers the first only after the second came, both in order."""
    clock, records = Clock(), Records()
    held: list[tuple[int, Any]] = []

    def script(frame: Frame, send: Callable[[int, Any], None], clock: Clock) -> None:
        if not held:
            held.append((first[2], first[3]))
            clock.now += TIMEOUT + 0.5  # the first request times out at the client
            return
        for command, body in (*held, (second[2], second[3])):
            send(command, body)

    with controller(script, clock) as address:
        client = connect(address, clock, records)
        a = client.request(first[0], first[1])
        b = client.request(second[0], second[1])
        client.close()
    return a, b, records


def test_a_late_reply_followed_by_the_next_requests_reply_answers_nothing_else() -> None:
    a, b, records = late_in_order(
        (0x4831, ident(conveyor=8), 0x4832, inquiry_reply(1.0)), (0x4831, ident(conveyor=8), 0x4832, inquiry_reply(2.0))
    )
    late, own = records.replies(0x4832)
    assert a.outcome == "timeout"
    assert b.outcome == "answered" and b.reply is own and b.payload["position"]["posX"] == 2.0
    assert isinstance(b.event, Answered) and b.event.reply.record is own and b.event.request.record is b.request
    assert late not in (a.reply, b.reply)
    assert judged_by_check(records.all) == ["PAIR-REPLY"]


def test_late_in_order_replies_of_two_commands_are_not_mispaired() -> None:
    point = {**payload(0x4813), **ident(conveyor=8), "posNum": 1}
    a, b, records = late_in_order(
        (0x4812, ident(conveyor=8, posNum=1), 0x4813, point),
        (0x4816, ident(conveyor=8), 0x4817, {**payload(0x4817), **ident(conveyor=8)}),
    )
    (late,), (own,) = records.replies(0x4813), records.replies(0x4817)
    assert a.outcome == "timeout" and b.outcome == "answered"
    assert b.reply is own and isinstance(b.event, Answered) and b.event.reply.record is own
    assert late.t > a.request.t + TIMEOUT
    assert judged_by_check(records.all) == ["PAIR-REPLY"]


def test_a_lost_reply_leaves_the_next_request_its_own_reply() -> None:
    clock, records = Clock(), Records()
    asked: list[int] = []

    def script(frame: Frame, send: Callable[[int, Any], None], clock: Clock) -> None:
        asked.append(frame.command)
        if len(asked) == 1:
            clock.now += TIMEOUT + 0.5  # lost: never answered
        elif len(asked) == 2:
            send(0x4832, inquiry_reply(2.0))
            assert records.got.acquire(timeout=10)  # recorded in time, then time runs out
            clock.now += TIMEOUT + 0.5  # one reply only: it is the second request's, at its deadline
        else:
            send(0x4832, inquiry_reply(3.0))

    with controller(script, clock) as address:
        client = connect(address, clock, records)
        a = client.request(0x4831, ident(conveyor=8))
        b = client.request(0x4831, ident(conveyor=8))
        c = client.request(0x4831, ident(conveyor=8))
        client.close()
    second, third = records.replies(0x4832)
    assert a.outcome == "timeout"
    assert b.outcome == "answered" and b.reply is second
    assert c.outcome == "answered" and c.reply is third  # the lost one is forgotten


def test_late_events_never_become_an_answer() -> None:
    """A late reply is the Session's Late event, about the request that timed out."""
    clock, records = Clock(), Records()
    events: list[object] = []

    def script(frame: Frame, send: Callable[[int, Any], None], clock: Clock) -> None:
        if not events:
            events.append(frame.command)
            clock.now += TIMEOUT + 0.5
            send(0x4832, inquiry_reply(1.0))
        else:
            send(0x4808, {**payload(0x4808), **ident(conveyor=8)})

    with controller(script, clock) as address:
        client = connect(address, clock, records)
        a = client.request(0x4831, ident(conveyor=8))
        b = client.request(0x4807, ident(conveyor=8))
        client.close()
    assert a.outcome == "timeout" and b.outcome == "answered" and b.reply is records.replies(0x4808)[0]
    assert not isinstance(b.event, Late)
