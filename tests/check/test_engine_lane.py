"""The check engine's native lane (`native.engine_lane`, `RuleEngine.feed_many`) changes no verdict.

The same engine with the lane off feeds every record through `RuleEngine.feed`.  Sessions of
repeated contents (those of test_outcomes_memo: valid, partial, wrong identity, schema-breaking,
not JSON, unknown words, the heartbeat, deg/rad twins; timeouts, connection events, garbage, two
connections), the sample files, and the engine's batches cut anywhere must give the same findings
in the same order and the same coverage both ways; and the lane must do the records of a polling
session itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proto_probe.capture.sources import read_records
from proto_probe.check import engine as engine_module
from proto_probe.check.engine import RuleEngine
from proto_probe.native import NATIVE
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import Direction, Record
from tests.check.test_outcomes_memo import _PAIRS, SAMPLES, _Step, _steps, _trace
from tests.helpers.traces import Trace, ident

pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")

PROFILE = load_profile()


def _judged(records: list[Record], lane: bool, **options: Any) -> tuple[list[Any], dict[str, Any], int]:
    engine = RuleEngine(PROFILE, recording="trace", **options)
    done = [0]
    if lane:
        real = engine._lane
        assert real is not None

        def counting(batch: list[Record], start: int, view: tuple[Any, ...]) -> int:
            end = real(batch, start, view)
            done[0] += end - start
            return end

        engine._lane = counting
    else:
        engine._lane = None
    findings = engine.run(records)
    return findings, engine.coverage.to_json(), done[0]


def _same(records: list[Record], **options: Any) -> int:
    """The findings and coverage with the lane and without; how many records the lane did."""
    with_lane = _judged(records, True, **options)
    without = _judged(records, False, **options)
    assert with_lane[0] == without[0]
    assert with_lane[1] == without[1]
    return with_lane[2]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(_steps(), min_size=1, max_size=60), st.sampled_from([1, 2, 7, 2048]))
def test_sessions_are_judged_the_same_with_the_lane_and_without(steps: list[Any], batch: int) -> None:
    with pytest.MonkeyPatch.context() as m:
        m.setattr(engine_module, "BATCH", batch)
        _same(_trace(steps).records, reply_timeout=1.0)


def _steps_any_time() -> st.SearchStrategy[_Step]:
    """Steps whose times may also go back (the records of a connection a capture decided late come
    after later ones: capture.flows), or stay."""
    return st.builds(
        lambda what, p, body, reply_body, conn, dt: _Step(what, p[0], body, reply_body, conn, dt, "gap"),
        st.sampled_from(["pair"] * 6 + ["request", "reply", "raw"]),
        st.sampled_from(_PAIRS),
        st.integers(0, 11),
        st.integers(0, 11),
        st.integers(1, 3),
        st.sampled_from([0.001, 0.0, 0.3, 1.0, 2.5, -0.5, -50.0]),
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(_steps_any_time(), min_size=1, max_size=60), st.sampled_from([1, 3, 2048]))
def test_sessions_whose_times_go_back_are_judged_the_same_with_the_lane_and_without(
    steps: list[Any], batch: int
) -> None:
    with pytest.MonkeyPatch.context() as m:
        m.setattr(engine_module, "BATCH", batch)
        _same(_trace(steps).records, reply_timeout=1.0)


def test_a_request_sent_at_an_earlier_time_is_answered_in_its_time_with_the_lane_too() -> None:
    """A request whose time is before the engine's clock (a connection decided late) waits for the next
    later record to time out, not for the lane's end: its reply in time answers it."""
    tr = Trace()
    for _ in range(3):
        for conn in (1, 2):
            tr.request(0x4807, ident(), conn=conn)
            tr.reply(0x4808, conn=conn)
        tr.request(0x4821, conn=1)  # a request documented without a reply
    tr.request(0x4821, conn=1, dt=100.0)
    tr.request(0x4807, ident(), conn=2, dt=-50.0)  # its deadline is before the clock already
    tr.raw(b"\x00garbage", Direction.C2S, conn=3, dt=0.01)  # the lane stops here
    tr.reply(0x4808, conn=2, dt=0.01)
    assert _judged(tr.records, True, reply_timeout=1.0)[0] == []
    _same(tr.records, reply_timeout=1.0)


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_files_are_judged_the_same_with_the_lane_and_without(path: Path) -> None:
    _same(list(read_records(path, PROFILE)))


def _polling(n: int, conns: int = 3, late: bool = False) -> Trace:
    tr = Trace()
    for i in range(n):
        conn = 1 + i % conns
        tr.request(0x4807, ident(), conn=conn, dt=0.01)
        tr.reply(0x4808, conn=conn, dt=2.5 if late and i == n // 2 else 0.01)
    return tr


def test_the_lane_does_a_polling_sessions_records() -> None:
    """It can fail: after each content's first time, the lane does the repeats itself."""
    records = _polling(600).records
    done = _same(records)
    assert done >= len(records) - 20, (done, len(records))


def test_a_reply_that_comes_late_is_timed_out_with_the_lane_too() -> None:
    """A request still waiting at its deadline stops the lane: the timeout is found where it was."""
    records = _polling(200, late=True).records
    found = _judged(records, True, reply_timeout=1.0)[0]
    assert found == _judged(records, False, reply_timeout=1.0)[0]
    assert [f.rule for f in found] == ["PAIR-REPLY"] and "within 1 s" in found[0].message, found


def test_the_deadlines_of_answered_requests_are_dropped_as_the_pairing_drops_them() -> None:
    """Past their deadlines the answered requests leave the pairing's deadlines (the lane pops them):
    a long polling session keeps a bounded queue, as without the lane."""
    records = _polling(3000, conns=1).records
    sizes = []
    for lane in (True, False):
        engine = RuleEngine(PROFILE, reply_timeout=0.05)
        if not lane:
            engine._lane = None
        engine.run(records)
        sizes.append(len(engine._session.lane_state()[1]))
    assert sizes[0] == sizes[1] and sizes[0] < 20, sizes
