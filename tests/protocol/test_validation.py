"""The fast schema path gives jsonschema's verdict, and jsonschema's messages, on every payload."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from proto_probe.protocol.catalog import MessageSpec, load_profile
from proto_probe.protocol.validation import (
    SchemaChecker,
    Untranslatable,
    Verdict,
    accepted_form,
    compile_fast,
    to_draft7,
    without_undocumented,
)
from proto_probe.trace.messages import MessageReader
from proto_probe.trace.records import Direction, Record
from proto_probe.wire.frame import Frame
from tests.helpers.traces import Trace, payload

PROFILE = load_profile()
SPECS = list(PROFILE)
CHECKERS = {s.command: SchemaChecker(s) for s in SPECS}

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0, 1, -1, 1.0, 2.0, 9, 10, 0.5, 2**63 - 1, 2**63, -(2**63), -(2**63) - 1, "", "1", "GB018"]),
    st.text(max_size=5),
)
json_values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=6), inner, max_size=5)),
    max_leaves=20,
)


def _paths(value: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*path, i))
    return out


@st.composite
def mutated_example(draw: st.DrawFn) -> tuple[int, Any]:
    """A valid example of some message with a few random edits (most become invalid)."""
    spec = draw(st.sampled_from([s for s in SPECS if s.command in _EXAMPLES]))
    value = copy.deepcopy(_EXAMPLES[spec.command])
    for _ in range(draw(st.integers(0, 3))):
        path = draw(st.sampled_from(_paths(value)))
        if not path:
            continue
        parent = value
        for p in path[:-1]:
            parent = parent[p]
        last = path[-1]
        action = draw(st.sampled_from(["replace", "delete", "extra", "grow"]))
        if action == "replace":
            parent[last] = draw(json_values)
        elif action == "delete":
            del parent[last]
        elif action == "extra" and isinstance(parent, dict):
            parent[draw(st.text(max_size=4))] = draw(scalars)
        elif action == "grow" and isinstance(parent, list):
            parent.append(draw(scalars))
    return spec.command, value


def _examples() -> dict[int, Any]:
    out = {}
    for spec in SPECS:
        try:
            out[spec.command] = payload(spec.command)
        except KeyError:
            continue
    return out


_EXAMPLES = _examples()


@given(mutated_example())
def test_fast_verdict_is_jsonschemas(case: tuple[int, Any]) -> None:
    command, value = case
    spec = PROFILE.messages[command]
    exact = spec.validator.is_valid(value)
    assert CHECKERS[command].accepts(value) == exact, (spec.hex, value)
    issues = CHECKERS[command].issues(value)
    assert bool(issues) == (not exact)
    if issues and value is not None:
        assert [str(i) for i in issues] == [str(i) for i in spec.validate(value)]


@given(st.sampled_from(SPECS), json_values)
def test_fast_verdict_on_arbitrary_json(spec: Any, value: Any) -> None:
    assert CHECKERS[spec.command].accepts(value) == spec.validator.is_valid(value)


def test_every_profile_schema_compiles_to_the_fast_path() -> None:
    for spec in SPECS:
        assert compile_fast(spec.schema) is not None, spec.hex


def test_examples_are_accepted_and_integers_follow_json_schema() -> None:
    checker = CHECKERS[0x4808]
    ok = payload(0x4808)
    assert checker.accepts(ok)
    for bad in ("72361", 72361.5, True, None, 2**63):
        value = copy.deepcopy(ok)
        value["conveyor"]["encoderValue"] = bad
        assert not checker.accepts(value), bad
    value["conveyor"]["encoderValue"] = 72361.0  # an integer under JSON Schema
    assert checker.accepts(value)


def test_untranslatable_keyword_falls_back_to_jsonschema() -> None:
    with pytest.raises(Untranslatable):
        to_draft7({"type": "object", "patternProperties": {"^a": {"type": "integer"}}})
    assert compile_fast({"$ref": "#/x"}) is None


def test_empty_payload_message() -> None:
    (issue,) = CHECKERS[0x4815].issues(None)
    assert str(issue) == "empty payload: expected a JSON object"


def _read(command: int, data: bytes) -> Any:
    reader = MessageReader(PROFILE)
    return reader.read(Record(0, 0.0, 1, Direction.S2C, Frame(command, data)), Frame(command, data))


def test_reader_uses_the_json_module_for_big_integers_and_messages() -> None:
    body = json.dumps(payload(0x4808)).replace("72361.0", "18446744073709551616").encode()
    msg = _read(0x4808, body)
    assert msg.payload["conveyor"]["encoderValue"] == 18446744073709551616  # exact, not a float
    assert [str(i) for i in msg.issues] == [
        "conveyor.encoderValue: 18446744073709551616 is greater than the maximum of 9223372036854775807"
    ]


def test_reader_reports_payload_errors_like_the_decoder() -> None:
    msg = _read(0x4808, b'{"a":NaN}')
    assert msg.error is not None and msg.error.kind == "json" and not msg.valid
    msg = _read(0x4808, b'{"a":"\xff"}')
    assert msg.error is not None and msg.error.kind == "utf8"
    msg = _read(0x4808, b'{"a":"\\ud800"}')  # a lone surrogate: orjson refuses, json accepts
    assert msg.error is None and msg.payload == {"a": "\ud800"}


def test_reader_caches_by_payload_bytes() -> None:
    tr = Trace()
    for _ in range(3):
        tr.request(0x4807, {"robot": 1, "conveyorID": 1})
    reader = MessageReader(PROFILE)
    first, *rest = [reader.read(r, r.item) for r in tr.records if isinstance(r.item, Frame)]
    assert all(m.payload is first.payload for m in rest)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(SPECS), json_values | st.binary(max_size=12).map(lambda b: b.decode("latin-1")))
def test_bytes_read_again_make_the_message_a_fresh_reader_makes(spec: MessageSpec, value: Any) -> None:
    """The reader's memo of messages by (command, payload bytes): only the record differs."""
    data = value.encode("utf-8", "surrogatepass") if isinstance(value, str) else json.dumps(value).encode()
    reader = MessageReader(PROFILE)
    frame = Frame(spec.command, data)
    first = reader.read(Record(0, 0.0, 1, Direction.S2C, frame), frame)
    again = reader.read(Record(7, 2.0, 2, Direction.C2S, Frame(spec.command, data)), Frame(spec.command, data))
    fresh = MessageReader(PROFILE).read(Record(7, 2.0, 2, Direction.C2S, frame), frame)
    for msg in (first, again):
        assert (msg.command, msg.spec, msg.payload, msg.issues, msg.error, msg.deviations) == (
            fresh.command,
            fresh.spec,
            fresh.payload,
            fresh.issues,
            fresh.error,
            fresh.deviations,
        )
    assert again.record.seq == 7 and again.record.conn == 2 and again == fresh


