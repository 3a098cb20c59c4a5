"""The domain of valid input (conformance/<profile>/domain.yaml): loading, and what lies outside it."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings

from proto_probe.certify.expected import ControllerModel, Exchange
from proto_probe.certify.plan import Ids, build_request, load_plan
from proto_probe.certify.strategies import within_domain
from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.protocol.domain import DomainConfigError, degrees_finite, load_domain, parse_domain
from tests.helpers import traces

PROFILE = load_profile()
DOMAIN = load_domain(PROFILE)
PLAN = load_plan(PROFILE)


def example(command: int) -> dict[str, Any]:
    return dict(PROFILE.messages[command].schema["examples"][0])


def with_value(doc: Any, path: str, value: Any) -> Any:
    import copy

    out = copy.deepcopy(doc)
    node = out
    parts = [int(p) if p.isdigit() else p for p in path.split(".")]
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value
    return out


# -- loading ------------------------------------------------------------------------------------


def test_the_profile_has_a_domain_naming_only_its_requests() -> None:
    assert set(DOMAIN.commands) >= {0x4801, 0x4804, 0x4823, 0x4830, 0x483A}
    for command, cd in DOMAIN.commands.items():
        assert PROFILE.messages[command].kind == "request"
        for fd in cd.fields.values():
            assert fd.json_type in ("number", "integer", "string")


def test_every_unbounded_number_of_a_request_has_a_domain() -> None:
    """A number field the schema leaves unbounded (no enum, no range) is narrowed by the domain."""

    def walk(schema: Any, path: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        if not isinstance(schema, dict):
            return []
        out = []
        if (
            schema.get("type") in ("number", "integer")
            and "enum" not in schema
            and not ("minimum" in schema and "maximum" in schema)
        ):
            out.append(path)
        for k, v in schema.get("properties", {}).items():
            out += walk(v, (*path, k))
        for i, v in enumerate(schema.get("prefixItems", [])):
            out += walk(v, (*path, i))
        return out

    for m in PROFILE:
        if m.kind != "request":
            continue
        for path in walk(m.schema, ()):
            fields = DOMAIN.commands[m.command].fields if m.command in DOMAIN else {}
            assert path in fields, f"{m.hex} {path} has no domain"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            {"requests": {"0x4801": {"fields": {"conveyor.maxEncoderVl": "encoder-count"}}}},
            "maxEncoderVl: no such field",
        ),
        ({"requests": {"0x4802": {"fields": {"robott": {"maximum": 1}}}}}, "robott: no such field"),
        ({"requests": {"0x4803": {"fields": {}}}}, "0x4803 is not a request"),
        ({"requests": {"0x9999": {"fields": {}}}}, "0x9999 is not a request"),
        ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"maximun": 5}}}}}, "unknown key"),
        ({"requests": {"0x4801": {"fields": {"conveyor.speed": "no-such-kind"}}}}, "unknown kind"),
        ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"minimum": 5, "maximum": 1}}}}}, "empty range"),
        ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"maximum": "1.0e6"}}}}}, "must be a number"),
        ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"pattern": "x"}}}}}, "do not apply"),
        ({"requests": {"0x4801": {"fields": {"track": {"maximum": 1}}}}}, "type 'object'"),
        (
            {"requests": {"0x4801": {"ordered": [{"fields": ["conveyor.minEncoderVal", "conveyor.maxEncoderVl"]}]}}},
            "maxEncoderVl: no such field",
        ),
        ({"requests": {"0x4801": {"ordered": [{"fields": ["conveyor.minEncoderVal"]}]}}}, "expected"),
        ({"requests": {"0x4801": {"field": {}}}}, "expected 'fields'"),
        ({"request": {}}, "expected a mapping"),
    ],
)
def test_a_typo_is_an_error_at_load(change: dict[str, Any], match: str) -> None:
    data = {"kinds": {"encoder-count": {"integral": True}}, **change}
    with pytest.raises(DomainConfigError, match=match):
        parse_domain(data, PROFILE)


def test_a_malformed_domain_file_is_a_usage_error(tmp_path: Any) -> None:
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "domain.yaml").write_text(yaml.safe_dump({"requests": {"0x4801": {"fields": {"nope": {"maximum": 1}}}}}))
    broken = dataclasses.replace(PROFILE, name="broken", folder=folder)
    with pytest.raises(UsageError, match=r"domain\.yaml: 0x4801 nope: no such field"):
        load_domain(broken)
    assert load_domain(dataclasses.replace(PROFILE, name="bare", folder=tmp_path)).commands == {}


# -- what lies outside --------------------------------------------------------------------------

OUTSIDE = [
    (0x4801, "conveyor.maxEncoderVal", 2**70, "above the maximum"),
    (0x4801, "conveyor.minEncoderVal", -(2**70), "below the minimum"),
    (0x4801, "conveyor.maxEncoderVal", 2.0**53 + 2, "above the maximum"),
    (0x4801, "compensation.encoderVal", 66.5, "not a whole number"),
    (0x4801, "conveyor.encoderResolution", 0, "below the minimum"),
    (0x4801, "conveyor.minEncoderVal", 2147483647.0, "must be below conveyor.maxEncoderVal"),
    (0x4823, "sensorPos.A", 1e16, "above the maximum"),
    (0x4823, "sensorPos.X", 1e7, "above the maximum"),
    (0x483A, "pos.3", 1e16, "above the maximum"),
    (0x483A, "pos.5", -1.5e308, "no finite degree twin"),
    (0x483A, "delayDetectTime", -0.5, "below the minimum"),
    (0x4830, "position.trackRangeYMin", 400.0, "must be below position.trackRangeYMax"),
    (0x4830, "position.trackRangeZMax", 0.0, "must be below position.trackRangeZMax|trackRangeZMin"),
    (0x4830, "position.receLatestPos", 999.0, "at most position.trackRangeXMax"),
    (0x4804, "detectSrc.globalVar", "GA1", "does not match"),
    (0x4804, "detectSrc.DI_capturePos", -1, "below the minimum"),
]


@pytest.mark.parametrize(("command", "path", "value", "match"), OUTSIDE)
def test_out_of_domain_values_are_detected(command: int, path: str, value: Any, match: str) -> None:
    payload = with_value(example(command), path, value)
    assert PROFILE.messages[command].validate(payload) == []  # the schema allows it
    issues = DOMAIN.outside(command, payload)
    assert issues, f"{path}={value!r} not detected"
    assert any(__import__("re").search(match, str(i)) for i in issues), issues


def test_the_spec_examples_are_inside() -> None:
    for command in DOMAIN.commands:
        spec = PROFILE.messages[command]
        for doc in spec.schema.get("examples", []):
            assert DOMAIN.outside(command, doc) == [], (spec.hex, doc)


def test_wrong_types_and_absent_fields_are_the_schemas_business() -> None:
    assert DOMAIN.outside(0x4801, {"conveyor": {"maxEncoderVal": "big"}}) == []
    assert DOMAIN.outside(0x4801, {"robot": 1}) == []
    assert DOMAIN.outside(0x4801, None) == []
    assert DOMAIN.outside(0x4802, {"robot": 1, "conveyorID": 1}) == []  # no domain of its own


def test_degree_twins_under_both_formulas() -> None:
    assert degrees_finite(math.pi) and degrees_finite(1e300)
    assert not degrees_finite(1.5e308) and not degrees_finite(-1.5e308)
    assert not degrees_finite(3e306)  # x * 180 overflows before the division by pi
    assert not degrees_finite(2**1100)


def test_every_breach_of_an_inside_payload_is_outside_and_schema_valid() -> None:
    for command in DOMAIN.commands:
        spec = PROFILE.messages[command]
        doc = DOMAIN.arrange(command, spec.schema["examples"][0])
        breaches = list(DOMAIN.breaches(command, doc))
        assert breaches, spec.hex
        for payload, what in breaches:
            assert DOMAIN.outside(command, payload), (spec.hex, what)
            assert spec.validate(payload) == [], (spec.hex, what)


# -- valid mode draws from schema ∩ domain ------------------------------------------------------

REQUESTS = [m for m in PROFILE if m.kind == "request"]
ROUND_TRIP = settings(
    max_examples=80, derandomize=True, deadline=None, database=None, suppress_health_check=list(HealthCheck)
)


@pytest.mark.parametrize("spec", REQUESTS, ids=lambda m: m.hex)
def test_every_valid_mode_value_is_inside_the_domain_and_the_schema(spec: Any) -> None:
    @ROUND_TRIP
    @given(within_domain(DOMAIN, spec.command, spec.schema))
    def check(value: Any) -> None:
        assert spec.validate(value) == [], value
        assert DOMAIN.outside(spec.command, value) == [], value
        json.dumps(value, allow_nan=False)

    check()


def _leaf(doc: Any, path: str) -> Any:
    for p in path.split("."):
        doc = doc[int(p) if p.isdigit() else p]
    return doc


@functools.cache
def drawn(command: int) -> list[Any]:
    """Values valid mode draws for a command (generation only: no shrinking)."""
    out: list[Any] = []

    @settings(ROUND_TRIP, max_examples=400, phases=[Phase.generate])
    @given(within_domain(DOMAIN, command, PROFILE.messages[command].schema))
    def collect(value: Any) -> None:
        out.append(value)

    collect()
    return out


@pytest.mark.parametrize(
    ("command", "path", "wanted"),
    [
        (0x4801, "conveyor.maxEncoderVal", 2**53),
        (0x4801, "conveyor.minEncoderVal", -(2**53)),
        (0x4801, "compensation.encoderVal", 0),
        (0x4801, "conveyor.encoderResolution", 1.0e-6),
        (0x483A, "pos.3", math.pi),
        (0x483A, "pos.4", -math.pi),
        (0x483A, "delayDetectTime", 86400),
        (0x4830, "position.trackRangeXMax", 1.0e6),
        (0x4804, "detectSrc.DI_capturePos", 4096),
    ],
)
def test_the_domains_edges_are_drawn(command: int, path: str, wanted: Any) -> None:
    assert any(_leaf(v, path) == wanted for v in drawn(command))


def test_integral_numbers_are_also_drawn_as_floats() -> None:
    values = drawn(0x4801)
    assert any(isinstance(x := v["conveyor"]["maxEncoderVal"], float) and x.is_integer() and abs(x) > 1 for v in values)
    assert any(isinstance(x := v["conveyor"]["speed"], float) and x.is_integer() and x > 1 for v in values)
    assert all(float(v["compensation"]["encoderVal"]).is_integer() for v in values)


# -- check: a set outside the domain leaves its group unknown -----------------------------------

WAIT = traces.payload(0x483A)


@pytest.mark.parametrize(("path", "value"), [("pos.3", 1e16), ("pos.5", -1.5e308), ("delayDetectTime", -1.0)])
def test_state_after_an_out_of_domain_set_is_not_checked(path: str, value: Any) -> None:
    tr = traces.Trace()
    tr.request(0x483A, WAIT)
    tr.request(0x483A, with_value(WAIT, path, value))  # the controller ignores it
    tr.request(0x483B, traces.ident())
    tr.reply(0x483C, traces.waitpoint_reply(WAIT))
    findings, engine = tr.run()
    assert [f for f in findings if f.rule.startswith("STATE-")] == []
    assert engine.coverage.rules["STATE-SET-INQUIRE"]["not_checked"] == 1
    # the same reply after an inside set that it does not return is a finding
    tr = traces.Trace()
    tr.request(0x483A, with_value(WAIT, "pos.3", 1.0))
    tr.request(0x483B, traces.ident())
    tr.reply(0x483C, traces.waitpoint_reply(WAIT))
    assert traces.found(tr.check()) == {("STATE-SET-INQUIRE", "0x483A")}


def test_an_encoder_limit_beyond_int64_is_not_judged_either_way() -> None:
    stored = traces.payload(0x4801)
    huge = with_value(stored, "conveyor.maxEncoderVal", 2**70)
    for reply in (stored, huge):  # ignored, or stored as sent
        tr = traces.Trace()
        tr.request(0x4801, huge)
        tr.request(0x4802, traces.ident())
        tr.reply(0x4803, traces.conveyor_reply(reply))
        findings, engine = tr.run()
        assert [f for f in findings if f.rule == "STATE-SET-INQUIRE"] == [], findings
        assert engine.coverage.rules["STATE-SET-INQUIRE"]["not_checked"] == 1


# -- certify's model forgets the group ----------------------------------------------------------


def test_the_model_forgets_a_group_set_outside_the_domain() -> None:
    model = ControllerModel(PLAN.model, 1, (1,))
    wait = {**WAIT, "robot": 1, "conveyorID": 1}
    reply = traces.waitpoint_reply(wait)
    assert model.apply(Exchange(0x483A, wait, frames=(1,))) == []
    assert model.apply(Exchange(0x483A, with_value(wait, "pos.3", -1.5e308), frames=(2,))) == []
    assert model.apply(Exchange(0x483B, traces.ident(), 0x483C, reply, (3, 4))) == []  # ignored: fine
    assert model.apply(Exchange(0x483A, with_value(wait, "pos.0", 1e7), frames=(5,))) == []
    stored = traces.waitpoint_reply(with_value(wait, "pos.0", 1e7))
    assert model.apply(Exchange(0x483B, traces.ident(), 0x483C, stored, (6, 7))) == []  # stored: fine too
    # an inside set is judged again
    assert model.apply(Exchange(0x483A, with_value(wait, "pos.0", 5.0), frames=(8,))) == []
    [m] = model.apply(Exchange(0x483B, traces.ident(), 0x483C, reply, (9, 10)))
    assert m.rule == "MODEL-SET-INQUIRE"


def test_scenario_and_reset_requests_are_inside_the_domain() -> None:
    ids = Ids(1, (1, 2))
    steps = [*PLAN.reset, *PLAN.robustness.probes, *(s for sc in PLAN.scenarios for s in sc.steps)]
    for step in steps:
        if step.command is None:
            continue
        request = build_request(step, ids, PROFILE)
        if request is not None:
            assert DOMAIN.outside(request.command, request.payload) == [], (hex(request.command), request.payload)
