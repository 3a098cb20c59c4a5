"""Request/reply pairing: FIFO per connection, match by command, timeouts from record times."""

from __future__ import annotations

from typing import Any

import pytest

from proto_probe.native import fill as native_fill
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.messages import Message, MessageReader
from proto_probe.trace.pairing import (
    DOUBT_RUN,
    FORGET_AFTER,
    LATE_MEMORY,
    Answered,
    Corrupted,
    Late,
    PairEvent,
    Session,
    TimedOut,
    Unanswered,
    Unsolicited,
    WrongReply,
)
from proto_probe.trace.records import ConnEvent, Record
from proto_probe.wire.frame import CrcMismatch, Frame, PayloadError, encode
from tests.helpers.traces import C2S, S2C, Trace, ident, payload

PROFILE = load_profile()
#: the slot filler the Driver's sessions make their pending requests and answers with (both ways: `fill`)
FILL: list[Any] = [None]


@pytest.fixture(autouse=True, params=["constructors", "native fill"])
def fill(request: pytest.FixtureRequest) -> Any:
    """Every test twice: the session's objects made by their constructors, and by the native ``fill``."""
    if request.param == "native fill" and native_fill is None:
        pytest.skip("the native module is not built")
    FILL[0] = None if request.param == "constructors" else native_fill
    yield FILL[0]
    FILL[0] = None


class Driver:
    """Feeds a Trace's records to a bare Session, as the engine does."""

    def __init__(self, timeout: float = 2.0) -> None:
        self.session = Session(timeout, fill=FILL[0])
        self.reader = MessageReader(PROFILE)
        self.events: list[PairEvent] = []

    def feed(self, records: list[Record]) -> list[PairEvent]:
        out: list[PairEvent] = []
        for r in records:
            out += self.session.advance(r.t)
            item = r.item
            if isinstance(item, Frame | PayloadError):
                msg = self.reader.read(r, item)
                if r.dir == C2S:
                    spec = msg.spec
                    if spec is not None and spec.kind == "request":
                        expects = spec.replies_for(msg.payload)
                        if expects:
                            self.session.sent(msg, expects)
                else:
                    out += self.session.received(msg)
            elif isinstance(item, CrcMismatch):
                ev = self.session.corrupted(r, item, int.from_bytes(item.raw[4:6], "big"))
                if ev is not None:
                    out.append(ev)
            elif isinstance(item, ConnEvent):
                out += self.session.connection(r, item)
        self.events += out
        return out


def kinds(events: list[PairEvent]) -> list[tuple[str, Any, Any]]:
    out = []
    for e in events:
        req: Message | None = getattr(e, "request", None)
        rep: Message | None = getattr(e, "reply", None)
        out.append((type(e).__name__, req.seq if req else None, rep.seq if rep else None))
    return out


def run(tr: Trace, timeout: float = 2.0, now: float | None = None) -> list[tuple[str, Any, Any]]:
    d = Driver(timeout)
    d.feed(tr.records)
    return kinds(d.events + d.session.finish(now))


def test_reply_answers_its_request_with_delay() -> None:
    tr = Trace()
    a = tr.request(0x4802, ident())
    b = tr.reply(0x4803, payload(0x4803, conveyorID=1), dt=0.25)
    d = Driver()
    events = d.feed(tr.records)
    assert kinds(events) == [("Answered", a, b)]
    assert isinstance(events[0], Answered) and events[0].delay == pytest.approx(0.25)
    assert d.session.pending == 0


def test_fifo_oldest_pending_request_of_the_command_first() -> None:
    tr = Trace()
    a1 = tr.request(0x4802, ident())
    a2 = tr.request(0x4802, ident())
    r1 = tr.reply(0x4803)
    r2 = tr.reply(0x4803)
    assert run(tr) == [("Answered", a1, r1), ("Answered", a2, r2)]


def test_reply_goes_to_the_request_whose_identity_it_echoes() -> None:
    tr = Trace()
    a1 = tr.request(0x4802, ident(conveyor=1))
    a2 = tr.request(0x4802, ident(conveyor=2))
    r2 = tr.reply(0x4803, payload(0x4803, conveyorID=2))
    r1 = tr.reply(0x4803, payload(0x4803, conveyorID=1))
    assert run(tr) == [("Answered", a2, r2), ("Answered", a1, r1)]
    tr = Trace()
    a1 = tr.request(0x4802, ident(conveyor=1))
    a2 = tr.request(0x4802, ident(conveyor=2))
    r = tr.reply(0x4803, payload(0x4803, conveyorID=5))  # echoes neither: the oldest
    assert run(tr)[0] == ("Answered", a1, r)


