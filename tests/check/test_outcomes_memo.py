"""The engine's memo of pure rules' outcomes (`Rule.PURE`, `engine._Outcome`) changes no verdict.

The plain path is the same engine with no rule declared pure: every hook called for every
message (and its messages and pairing events made by their constructors, not the native
``fill``).  Sessions drawn from a small pool of payloads (so that contents repeat: valid, partial,
with undocumented fields, with a wrong identity, breaking their schema, not JSON objects), with
timeouts, connection events and bytes that are not frames, and the sample captures, must give the
same findings in the same order and the same coverage both ways.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proto_probe.capture.sources import read_records
from proto_probe.check import engine as engine_module
from proto_probe.check.engine import KINDS, Rule, RuleEngine
from proto_probe.check.findings import Finding
from proto_probe.check.kinds.schema import ReplySchema
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import ConnKind, Direction, Record
from tests.helpers.traces import ROOT, Trace, ident, payload

C2S, S2C = Direction.C2S, Direction.S2C


def _judged(records: list[Record], **options: Any) -> tuple[list[Finding], dict[str, Any]]:
    engine = RuleEngine(load_profile(), recording="trace", **options)
    findings = engine.run(records)
    return findings, engine.coverage.to_json()


def _both(records: list[Record], monkeypatch: pytest.MonkeyPatch, **options: Any) -> None:
    remembered = _judged(records, **options)
    with monkeypatch.context() as m:
        for cls in {base for kind in KINDS.values() for base in kind.__mro__}:
            if "PURE" in vars(cls):
                m.setattr(cls, "PURE", frozenset())
        m.setattr(engine_module, "fill", None)  # and messages and events made by their constructors
        every_time = _judged(records, **options)
    assert remembered[0] == every_time[0]
    assert remembered[1] == every_time[1]


def _variants(command: int) -> list[Any]:
    """Bodies of one command as a session might repeat them, conformant or not."""
    base = payload(command)
    out: list[Any] = [base, copy.deepcopy(base)]
    out.append({**copy.deepcopy(base), "undocumentedField": 1})
    if "conveyorID" in base:
        out.append({**copy.deepcopy(base), "conveyorID": 2})
        out.append({**copy.deepcopy(base), "conveyorID": "1"})  # breaks the schema
    first = sorted(base)[-1]
    out.append({k: v for k, v in base.items() if k != first})  # a field left out
    out.append([1, 2])
    out.append(b"{not json")  # FRAME-JSON's, never remembered
    return out


#: (request, its reply): polled inquiries, the heartbeat, a set without reply, the deg/rad twins'
#: inquiry, and words a client should not send
_PAIRS = [
    (0x4807, 0x4808),
    (0x4805, 0x4806),
    (0x4802, 0x4803),
    (0x7266, 0x7267),
    (0x4801, None),
    (0x480E, 0x480F),
    (0x9999, None),  # not in the profile: REQUEST-UNKNOWN's
    (0x4808, None),  # a reply sent by the client
]
_IDENTITIES: list[Any] = [ident(), ident(), ident(1, 2), {"robot": "1", "conveyorID": 1}, {"robot": 1}]
_POOL: dict[int, list[Any]] = {0x4801: _variants(0x4801)}
_POOL.update({req: _IDENTITIES for req, _ in _PAIRS if req not in (0x4801, 0x7266, 0x4808)})
_POOL.update({rep: _variants(rep) for _, rep in _PAIRS if rep is not None and rep != 0x7267})
_POOL[0x7266] = [{"time": 1765600000000}, {"time": 1765600000000}, {"time": 5}, {}]
_POOL[0x7267] = [{"time": 1765600000000}, {"time": 1765600000000}, {"time": 6}, {"time": True}]


@dataclass(frozen=True)
class _Step:
    what: str  #: "pair", "request", "reply", "event", "raw"
    command: int
    body: int  #: index into the command's pool
    reply_body: int
    conn: int
    dt: float
    kind: ConnKind = "gap"


def _steps() -> st.SearchStrategy[_Step]:
    pair = st.sampled_from(_PAIRS)
    return st.builds(
        lambda what, p, body, reply_body, conn, dt, kind: _Step(what, p[0], body, reply_body, conn, dt, kind),
        st.sampled_from(["pair"] * 6 + ["request", "reply", "event", "raw"]),
        pair,
        st.integers(0, 11),
        st.integers(0, 11),
        st.integers(1, 2),
        st.sampled_from([0.001, 0.01, 0.3, 2.5]),
        st.sampled_from(["gap", "half_close", "close", "open"]),
    )


def _reply_of(request: int) -> int:
    """The reply a step sends for ``request``: a set's is an unsolicited 0x4808."""
    return dict(_PAIRS)[request] or 0x4808


