"""A request the client got wrong (its schema broken, its payload not JSON): the controller's
reaction is undocumented, so it owes no reply, may send one, and either way the requests after
it are paired as if it had not been sent.  HMI-style traces: one request at a time, a retry
after a rejected one."""

from __future__ import annotations

from proto_probe.check.engine import RuleEngine
from tests.helpers.traces import Trace, found, ident, payload, waitpoint_reply

WAIT = payload(0x483A)
OTHER_WAIT = {**WAIT, "delayDetectTime": 2.5, "isWait": False}
#: REQUEST-SCHEMA (client's fault), the controller may ignore the request
BROKEN = {"robot": 1}  #: conveyorID left out: a missing identity field is an error
CLIENT_FAULT = {("REQUEST-SCHEMA", "0x483B")}


def counts(engine: RuleEngine, rule: str) -> dict[str, int]:
    return engine.coverage.rules[rule]


def test_invalid_request_left_unanswered_is_only_the_clients_fault() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483B, BROKEN)
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    tr.reply(0x7267, {"time": 1})
    findings, engine = tr.run()
    assert found(findings) == CLIENT_FAULT, [str(f) for f in findings]
    assert counts(engine, "PAIR-REPLY")["failed"] == 0
    assert counts(engine, "PAIR-REPLY")["not_checked"] == 1


def test_invalid_request_left_unanswered_when_the_capture_or_connection_ends() -> None:
    for ending in ("end", "close"):
        tr = Trace()
        tr.open()
        tr.request(0x483B, BROKEN)
        if ending == "close":
            tr.close()
        findings = tr.check(now=tr.t + 5)
        assert found(findings) == CLIENT_FAULT, (ending, [str(f) for f in findings])


def test_invalid_request_answered_is_not_unsolicited() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483B, BROKEN)
    tr.reply(0x483C, waitpoint_reply(WAIT))
    findings, engine = tr.run()
    assert found(findings) == CLIENT_FAULT, [str(f) for f in findings]
    assert counts(engine, "PAIR-UNSOLICITED")["failed"] == 0


def test_request_that_is_not_json_answered_is_not_unsolicited() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483B, b'{"robot":1,"conveyorID":')
    tr.reply(0x483C, waitpoint_reply(WAIT))
    findings = tr.check()
    assert found(findings) == {("FRAME-JSON", "0x483B")}, [str(f) for f in findings]


def test_retry_after_an_ignored_invalid_request_gets_its_reply() -> None:
    # the HMI sends a broken inquiry, gets nothing, fixes it and asks again within the timeout
    tr = Trace()
    tr.open()
    tr.request(0x483A, WAIT)
    tr.request(0x483B, BROKEN)
    tr.wait(0.5)
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply({**WAIT, "isWait": True}))  # the controller did not store WAIT
    findings, engine = tr.run()
    # the valid inquiry's reply is judged: the controller's defect is found, nothing else
    assert found(findings) == CLIENT_FAULT | {("STATE-SET-INQUIRE", "0x483A")}, [str(f) for f in findings]
    assert counts(engine, "PAIR-REPLY") == {"checked": 1, "failed": 0, "not_checked": 1}


def test_retry_after_an_ignored_invalid_request_settles_at_the_next_reply() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483A, WAIT)
    tr.request(0x483B, BROKEN)
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    engine = tr.engine()
    findings = [f for r in tr.records for f in engine.feed(r)]  # nothing left for finish() to settle
    assert found(findings) == CLIENT_FAULT, [str(f) for f in findings]
    assert counts(engine, "STATE-SET-INQUIRE")["checked"] == 1
    assert counts(engine, "PAIR-REPLY")["checked"] == 2


def test_both_answered_each_reply_goes_to_its_own_request() -> None:
    # pipelined: the controller answers the broken inquiry too, with the state before the set
    tr = Trace()
    tr.open()
    tr.request(0x483A, OTHER_WAIT)
    tr.request(0x483B, BROKEN)
    tr.request(0x483A, WAIT)
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(OTHER_WAIT))
    tr.reply(0x483C, waitpoint_reply(WAIT))
    findings, engine = tr.run()
    assert found(findings) == CLIENT_FAULT, [str(f) for f in findings]
    assert counts(engine, "STATE-SET-INQUIRE") == {"checked": 1, "failed": 0, "not_checked": 0}
    assert counts(engine, "PAIR-UNSOLICITED")["failed"] == 0


def test_valid_request_without_reply_still_fails_after_an_answered_invalid_one() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483B, BROKEN)
    tr.reply(0x483C, waitpoint_reply(WAIT))  # answered before the next request: it is the broken one's
    tr.request(0x483B, ident())
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    tr.reply(0x7267, {"time": 1})
    assert found(tr.check()) == CLIENT_FAULT | {("PAIR-REPLY", "0x483B")}


def test_invalid_request_timed_out_is_no_candidate_for_the_next_reply() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483A, WAIT)
    tr.request(0x483B, BROKEN)
    tr.wait(2.5)
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))
    findings, engine = tr.run()
    assert found(findings) == CLIENT_FAULT, [str(f) for f in findings]
    assert counts(engine, "STATE-SET-INQUIRE")["checked"] == 1