def test_late_reply_goes_to_its_timed_out_request_not_a_newer_one() -> None:
    tr = Trace()
    a1 = tr.request(0x4831, ident(conveyor=1))
    tr.wait(2.5)
    a2 = tr.request(0x4831, ident(conveyor=2))
    late = tr.reply(0x4832, payload(0x4832, conveyorID=1))
    r2 = tr.reply(0x4832, payload(0x4832, conveyorID=2))
    assert run(tr) == [("TimedOut", a1, None), ("Late", a1, late), ("Answered", a2, r2)]


def test_match_by_command_across_interleaved_requests() -> None:
    tr = Trace()
    a = tr.request(0x4802, ident())
    b = tr.request(0x4807, ident())
    rb = tr.reply(0x4808)
    ra = tr.reply(0x4803)
    assert run(tr) == [("Answered", b, rb), ("Answered", a, ra)]


def test_requests_without_documented_reply_are_not_pending() -> None:
    tr = Trace()
    tr.request(0x4801)
    tr.request(0x4811, ident(posNum=1))
    tr.wait(10)
    tr.request(0x4815, ident())
    assert run(tr) == []


def test_timeout_then_late_reply_is_not_unsolicited() -> None:
    tr = Trace()
    a = tr.request(0x4831, ident())
    tr.wait(2.5)
    r = tr.reply(0x4832)
    events = Driver().feed(tr.records)
    assert kinds(events) == [("TimedOut", a, None), ("Late", a, r)]
    assert isinstance(events[0], TimedOut) and events[0].waited == pytest.approx(2.51)
    assert isinstance(events[1], Late)


def test_reply_exactly_at_the_timeout_is_in_time() -> None:
    tr = Trace(step=0.5)
    a = tr.request(0x4807, ident())
    tr.wait(1.5)
    r = tr.reply(0x4808)  # 2.0 s after the request
    assert run(tr) == [("Answered", a, r)]


def test_wrong_reply_command_consumes_the_oldest_request() -> None:
    tr = Trace()
    a = tr.request(0x4805, ident())
    r = tr.reply(0x4803)
    tr.wait(5)
    tr.request(0x7266, {"time": 1})
    events = Driver().feed(tr.records)
    assert kinds(events) == [("WrongReply", a, r)]
    assert isinstance(events[0], WrongReply) and events[0].expected == (0x4806,)


def test_unsolicited_reply_and_pushes() -> None:
    tr = Trace()
    r = tr.reply(0x4808)
    tr.reply(0x2B03, {"code": 1})
    req = tr.request(0x7266, {"time": 1})
    tr.reply(0x2B04, {})  # a push while a request is pending is not its reply
    rep = tr.reply(0x7267, {"time": 1})
    events = Driver().feed(tr.records)
    assert kinds(events) == [("Unsolicited", None, r), ("Answered", req, rep)]
    assert isinstance(events[0], Unsolicited) and not events[0].after_gap


def test_controller_sending_a_request_command_is_unsolicited() -> None:
    tr = Trace()
    tr.request(0x4802, ident())
    r = tr.reply(0x7266, {"time": 1})
    assert run(tr)[0] == ("Unsolicited", None, r)


def test_4820_reply_depends_on_type() -> None:
    tr = Trace()
    a = tr.request(0x4820, ident(type=0))
    b = tr.request(0x4820, ident(type=1))
    rb = tr.reply(0x481D)
    ra = tr.reply(0x4819)
    assert run(tr) == [("Answered", b, rb), ("Answered", a, ra)]
    spec = PROFILE.messages[0x4820]
    assert spec.replies_for({"type": 0}) == (0x4819,)
    assert spec.replies_for({"type": 1}) == (0x481D,)
    assert spec.replies_for({"type": 5}) == () and spec.replies_for({"type": True}) == ()


