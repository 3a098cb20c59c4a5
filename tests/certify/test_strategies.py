"""Strategies compiled from the catalog's schemas: valid values validate, invalid ones break one
location, everything shrinks towards simple values."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import HealthCheck, find, given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from proto_probe.certify.strategies import (
    INT64_MAX,
    INT64_MIN,
    UnsupportedSchema,
    from_schema,
    invalid_from_schema,
    mutation_sites,
    pinned,
)
from proto_probe.protocol.catalog import load_profile
from proto_probe.protocol.validation import SchemaChecker

PROFILE = load_profile()
MESSAGES = sorted(PROFILE, key=lambda m: m.command)
REQUESTS = [m for m in MESSAGES if m.kind == "request"]
IDS = ("robot", "conveyorID", "srcConveyorID", "dstConveyorID")
QUICK = settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow], deadline=None)


def leaves(value: Any) -> list[Any]:
    if isinstance(value, dict):
        return [x for v in value.values() for x in leaves(v)]
    if isinstance(value, list):
        return [x for v in value for x in leaves(v)]
    return [value]


def key_orders(value: Any, schema: Any) -> list[tuple[list[str], list[str]]]:
    """(keys as generated, keys in schema order) for every object in value."""
    out: list[tuple[list[str], list[str]]] = []
    if isinstance(value, dict):
        props = list(schema.get("properties", {}))
        out.append((list(value), [k for k in props if k in value]))
        for k, v in value.items():
            out += key_orders(v, schema["properties"][k])
    return out


@pytest.mark.parametrize("spec", MESSAGES, ids=lambda m: m.hex)
def test_every_generated_value_validates(spec: Any) -> None:
    validator = Draft202012Validator(spec.schema)

    @QUICK
    @given(from_schema(spec.schema))
    def check(value: Any) -> None:
        errors = [e.message for e in validator.iter_errors(value)]
        assert not errors, (value, errors)
        text = json.dumps(value, allow_nan=False, ensure_ascii=False)
        text.encode("utf-8")
        for leaf in leaves(value):
            if isinstance(leaf, int) and not isinstance(leaf, bool):
                assert INT64_MIN <= leaf <= INT64_MAX
        for got, wanted in key_orders(value, spec.schema):
            assert got == wanted

    check()


def test_values_shrink_to_the_simplest_document() -> None:
    schema = PROFILE.messages[0x4801].schema
    assert find(from_schema(schema), lambda v: True) == {
        "compensation": {"encoderVal": 0.0, "time": 0.0},
        "conveyor": {
            "encoderDirection": 1,
            "encoderResolution": 0.0,
            "maxEncoderVal": 0.0,
            "minEncoderVal": 0.0,
            "posRecordMode": 0,
            "speed": 0.0,
            "userCoord": 1,
        },
        "conveyorID": 1,
        "robot": 1,
        "track": {"height": 0, "track_on_run_mode_with_target_overrun": 0},
    }


def test_shrinking_finds_the_boundary_and_keeps_the_rest_simple() -> None:
    schema = PROFILE.messages[0x483A].schema
    found = find(from_schema(schema), lambda v: v["pos"][3] > 100 and v["isWait"])
    assert found["pos"] == [0.0, 0.0, 0.0, 101.0, 0.0, 0.0]
    assert found["isWait"] is True and found["delayDetectTime"] == 0.0
    found = find(from_schema(PROFILE.messages[0x4833].schema), lambda v: v["type"] >= 5)
    assert found == {"robot": 1, "conveyorID": 1, "type": 5}


@QUICK
@given(st.data())
def test_pinned_ids_take_only_the_given_values(data: st.DataObject) -> None:
    spec = data.draw(st.sampled_from(REQUESTS))
    schema = pinned(spec.schema, {"robot": [2], "conveyorID": [8, 9], "srcConveyorID": [8, 9], "dstConveyorID": [8, 9]})
    value = data.draw(from_schema(schema))
    assert spec.validator.is_valid(value)
    if "robot" in spec.properties:
        assert value["robot"] == 2
    for key in ("conveyorID", "srcConveyorID", "dstConveyorID"):
        if key in spec.properties:
            assert value[key] in (8, 9)


@pytest.mark.parametrize("spec", [m for m in REQUESTS if mutation_sites(m.schema, IDS)], ids=lambda m: m.hex)
def test_invalid_values_break_exactly_one_location(spec: Any) -> None:
    validator = Draft202012Validator(spec.schema)
    checker = SchemaChecker(spec)
    protected = [k for k in IDS if k in spec.properties]

    @QUICK
    @given(invalid_from_schema(spec.schema, protected))
    def check(pair: Any) -> None:
        value, violation = pair
        errors = list(validator.iter_errors(value))
        assert errors, (value, violation)
        assert {tuple(e.absolute_path) for e in errors} == {violation.path}, (value, violation)
        assert checker.judge(value).issues, (value, violation)  # an error for check too, not a deviation
        for key in protected:
            assert isinstance(value[key], int) and 1 <= value[key] <= 9
        json.dumps(value, allow_nan=False)

    check()


def test_every_keyword_kind_is_broken_somewhere() -> None:
    kinds = {site.violation.keyword for spec in REQUESTS for site in mutation_sites(spec.schema, IDS)}
    # a field left out or an undocumented one added is a deviation, never invalid input
    assert kinds == {"type", "enum", "minimum", "maximum", "minItems", "maxItems"}


def test_protected_ids_are_never_broken() -> None:
    for spec in REQUESTS:
        for site in mutation_sites(spec.schema, IDS):
            path = site.violation.path
            assert not (path and path[0] in IDS), (spec.hex, site.violation)


def test_invalid_values_shrink_to_the_boundary() -> None:
    schema = PROFILE.messages[0x4811].schema
    found = find(invalid_from_schema(schema, IDS), lambda p: p[1].keyword == "maximum")
    assert found[0] == {"robot": 1, "conveyorID": 1, "posNum": 4}
    found = find(invalid_from_schema(schema, IDS), lambda p: p[1].keyword == "minimum")
    assert found[0]["posNum"] == 0


def test_unsupported_keywords_fail_loudly() -> None:
    with pytest.raises(UnsupportedSchema, match="uniqueItems"):
        from_schema({"type": "array", "uniqueItems": True})
    with pytest.raises(UnsupportedSchema, match="multipleOf"):
        from_schema({"type": "number", "multipleOf": 0.5})
    with pytest.raises(UnsupportedSchema, match="required but not described"):
        from_schema({"type": "object", "required": ["x"]})


def test_any_of_and_one_of() -> None:
    schema = {
        "oneOf": [{"type": "integer", "minimum": 0, "maximum": 5}, {"type": "integer", "minimum": 3, "maximum": 9}]
    }
    validator = Draft202012Validator(schema)

    @QUICK
    @given(from_schema(schema))
    def check(v: int) -> None:
        assert validator.is_valid(v) and v not in (3, 4, 5)

    check()
    assert find(from_schema({"anyOf": [{"type": "boolean"}, {"type": "null"}]}), lambda v: v is not None) is False


def test_conditional_fields_are_all_generated_like_the_spec_example() -> None:
    """0x4804's detectSrc documents visionID, DI_capturePos and globalVar each with its type;
    certify sends them all, as the spec's example does, whatever the type drawn."""
    value = find(from_schema(PROFILE.messages[0x4804].schema), lambda v: v["detectSrc"]["type"] == 2)
    assert list(value["detectSrc"]) == [
        "type",
        "globalVar",
        "DI_capturePos",
        "visionID",
        "vision_io_filter_type",
        "vision_latch_encoder_value_type",
    ]
    with pytest.raises(UnsupportedSchema, match="allOf"):
        from_schema({"type": "object", "allOf": [{"if": {}, "then": {"minProperties": 1}}]})