def _body(command: int, index: int) -> Any:
    pool = _POOL.get(command) or [payload(command)]
    return copy.deepcopy(pool[index % len(pool)])


def _trace(steps: list[_Step]) -> Trace:
    tr = Trace()
    for s in steps:
        if s.what in ("pair", "request"):
            tr.request(s.command, _body(s.command, s.body), conn=s.conn, dt=s.dt)
        if s.what in ("pair", "reply"):
            tr.reply(_reply_of(s.command), _body(_reply_of(s.command), s.reply_body), conn=s.conn, dt=s.dt)
        elif s.what == "event":
            direction = (C2S if s.body % 2 else S2C) if s.kind in ("gap", "half_close") else None
            tr.event(s.kind, s.conn, direction, dt=s.dt)
        elif s.what == "raw":
            tr.raw(b"\x4e\x66garbage"[: 2 + s.body], C2S if s.body % 2 else S2C, s.conn, dt=s.dt)
    return tr


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(_steps(), min_size=1, max_size=60))
def test_sessions_of_repeated_contents_are_judged_the_same_remembered_or_not(steps: list[_Step]) -> None:
    with pytest.MonkeyPatch.context() as monkeypatch:
        _both(_trace(steps).records, monkeypatch, reply_timeout=1.0)


@pytest.mark.parametrize("limit", [1, 3])
def test_a_full_memory_is_emptied_and_counts_stay_exact(limit: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(engine_module, "OUTCOME_LIMIT", limit)
    tr = Trace()
    for i in range(40):
        tr.request(0x4807, ident(1, 1 + i % 5))
        tr.reply(0x4808)
    _both(tr.records, monkeypatch)


SAMPLES = sorted(p for p in (ROOT / "captures").iterdir() if p.suffix in (".pcap", ".pcapng", ".mcap"))


def test_there_are_samples() -> None:
    assert len(SAMPLES) >= 2, SAMPLES


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_files_are_judged_the_same_remembered_or_not(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _both(list(read_records(path, load_profile())), monkeypatch)


def test_a_pure_rule_is_called_once_per_content_and_counts_every_repeat(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    schema = ReplySchema
    judge = schema.judge

    def counting(self: Any, msg: Any, spec: Any) -> Any:
        calls.append(msg.seq)
        return judge(self, msg, spec)

    monkeypatch.setattr(schema, "judge", counting)
    tr = Trace()
    for _ in range(500):
        tr.request(0x4807, ident())
        tr.reply(0x4808)
    engine = RuleEngine(load_profile())
    half = 1 + 500  # the connection's open, then 250 requests and their replies
    for record in tr.records[:half]:
        engine.feed(record)
    # the coverage read half way has every repeat counted already
    assert engine.coverage.rules["REPLY-SCHEMA"]["checked"] == 250
    for record in tr.records[half:]:
        engine.feed(record)
    assert engine.finish() == []
    assert len(calls) == 1  # the first reply; its 499 repeats were counted, not judged again
    rules = engine.coverage.rules
    assert rules["REPLY-SCHEMA"] == {"checked": 500, "failed": 0, "not_checked": 0}
    assert rules["PAIR-REPLY"]["checked"] == rules["PAIR-ECHO"]["checked"] == rules["REQUEST-SCHEMA"]["checked"] == 500


def test_a_content_that_failed_is_judged_every_time(monkeypatch: pytest.MonkeyPatch) -> None:
    tr = Trace()
    wrong = payload(0x4808, conveyorID=2)
    for _ in range(5):
        tr.request(0x4807, ident())
        tr.reply(0x4808, copy.deepcopy(wrong))
    findings, engine = tr.run()
    assert [f.rule for f in findings] == ["PAIR-ECHO"] * 5
    assert engine.coverage.rules["PAIR-ECHO"] == {"checked": 5, "failed": 5, "not_checked": 0}
    _both(tr.records, monkeypatch)


def test_purity_is_declared_by_concrete_kinds_only() -> None:
    """A base class's PURE would be inherited by a later kind unawares (one reading a reply's delay)."""
    declared = {cls for kind in KINDS.values() for cls in kind.__mro__ if "PURE" in vars(cls)} - {Rule}
    assert declared <= set(KINDS.values()), sorted(c.__name__ for c in declared - set(KINDS.values()))
    assert {name for name, kind in KINDS.items() if kind.PURE} == {
        "decode-error",
        "request-schema",
        "request-deviation",
        "unknown-request",
        "reply-schema",
        "extra-fields",
        "reply-pairing",
        "echo",
        "unsolicited",
        "heartbeat-echo",
        "deg-rad-twins",
    }