def test_4820_type_0_answered_by_481D_is_a_wrong_reply() -> None:
    tr = Trace()
    a = tr.request(0x4820, ident(type=0))
    r = tr.reply(0x481D)
    assert run(tr) == [("WrongReply", a, r)]


def test_end_of_capture_within_timeout_is_unanswered_not_timed_out() -> None:
    tr = Trace()
    a = tr.request(0x4807, ident())
    assert run(tr) == [("Unanswered", a, None)]
    d = Driver()
    d.feed(tr.records)
    (event,) = d.session.finish(tr.t + 3)
    assert isinstance(event, TimedOut) and event.request.seq == a


def test_close_with_pending_request() -> None:
    tr = Trace()
    a = tr.request(0x4807, ident())
    tr.close()
    d = Driver()
    (event,) = d.feed(tr.records)
    assert isinstance(event, Unanswered) and event.reason == "closed" and event.request.seq == a

    tr = Trace()
    tr.request(0x4807, ident())
    tr.half_close(1, C2S)
    tr.close()
    (event,) = Driver().feed(tr.records)
    assert isinstance(event, Unanswered) and event.reason == "client_closed"


def test_requests_and_replies_pair_per_connection() -> None:
    tr = Trace()
    a = tr.request(0x4802, ident(), conn=1)
    r2 = tr.reply(0x4803, conn=2)
    r1 = tr.reply(0x4803, conn=1)
    assert run(tr) == [("Unsolicited", None, r2), ("Answered", a, r1)]


def test_malformed_request_is_optional() -> None:
    tr = Trace()
    tr.request(0x4802, {"robot": 9, "conveyorID": 1})
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    d = Driver()
    (event,) = d.feed(tr.records)
    assert isinstance(event, TimedOut) and event.optional


def test_gap_in_client_stream_makes_stray_replies_after_gap() -> None:
    tr = Trace()
    tr.open()
    tr.gap(1, C2S)
    r = tr.reply(0x4803)
    a = tr.request(0x4807, ident())
    r2 = tr.reply(0x4808)
    r3 = tr.reply(0x4803)
    events = Driver().feed(tr.records)
    assert kinds(events) == [("Unsolicited", None, r), ("Answered", a, r2), ("Unsolicited", None, r3)]
    assert [e.after_gap for e in events if isinstance(e, Unsolicited)] == [True, False]


def test_gap_in_controller_stream_makes_pending_optional() -> None:
    tr = Trace()
    tr.request(0x4807, ident())
    tr.gap(1, S2C)
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    (event,) = Driver().feed(tr.records)
    assert isinstance(event, TimedOut) and event.optional


def test_reply_with_bad_crc_answers_as_corrupted() -> None:
    tr = Trace()
    a = tr.request(0x4831, ident())
    bad = bytearray(encode(0x4832, b'{"robot":1}'))
    bad[-1] ^= 0xFF
    (r,) = tr.raw(bytes(bad), S2C)
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    events = Driver().feed(tr.records)
    assert kinds(events) == [("Corrupted", a, None)]
    assert isinstance(events[0], Corrupted) and events[0].record.seq == r


def test_a_broken_reply_leaves_a_request_held_in_a_doubt_to_the_doubt() -> None:
    """A request timed out, the same request again, a reply held in doubt between the two, then a
    reply with a bad CRC: it answers neither while the doubt holds; the doubt settles at the end
    (the pairing once removed the held request twice and crashed at the end)."""
    tr = Trace()
    first = tr.request(0x4814, ident(posNum=1))
    tr.wait(7)
    second = tr.request(0x4814, ident(posNum=1))
    reply = tr.reply(0x4813, {"posNum": 1, "posX": 1.0, "posY": 1.0, "encodorValue": 72329}, dt=0.01)
    bad = bytearray(encode(0x4813, b"{}"))
    bad[-1] ^= 0xFF
    tr.raw(bytes(bad), S2C, dt=0.01)
    d = Driver()
    d.feed(tr.records)
    events = kinds(d.events + d.session.finish())
    assert ("TimedOut", first, None) in events
    assert ("Answered", second, reply) in events
    assert not any(kind == "Corrupted" for kind, _, _ in events)


def test_timeout_must_be_positive() -> None:
    with pytest.raises(ValueError, match="positive"):
        Session(0)