@pytest.mark.parametrize(("depth", "rule"), [(500, "REPLY-SCHEMA"), (1100, "FRAME-JSON"), (20000, "FRAME-JSON")])
def test_deeply_nested_payloads_never_crash_the_engine(depth: int, rule: str) -> None:
    """Within the parsers' 1024 levels a deep value is a schema error; beyond, a payload we cannot read."""
    tr = Trace()
    tr.request(0x4807, {"robot": 1, "conveyorID": 1})
    body = b'{"conveyor":{"encoderValue":' + b"[" * depth + b"]" * depth + b',"speed":1},"robot":1,"conveyorID":1}'
    tr.records.append(Record(len(tr.records), tr.t + 0.01, 1, Direction.S2C, Frame(0x4808, body)))
    (finding,) = tr.check()
    assert (finding.rule, finding.command) == (rule, "0x4808")
    assert len(finding.message) < 500  # the offending value is quoted, cut short


REQUESTS = [s for s in SPECS if s.kind == "request"]


@given(mutated_example())
def test_request_verdict_splits_issues_and_deviations_like_jsonschema(case: tuple[int, Any]) -> None:
    """A request's issues are exactly its accepted form's (the fast path agrees), and a payload
    valid as written has neither issues nor deviations."""
    command, value = case
    spec = PROFILE.messages[command]
    verdict = CHECKERS[command].judge(value)
    if spec.kind != "request":
        assert verdict.deviations == ()
        return
    accepted = Draft202012Validator(accepted_form(spec.schema, spec.identity_fields))
    assert bool(verdict.issues) == (not accepted.is_valid(value)), (spec.hex, value)
    if spec.validator.is_valid(value):
        assert verdict == Verdict()
    elif not verdict.issues:
        assert verdict.deviations, (spec.hex, value)  # differs from the documented shape only


def test_accepted_form_keeps_identity_types_and_ranges() -> None:
    form = accepted_form(PROFILE.messages[0x4811].schema, PROFILE.messages[0x4811].identity_fields)
    assert form["required"] == ["robot", "conveyorID", "posNum"]
    assert "additionalProperties" not in form
    assert form["properties"]["posNum"]["maximum"] == 3
    form = accepted_form(PROFILE.messages[0x4801].schema, ("robot", "conveyorID"))
    assert form["required"] == ["conveyorID", "robot"]
    assert "required" not in form["properties"]["conveyor"]
    assert form["properties"]["conveyor"]["properties"]["posRecordMode"]["enum"] == [0, 1]
    for spec in REQUESTS:
        assert compile_fast(accepted_form(spec.schema, spec.identity_fields)) is not None, spec.hex


def test_without_undocumented_drops_only_the_undocumented_fields() -> None:
    body = {"robot": 1, "conveyorID": 1, "conveyor": {"userCoord": 2, "checkSpeed": 0}, "x": [1]}
    verdict = CHECKERS[0x4801].judge(body)
    assert [(d.path, d.kind) for d in verdict.deviations if d.kind == "undocumented"] == [
        ("conveyor.checkSpeed", "undocumented"),
        ("x", "undocumented"),
    ]
    assert without_undocumented(body, verdict.deviations) == {"robot": 1, "conveyorID": 1, "conveyor": {"userCoord": 2}}
    assert body["conveyor"] == {"userCoord": 2, "checkSpeed": 0}  # the payload is untouched


def test_a_schema_json_cannot_spell_goes_around_the_compile_cache() -> None:
    """The compile cache is keyed by the schema's JSON text (keys sorted); a schema that has none
    (mixed key types) is judged without the cache: here untranslatable, so no fast validator."""
    from proto_probe.protocol.validation import compile_fast

    assert compile_fast({"type": "object", 1: True}) is None  # type: ignore[dict-item]
    assert compile_fast({"type": "object"}) is not None
