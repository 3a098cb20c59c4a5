"""The domain of valid input (conformance/<profile>/domain.yaml): loading, and what lies outside it."""

from __future__ import annotations

import math
from typing import Any

import pytest
import yaml

from proto_probe.catalog import load_profile
from proto_probe.domain import DomainConfigError, degrees_finite, load_domain, parse_domain
from proto_probe.errors import UsageError

PROFILE = load_profile()
DOMAIN = load_domain(PROFILE)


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
        if schema.get("type") in ("number", "integer") and "enum" not in schema and \
                not ("minimum" in schema and "maximum" in schema):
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


@pytest.mark.parametrize(("change", "match"), [
    ({"requests": {"0x4801": {"fields": {"conveyor.maxEncoderVl": "encoder-count"}}}}, "maxEncoderVl: no such field"),
    ({"requests": {"0x4802": {"fields": {"robott": {"maximum": 1}}}}}, "robott: no such field"),
    ({"requests": {"0x4803": {"fields": {}}}}, "0x4803 is not a request"),
    ({"requests": {"0x9999": {"fields": {}}}}, "0x9999 is not a request"),
    ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"maximun": 5}}}}}, "unknown key"),
    ({"requests": {"0x4801": {"fields": {"conveyor.speed": "no-such-kind"}}}}, "unknown kind"),
    ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"minimum": 5, "maximum": 1}}}}}, "empty range"),
    ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"maximum": "1.0e6"}}}}}, "must be a number"),
    ({"requests": {"0x4801": {"fields": {"conveyor.speed": {"pattern": "x"}}}}}, "do not apply"),
    ({"requests": {"0x4801": {"fields": {"track": {"maximum": 1}}}}}, "type 'object'"),
    ({"requests": {"0x4801": {"ordered": [{"fields": ["conveyor.minEncoderVal", "conveyor.maxEncoderVl"]}]}}},
     "maxEncoderVl: no such field"),
    ({"requests": {"0x4801": {"ordered": [{"fields": ["conveyor.minEncoderVal"]}]}}}, "expected"),
    ({"requests": {"0x4801": {"field": {}}}}, "expected 'fields'"),
    ({"request": {}}, "expected a mapping"),
])
def test_a_typo_is_an_error_at_load(change: dict[str, Any], match: str) -> None:
    data = {"kinds": {"encoder-count": {"integral": True}}, **change}
    with pytest.raises(DomainConfigError, match=match):
        parse_domain(data, PROFILE)


def test_a_malformed_domain_file_is_a_usage_error(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from proto_probe import domain

    folder = tmp_path / "conformance" / "broken"
    folder.mkdir(parents=True)
    (folder / "domain.yaml").write_text(yaml.safe_dump({"requests": {"0x4801": {"fields": {"nope": {"maximum": 1}}}}}))
    monkeypatch.setattr(domain, "load_profile", lambda name: PROFILE.__class__(
        "broken", "", folder, PROFILE.messages, PROFILE.settings))
    domain._load.cache_clear()
    try:
        with pytest.raises(UsageError, match=r"domain\.yaml: 0x4801 nope: no such field"):
            domain.load_domain("broken")
    finally:
        domain._load.cache_clear()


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