# -- a reply that may answer an invalid request or a valid one after it ---------------------------
BROKEN = {"robot": 1}  #: conveyorID left out: a missing identity field is an error


def test_held_reply_is_the_valid_requests_at_its_deadline() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident(), dt=0.5)
    r = tr.reply(0x4803, dt=0.1)
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    d = Driver()
    events = d.feed(tr.records)
    assert kinds(events) == [("TimedOut", bad, None), ("Answered", good, r)]
    assert isinstance(events[0], TimedOut) and events[0].optional
    assert isinstance(events[1], Answered) and events[1].delay == pytest.approx(0.1)


def test_two_replies_answer_the_invalid_request_first() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident())
    r1 = tr.reply(0x4803)
    r2 = tr.reply(0x4803)
    assert run(tr) == [("Answered", bad, r1), ("Answered", good, r2)]


def test_second_reply_after_the_invalid_requests_timeout_is_its_late_reply() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident(), dt=1.9)
    r1 = tr.reply(0x4803, dt=0.05)
    r2 = tr.reply(0x4803, dt=0.5)
    assert run(tr) == [("TimedOut", bad, None), ("Late", bad, r1), ("Answered", good, r2)]


def test_reply_to_a_newer_request_settles_the_held_reply() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident())
    r = tr.reply(0x4803)
    other = tr.request(0x4807, ident())
    r_other = tr.reply(0x4808)
    d = Driver()
    assert kinds(d.feed(tr.records)) == [("Answered", good, r), ("Answered", other, r_other)]
    assert kinds(d.session.finish(tr.t + 5)) == [("TimedOut", bad, None)]


def test_held_reply_is_settled_when_the_connection_closes_or_a_wrong_reply_comes() -> None:
    tr = Trace()
    tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident())
    r = tr.reply(0x4803)
    tr.close()
    assert run(tr)[0] == ("Answered", good, r)
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    good = tr.request(0x4802, ident())
    r = tr.reply(0x4803)
    wrong = tr.reply(0x4806)
    assert run(tr) == [("Answered", good, r), ("WrongReply", bad, wrong)]


def test_invalid_request_with_another_identity_takes_only_its_echo() -> None:
    tr = Trace()
    bad = tr.request(0x4802, {**BROKEN, "conveyorID": 2})
    good = tr.request(0x4802, ident())
    r_good = tr.reply(0x4803, {**payload(0x4803), **ident()})
    r_bad = tr.reply(0x4803, {**payload(0x4803), **ident(1, 2)})
    assert run(tr) == [("Answered", good, r_good), ("Answered", bad, r_bad)]


def test_one_request_at_a_time_after_an_ignored_invalid_one() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    v1 = tr.request(0x4802, ident())
    r1 = tr.reply(0x4803)
    v2 = tr.request(0x4802, ident())
    r2 = tr.reply(0x4803)
    w = tr.request(0x4807, ident())
    rw = tr.reply(0x4808)
    d = Driver()
    assert kinds(d.feed(tr.records)) == [("Answered", v1, r1), ("Answered", v2, r2), ("Answered", w, rw)]
    assert kinds(d.session.finish(tr.t + 5)) == [("TimedOut", bad, None)]


def test_pipelined_after_an_invalid_one_one_reply_too_many_shifts_them() -> None:
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    v1 = tr.request(0x4802, ident())
    v2 = tr.request(0x4802, ident())
    r1, r2 = tr.reply(0x4803), tr.reply(0x4803)
    ignored = run(tr, now=tr.t + 5)
    assert ignored == [("TimedOut", bad, None), ("Answered", v1, r1), ("Answered", v2, r2)]
    r3 = tr.reply(0x4803)
    assert run(tr) == [("Answered", bad, r1), ("Answered", v1, r2), ("Answered", v2, r3)]


def test_the_echoed_point_number_tells_which_request_a_reply_answers() -> None:
    tr = Trace()
    tr.request(0x4812, {**ident(), "posNum": 99})
    v1 = tr.request(0x4812, ident(posNum=1))
    r1 = tr.reply(0x4813, {**payload(0x4813), "posNum": 1})
    v2 = tr.request(0x4812, ident(posNum=2))
    r2 = tr.reply(0x4813, {**payload(0x4813), "posNum": 2})
    # answered as they come: 0x4813 names its point, the invalid request's is none of them
    assert kinds(Driver().feed(tr.records)) == [("Answered", v1, r1), ("Answered", v2, r2)]


# -- a late reply after a newer request of the same command was sent ----------------------------
def test_late_reply_then_the_newer_requests_own_reply_pair_exactly() -> None:
    tr = Trace()
    old = tr.request(0x4831, ident())
    tr.wait(2.5)
    new = tr.request(0x4831, ident())
    late = tr.reply(0x4832)  # same identity: could be either request's
    own = tr.reply(0x4832)
    assert run(tr) == [("TimedOut", old, None), ("Late", old, late), ("Answered", new, own)]


def test_a_lost_late_reply_leaves_the_newer_request_its_reply_at_its_deadline() -> None:
    tr = Trace()
    old = tr.request(0x4831, ident())
    tr.wait(2.5)
    new = tr.request(0x4831, ident())
    own = tr.reply(0x4832, dt=0.3)
    d = Driver()
    assert kinds(d.feed(tr.records)) == [("TimedOut", old, None)]
    events = d.session.advance(tr.t + 2.0)
    assert kinds(events) == [("Answered", new, own)]
    assert isinstance(events[0], Answered) and events[0].delay == pytest.approx(0.3)
    # the old request is forgotten: the next one is answered as its reply comes
    tr.wait(2.5)
    nxt = tr.request(0x4831, ident())
    r = tr.reply(0x4832)
    assert kinds(d.feed(tr.records[-2:])) == [("Answered", nxt, r)]


def test_late_replies_of_another_command_in_order_are_not_the_next_requests() -> None:
    tr = Trace()
    a = tr.request(0x4812, ident(posNum=1))
    tr.wait(2.5)
    b = tr.request(0x4816, ident())
    ra = tr.reply(0x4813, {**payload(0x4813), "posNum": 1})
    rb = tr.reply(0x4817)
    assert run(tr) == [("TimedOut", a, None), ("Late", a, ra), ("Answered", b, rb)]


def test_no_doubt_once_a_newer_request_was_answered() -> None:
    # the robustness phase's shape: an invalid request, a probe of another command, a read-back
    tr = Trace()
    bad = tr.request(0x4802, BROKEN)
    probe = tr.request(0x4807, ident())
    r_probe = tr.reply(0x4808)
    good = tr.request(0x4802, ident())
    r = tr.reply(0x4803)
    d = Driver()
    assert kinds(d.feed(tr.records)) == [("Answered", probe, r_probe), ("Answered", good, r)]
    assert kinds(d.session.finish(tr.t + 5)) == [("TimedOut", bad, None)]
    # and after a timeout
    tr = Trace()
    old = tr.request(0x4831, ident())
    tr.wait(2.5)
    probe = tr.request(0x4807, ident())
    r_probe = tr.reply(0x4808)
    new = tr.request(0x4831, ident())
    r = tr.reply(0x4832)
    assert kinds(Driver().feed(tr.records)) == [
        ("TimedOut", old, None),
        ("Answered", probe, r_probe),
        ("Answered", new, r),
    ]


def test_an_answer_while_an_older_request_of_its_command_waits_for_its_late_reply_is_doubtful() -> None:
    # a controller slow on 0x4831 only: the first inquiry times out, others are answered, and
    # the reply coming while the second inquiry waits may be the first one's, late
    tr = Trace()
    old = tr.request(0x4831, ident())
    tr.wait(2.5)
    probe = tr.request(0x4807, ident())
    r_probe = tr.reply(0x4808)
    new = tr.request(0x4831, ident())
    r = tr.reply(0x4832)
    events = Driver().feed(tr.records)
    assert kinds(events) == [("TimedOut", old, None), ("Answered", probe, r_probe), ("Answered", new, r)]
    assert [e.doubtful for e in events if isinstance(e, Answered)] == [False, True]
    # the next reply is the old request's, late; the same request again, with no timeout before it, is not in doubt
    tr = Trace()
    first = tr.request(0x4831, ident())
    r1 = tr.reply(0x4832)
    second = tr.request(0x4831, ident())
    r2 = tr.reply(0x4832)
    events = Driver().feed(tr.records)
    assert kinds(events) == [("Answered", first, r1), ("Answered", second, r2)]
    assert not any(e.doubtful for e in events if isinstance(e, Answered))


def test_the_newer_requests_reply_given_at_its_deadline_after_a_timeout_is_doubtful() -> None:
    tr = Trace()
    tr.request(0x4831, ident())
    tr.wait(2.5)
    tr.request(0x4831, ident())
    tr.reply(0x4832, dt=0.3)
    d = Driver()
    d.feed(tr.records)
    (event,) = d.session.advance(tr.t + 2.0)
    assert isinstance(event, Answered) and event.doubtful


def test_answers_stay_doubtful_while_a_timed_out_requests_reply_has_not_come() -> None:
    # a controller slow on 0x4831 answers each inquiry while the next one waits: every answer is the
    # request before's, so none is judged (a lost reply costs the same: no content judged after it)
    tr = Trace()
    old = tr.request(0x4831, ident())
    tr.wait(2.5)
    probe = tr.request(0x4807, ident())
    r_probe = tr.reply(0x4808)
    first = tr.request(0x4831, ident())
    r1 = tr.reply(0x4832)
    second = tr.request(0x4831, ident())
    r2 = tr.reply(0x4832)
    events = Driver().feed(tr.records)
    assert kinds(events) == [
        ("TimedOut", old, None),
        ("Answered", probe, r_probe),
        ("Answered", first, r1),
        ("Answered", second, r2),
    ]
    assert [e.doubtful for e in events if isinstance(e, Answered)] == [False, True, True]


def test_a_reply_lost_in_a_gap_of_the_controllers_stream_does_not_shift_the_pairs() -> None:
    """The capture lost the controller's bytes while 0x4807 waited: once a reply can answer a
    request sent after the gap, the one before it is given up (its reply was most likely in the
    lost bytes), not paired with the next reply, which would shift every later pair by one and
    leave the last request without a reply (a false FAIL on a field capture)."""
    tr = Trace()
    tr.open()
    a = tr.request(0x4807, ident())
    tr.gap(1, S2C)
    pairs = []
    for _ in range(3):
        q = tr.request(0x4807, ident())
        pairs.append(("Answered", q, tr.reply(0x4808)))
    tr.wait(3)  # a silence beyond the timeout: nothing waits any more
    tr.close()
    events = run(tr)
    assert events[0][:2] == ("Unanswered", a)
    assert events[1:] == pairs
    (given_up,) = [e for e in Driver().feed(tr.records) if isinstance(e, Unanswered)]
    assert given_up.reason == "gap" and given_up.optional


def test_a_reply_given_up_at_a_gap_that_comes_after_all_is_unsolicited_after_a_gap() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.gap(1, S2C)  # the lost bytes were something else: the old request's reply comes after all
    b = tr.request(0x4807, ident())
    r1 = tr.reply(0x4808)
    r2 = tr.reply(0x4808)
    events = Driver().feed(tr.records)
    assert kinds(events)[1:] == [("Answered", b, r1), ("Unsolicited", None, r2)]
    assert isinstance(events[-1], Unsolicited) and events[-1].after_gap


def test_a_run_in_doubt_is_settled_after_doubt_run_replies() -> None:
    """A controller that lost one reply and answers every later request at once keeps a run in
    doubt going; it is settled (the lost reply's request ignored) after DOUBT_RUN replies, so
    pairs do not wait for a silence and the pending requests stay few (they were all searched
    per reply: a 100,000-frame session took minutes)."""
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.wait(3)  # times out
    d = Driver()
    d.feed(tr.records)
    most = 0
    for _ in range(5 * DOUBT_RUN):
        tr.request(0x4807, ident())
        tr.reply(0x4808)
        d.feed(tr.records[-2:])
        most = max(most, d.session.pending)
    assert most <= DOUBT_RUN + 1
    answered = [e for e in d.events if isinstance(e, Answered)]
    assert len(answered) >= 5 * DOUBT_RUN - DOUBT_RUN - 1


def test_check_of_a_capture_that_lost_a_reply_in_a_gap_finds_nothing() -> None:
    """The verdict: a controller that answered everything, captured with a lost segment."""
    tr = Trace()
    tr.open()
    for i in range(40):
        tr.request(0x4807, ident())
        if i == 10:
            tr.gap(1, S2C)
        else:
            tr.reply(0x4808)
        if i == 30:
            tr.wait(3)
    tr.close()
    assert [f for f in tr.check() if f.severity == "error"] == []


def _forgotten_inquiry() -> tuple[Trace, int, int, int]:
    """A controller slow on 0x4831 of conveyor 2: the first inquiry times out, the second's reply (in
    doubt: it may be the first one's) settles at its deadline, so the first is taken as answered past.
    (trace, first inquiry, second inquiry, its reply); the trace is still at that reply's time."""
    tr = Trace()
    old = tr.request(0x4831, ident(conveyor=2))
    tr.wait(2.5)
    again = tr.request(0x4831, ident(conveyor=2))
    r_again = tr.reply(0x4832, payload(0x4832, **ident(conveyor=2)), dt=0.05)
    return tr, old, again, r_again


def test_a_late_reply_of_a_forgotten_request_does_not_answer_a_newer_one_of_another_identity() -> None:
    """A controller slow on 0x4831 of conveyor 2: the first inquiry times out, the second's reply
    (in doubt: it may be the first one's) settles at its deadline, and the first request is taken
    as answered past.  Its reply, coming while an inquiry of conveyor 1 waits, echoes conveyor 2:
    the forgotten request's, late, not conveyor 1's (that pair was a false PAIR-ECHO)."""
    tr, old, again, r_again = _forgotten_inquiry()
    tr.wait(2.5)
    other = tr.request(0x4831, ident(conveyor=1))
    late = tr.reply(0x4832, payload(0x4832, **ident(conveyor=2)), dt=0.05)
    r_other = tr.reply(0x4832, payload(0x4832, **ident(conveyor=1)), dt=0.05)
    assert run(tr) == [
        ("TimedOut", old, None),
        ("Answered", again, r_again),
        ("Late", old, late),
        ("Answered", other, r_other),
    ]


def test_a_reply_echoing_no_request_still_answers_the_one_waiting() -> None:
    """The forgotten request's identity is matched exactly: a reply echoing neither the waiting
    request nor a forgotten one answers the waiting one (its echo is PAIR-ECHO's to judge)."""
    tr, old, again, r_again = _forgotten_inquiry()
    tr.wait(2.5)
    other = tr.request(0x4831, ident(conveyor=1))
    wrong = tr.reply(0x4832, payload(0x4832, **ident(conveyor=3)), dt=0.05)
    assert run(tr) == [("TimedOut", old, None), ("Answered", again, r_again), ("Answered", other, wrong)]


def test_a_late_reply_of_a_forgotten_request_with_nothing_waiting_is_late_not_unsolicited() -> None:
    tr, old, again, r_again = _forgotten_inquiry()
    tr.wait(2.5)
    late = tr.reply(0x4832, payload(0x4832, **ident(conveyor=2)))
    assert run(tr) == [("TimedOut", old, None), ("Answered", again, r_again), ("Late", old, late)]


def test_a_forgotten_request_is_remembered_for_a_while_only() -> None:
    """Much later (more than FORGET_AFTER timeouts past its deadline), a reply echoing the forgotten
    request's identity answers the waiting request: a wrong echo, PAIR-ECHO's to judge, not a late reply."""
    tr, old, again, r_again = _forgotten_inquiry()
    tr.wait(2.5 + FORGET_AFTER * 2.0)
    other = tr.request(0x4831, ident(conveyor=1))
    wrong = tr.reply(0x4832, payload(0x4832, **ident(conveyor=2)), dt=0.05)
    assert run(tr) == [("TimedOut", old, None), ("Answered", again, r_again), ("Answered", other, wrong)]


def test_requests_timed_out_beyond_the_late_memory_are_still_matched_by_their_late_replies() -> None:
    """More than LATE_MEMORY inquiries time out: the oldest move from the late memory to the
    forgotten one, and a late reply echoing one of them is still its Late reply."""
    tr = Trace()
    first = tr.request(0x4831, ident(conveyor=99))
    for i in range(LATE_MEMORY):
        tr.wait(0.5)
        tr.request(0x4831, ident(conveyor=i))
    tr.wait(2.5)
    late = tr.reply(0x4832, payload(0x4832, **ident(conveyor=99)))
    events = run(tr)
    assert ("Late", first, late) in events
