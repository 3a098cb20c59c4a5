"""The rtl-22.07 JSON Schemas: well-formed, one per catalog message, and true to the spec page.

The spec examples are extracted from the vendored spec page itself (never retyped here), so a schema
that stops accepting what the vendor documents, or a catalog that drifts from the page, fails.
"""

from __future__ import annotations

import copy
import json
import re
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import yaml
from jsonschema import Draft202012Validator
from jsonschema.validators import validator_for

ROOT = Path(__file__).resolve().parents[2]
PROFILE_DIR = ROOT / "conformance" / "rtl-22.07"
SCHEMAS_DIR = ROOT / "schemas"
SCHEMA_SUBDIR = SCHEMAS_DIR / "rtl-22.07"

DRAFT_2020_12 = "https://json-schema.org/draft/2020-12/schema"
ID_PREFIX = "https://proto-probe.dev/schemas/"

HEADER_RE = re.compile(r"^(0x48[0-9A-F]{2}) ([A-Z_]+)$", re.MULTILINE)
JSON_MARK_RE = re.compile(r"^json\n", re.MULTILINE)
COMMAND_WORD_RE = re.compile(r"0x48[0-9A-Fa-f]{2}")
INLINE_3C02_RE = re.compile(r"0x3C02(?=\{)")

#: how many ``json`` examples the spec page holds (every 0x48xx section except 0x4806's)
EXPECTED_EXAMPLE_COUNT = 41
#: spec sections without an example (0x4806 says only 数据同0x4804)
SECTIONS_WITHOUT_EXAMPLE = {"0x4806"}


def hexword(command: int) -> str:
    return f"0x{command:04X}"


@cache
def profile() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((PROFILE_DIR / "profile.yaml").read_text("utf-8"))
    return data


@cache
def messages() -> dict[str, dict[str, Any]]:
    return {hexword(m["command"]): m for m in profile()["messages"]}


@cache
def spec_text() -> str:
    spec: str = profile()["spec"]
    return (PROFILE_DIR / spec).read_text("utf-8")


@cache
def spec_headers() -> list[tuple[int, str, str]]:
    """(offset, command word, name) of every ``0x48NN NAME`` header line, in page order."""
    return [(m.start(), m.group(1), m.group(2)) for m in HEADER_RE.finditer(spec_text())]


@cache
def spec_examples() -> dict[str, list[Any]]:
    """Every ``json`` example of the page, attributed to the nearest preceding header."""
    text = spec_text()
    decoder = json.JSONDecoder()
    found: dict[str, list[Any]] = {}
    for mark in JSON_MARK_RE.finditer(text):
        owners = [cmd for offset, cmd, _ in spec_headers() if offset < mark.start()]
        assert owners, f"json example at offset {mark.start()} precedes every header"
        pos = mark.end()
        while text[pos].isspace():
            pos += 1
        assert text[pos] == "{", f"no object after the json line at offset {mark.start()}"
        example, _end = decoder.raw_decode(text, pos)
        found.setdefault(owners[-1], []).append(example)
    return found


def inline_3c02_examples() -> list[Any]:
    """The 0x3C02 payloads the page quotes inline (``0x3C02{"result":true}`` under 0x4810)."""
    text = spec_text()
    decoder = json.JSONDecoder()
    return [decoder.raw_decode(text, m.end())[0] for m in INLINE_3C02_RE.finditer(text)]


@cache
def schema(cmd: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((SCHEMAS_DIR / messages()[cmd]["schema"]).read_text("utf-8"))
    return data


def is_valid(cmd: str, payload: Any) -> bool:
    return bool(Draft202012Validator(schema(cmd)).is_valid(payload))


def canonical(value: Any) -> str:
    """Type-, order- and value-exact rendering (66 and 66.0 differ, as do key orders)."""
    return json.dumps(value, ensure_ascii=False)


# ------------------------------------------------------------------ 1. files and metaschema


def test_one_schema_file_per_message_and_no_stray_file() -> None:
    declared = sorted(m["schema"] for m in messages().values())
    assert len(declared) == len(set(declared)) == len(messages()) == 47
    for cmd, message in messages().items():
        assert message["schema"] == f"rtl-22.07/{cmd}.json"
    on_disk = sorted(p.relative_to(SCHEMAS_DIR).as_posix() for p in SCHEMA_SUBDIR.iterdir())
    assert on_disk == declared


@pytest.mark.parametrize("cmd", sorted(messages()))
def test_schema_is_valid_under_its_metaschema(cmd: str) -> None:
    s = schema(cmd)
    assert s["$schema"] == DRAFT_2020_12
    validator_for(s).check_schema(s)
    assert validator_for(s) is Draft202012Validator


@pytest.mark.parametrize("cmd", sorted(messages()))
def test_schema_header_fields(cmd: str) -> None:
    s = schema(cmd)
    message = messages()[cmd]
    assert s["$id"] == ID_PREFIX + message["schema"]
    assert s["title"] == f"{cmd} {message['name']}"
    assert s["type"] == "object"
    assert isinstance(s.get("description"), str) and s["description"].strip()


def _walk(node: Any, path: str = "#") -> list[tuple[str, Any]]:
    out = [(path, node)]
    if isinstance(node, dict):
        for key, value in node.items():
            if key not in ("examples", "enum", "const", "required"):
                out += _walk(value, f"{path}/{key}")
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += _walk(value, f"{path}/{i}")
    return out


@pytest.mark.parametrize("cmd", sorted(messages()))
def test_schema_is_self_contained(cmd: str) -> None:
    for path, node in _walk(schema(cmd)):
        if isinstance(node, dict) and "$ref" in node:
            assert node["$ref"].startswith("#/$defs/"), f"{path}: external $ref {node['$ref']}"


@pytest.mark.parametrize("cmd", sorted(messages()))
def test_additional_properties_policy_at_every_level(cmd: str) -> None:
    """Requests' documented shape closed, replies and pushes open, written explicitly on every
    object schema (an ``if`` is a condition on an object, not an object's shape)."""
    expected = messages()[cmd]["kind"] != "request"
    objects = [
        (path, node)
        for path, node in _walk(schema(cmd))
        if isinstance(node, dict) and (node.get("type") == "object" or "properties" in node) and "/if" not in path
    ]
    assert objects
    for path, node in objects:
        assert node.get("additionalProperties") is expected, f"{path}: additionalProperties"


# ------------------------------------------------------------------ 2-4. spec examples and catalog


def test_extractor_found_every_example() -> None:
    examples = spec_examples()
    assert sum(len(v) for v in examples.values()) == EXPECTED_EXAMPLE_COUNT
    assert all(len(v) == 1 for v in examples.values()), "a section with more than one example"
    headers = [cmd for _, cmd, _ in spec_headers()]
    assert len(headers) == len(set(headers)) == EXPECTED_EXAMPLE_COUNT + len(SECTIONS_WITHOUT_EXAMPLE)
    assert set(headers) - set(examples) == SECTIONS_WITHOUT_EXAMPLE


def test_every_section_with_a_json_block_got_its_example() -> None:
    text = spec_text()
    bounds = [offset for offset, _, _ in spec_headers()] + [len(text)]
    for (offset, cmd, _), end in zip(spec_headers(), bounds[1:], strict=True):
        has_block = JSON_MARK_RE.search(text, offset, end) is not None
        assert (cmd in spec_examples()) == has_block, cmd
        assert cmd in messages(), f"{cmd} has a spec section but no catalog entry"


@pytest.mark.parametrize("cmd", sorted(spec_examples()))
def test_spec_example_validates(cmd: str) -> None:
    for example in spec_examples()[cmd]:
        errors = [e.message for e in Draft202012Validator(schema(cmd)).iter_errors(example)]
        assert not errors, f"{cmd}: {errors}"


def test_inline_3c02_example_validates() -> None:
    inline = inline_3c02_examples()
    assert inline == [{"result": True}]
    for example in inline:
        assert is_valid("0x3C02", example)


def test_every_command_word_of_the_spec_is_in_the_catalog() -> None:
    words = {w.upper().replace("0X", "0x") for w in COMMAND_WORD_RE.findall(spec_text())}
    assert len(words) >= 40
    assert words <= set(messages()), sorted(words - set(messages()))
    conveyor_messages = {cmd for cmd in messages() if cmd.startswith("0x48")}
    assert conveyor_messages == {cmd for _, cmd, _ in spec_headers()}


@pytest.mark.parametrize(("cmd", "name"), [(cmd, name) for _, cmd, name in spec_headers()])
def test_spec_header_name_matches_catalog(cmd: str, name: str) -> None:
    assert messages()[cmd]["name"] == name


def test_0x4812_keeps_the_spec_typo() -> None:
    assert messages()["0x4812"]["name"] == "RACK_CONVEYOR_CALIBRATION_INQUIRE"


@pytest.mark.parametrize("cmd", sorted(messages()))
def test_schema_examples_are_the_spec_examples(cmd: str) -> None:
    s = schema(cmd)
    if cmd in spec_examples():
        assert canonical(s.get("examples")) == canonical(spec_examples()[cmd])
    elif cmd == "0x3C02":
        assert canonical(s.get("examples")) == canonical(inline_3c02_examples())
    elif cmd == "0x7266":
        # not on the conveyor page: the wire-format notes' heartbeat test vector
        assert s.get("examples") == [{"time": 1765600000000}]
    else:
        assert "examples" not in s, f"{cmd}: the spec gives no example, none may be invented"
    for example in s.get("examples", []):
        assert is_valid(cmd, example)


# ------------------------------------------------------------------ 5. the constraints bite

DELETE = object()


def mutate(cmd: str, path: tuple[str | int, ...], value: Any) -> Any:
    """The spec example of ``cmd`` with the value at ``path`` replaced (or deleted, or added)."""
    payload = copy.deepcopy(spec_examples()[cmd][0])
    node = payload
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return payload


NULL7 = [679.5, -209.9, -25.3, 3.14, 0.0, 0.43, None]

MUTATIONS: list[tuple[str, tuple[str | int, ...], Any, bool]] = [
    # identity ranges
    ("0x4802", ("robot",), 0, False),
    ("0x4802", ("robot",), 5, False),
    ("0x4802", ("robot",), 4, True),
    ("0x4802", ("robot",), 1.0, True),
    ("0x4802", ("robot",), True, False),
    ("0x4802", ("robot",), "1", False),
    ("0x4802", ("conveyorID",), 10, False),
    ("0x4802", ("conveyorID",), 0, False),
    ("0x4802", ("conveyorID",), 9, True),
    ("0x4803", ("robot",), 5, False),
    ("0x4808", ("conveyorID",), 10, False),
    ("0x4835", ("dstConveyorID",), 10, False),
    ("0x4835", ("srcConveyorID",), 0, False),
    ("0x4835", ("conveyorID",), 1, False),
    # posNum, type
    ("0x4811", ("posNum",), 4, False),
    ("0x4811", ("posNum",), 0, False),
    ("0x4811", ("posNum",), 3, True),
    ("0x4812", ("posNum",), 4, False),
    ("0x4814", ("posNum",), 4, False),
    ("0x4813", ("posNum",), 4, False),
    ("0x4820", ("type",), 2, False),
    ("0x4820", ("type",), 1, True),
    ("0x4833", ("type",), 0, False),
    ("0x4833", ("type",), 8, False),
    ("0x4833", ("type",), 7, True),
    ("0x4837", ("type",), 8, False),
    ("0x4834", ("type",), 8, False),
    # enums and ranges of 0x4801/0x4803/0x4804
    ("0x4801", ("conveyor", "encoderDirection"), 0, False),
    ("0x4801", ("conveyor", "encoderDirection"), -1, True),
    ("0x4801", ("conveyor", "posRecordMode"), 2, False),
    ("0x4801", ("conveyor", "userCoord"), 10, False),
    ("0x4801", ("conveyor", "userCoord"), 0, False),
    ("0x4801", ("track", "height"), 2, False),
    ("0x4801", ("track", "track_on_run_mode_with_target_overrun"), 2, False),
    ("0x4801", ("compensation", "encoderVal"), 66.5, True),
    ("0x4803", ("conveyor", "encoderDirection"), 0, False),
    ("0x4804", ("detectSrc", "type"), 3, False),
    ("0x4804", ("detectSrc", "type"), 2, True),
    ("0x4804", ("detectSrc", "vision_io_filter_type"), 2, False),
    ("0x4804", ("detectSrc", "vision_latch_encoder_value_type"), 2, False),
    ("0x4804", ("detectSrc", "globalVar"), 18, False),
    ("0x4804", ("identification", "type"), 2, False),
    ("0x4804", ("identification", "communication"), 2, False),
    ("0x4804", ("identification", "sensorTrg"), 2, False),
    ("0x480F", ("userCoord",), 10, False),
    # closed requests, open replies, at every level
    ("0x4802", ("extra",), 1, False),
    ("0x4801", ("conveyor", "extra"), 1, False),
    ("0x4823", ("sensorPos", "D"), 1.0, False),
    ("0x4830", ("position", "posToMove"), [], False),
    ("0x4803", ("extra",), 1, True),
    ("0x4803", ("conveyor", "extra"), 1, True),
    ("0x4817", ("sensorPos", "D"), 1.0, True),
    ("0x4832", ("position", "extra"), 1, True),
    # encoder values: int64 integers, sent as numbers
    ("0x4808", ("conveyor", "encoderValue"), "72361", False),
    ("0x4808", ("conveyor", "encoderValue"), 72361.5, False),
    ("0x4808", ("conveyor", "encoderValue"), 72361.0, True),
    ("0x4808", ("conveyor", "encoderValue"), 2**63, False),
    ("0x4808", ("conveyor", "encoderValue"), -(2**63), True),
    ("0x4803", ("conveyor", "encoderValue"), 0.5, False),
    ("0x4813", ("encodorValue",), "72329", False),
    ("0x4813", ("encodorValue",), 72329.0, True),
    ("0x4819", ("sensorCalibration", "IO_encodorValue"), 1.5, False),
    ("0x4819", ("sensorCalibration", "calib_encodorValue"), None, False),
    # poses
    ("0x483C", ("pos",), NULL7, True),
    ("0x483C", ("pos",), [None, *NULL7[1:]], False),
    ("0x483C", ("pos",), NULL7[:6], True),
    ("0x483C", ("pos",), [*NULL7[:6], 0.0, 0.0], False),
    ("0x483C", ("pos",), NULL7[:5], False),
    ("0x483C", ("posDeg",), NULL7, False),
    ("0x483C", ("delayDetectTime",), False, False),
    ("0x483E", ("pos",), [1, 2, 3, 4, 5, 6], True),
    ("0x483E", ("pos",), [1, 2, 3, 4, 5, 6, None], False),
    ("0x483A", ("pos",), [1, 2, 3, 4, 5, 6, 7], False),
    ("0x483A", ("pos",), [1, 2, 3, 4, 5], False),
    ("0x483A", ("isWait",), "false", False),
    ("0x483A", ("delayDetectTime",), "0.5", False),
    ("0x480F", ("userFrame",), [1, 2, 3, 4, 5], False),
    ("0x480F", ("userFrameDeg",), [1, 2, 3, 4, 5, 6, 7], False),
    ("0x4832", ("position", "posToMove", 6), DELETE, False),
    ("0x4832", ("position", "posToMove", 0, 5), DELETE, False),
    ("0x4832", ("position", "posToMove", 0, 0), None, False),
    # required fields
    ("0x4802", ("conveyorID",), DELETE, False),
    ("0x4815", ("robot",), DELETE, False),
    ("0x4801", ("track", "height"), DELETE, False),
    ("0x4803", ("conveyor", "encoderValue"), DELETE, False),
    # 0x4804 (type 0): globalVar documented for type 2, DI_capturePos for 1, visionID for 0
    ("0x4804", ("detectSrc", "globalVar"), DELETE, True),
    ("0x4804", ("detectSrc", "DI_capturePos"), DELETE, True),
    ("0x4804", ("detectSrc", "visionID"), DELETE, False),
    ("0x4804", ("detectSrc", "vision_io_filter_type"), DELETE, False),
    ("0x4817", ("sensorPos", "C"), DELETE, False),
    ("0x4817", ("sensorPosDeg", "X"), DELETE, False),
    ("0x4823", ("sensorPos", "A"), DELETE, False),
    ("0x481D", ("grabGesture", "Z"), DELETE, False),
    ("0x481D", ("grabGestureDeg",), DELETE, False),
    ("0x4819", ("sensorCalibration", "IO_time"), DELETE, False),
    ("0x4813", ("posX",), DELETE, False),
    ("0x4834", ("value",), DELETE, False),
    ("0x483C", ("posDeg",), DELETE, False),
    ("0x4832", ("position", "receLatestPos"), DELETE, False),
    # 0x4813/0x4819 carry no robot/conveyorID, but accept them in range
    ("0x4813", ("robot",), 1, True),
    ("0x4813", ("conveyorID",), 10, False),
    ("0x4819", ("conveyorID",), 1, True),
    ("0x4819", ("robot",), 0, False),
]


@pytest.mark.parametrize(
    ("cmd", "path", "value", "valid"),
    MUTATIONS,
    ids=[f"{c}-{'.'.join(map(str, p))}={'DELETE' if v is DELETE else v!r}" for c, p, v, _ in MUTATIONS],
)
def test_mutated_spec_example(cmd: str, path: tuple[str | int, ...], value: Any, valid: bool) -> None:
    assert is_valid(cmd, spec_examples()[cmd][0]), "the unmutated example must be valid"
    assert is_valid(cmd, mutate(cmd, path, value)) is valid


LITERALS: list[tuple[str, Any, bool]] = [
    ("0x3C02", {"result": True}, True),
    ("0x3C02", {"result": False, "status": {"O": True, "X": False, "Y": False}}, True),
    ("0x3C02", {"result": False, "status": {"O": True, "X": False}}, False),
    ("0x3C02", {"result": False, "status": {"O": 1, "X": 0, "Y": 0}}, False),
    ("0x3C02", {"status": {"O": True, "X": True, "Y": True}}, False),
    ("0x3C02", {"result": "true"}, False),
    ("0x3C02", {"result": True, "extra": 1}, True),
    ("0x7266", {"time": 1765600000000}, True),
    ("0x7266", {"time": -1}, False),
    ("0x7266", {"time": 1.5}, False),
    ("0x7266", {}, False),
    ("0x7266", {"time": 1, "extra": 1}, False),
    ("0x7267", {"time": 1765600000000}, True),
    ("0x7267", {"time": 1765600000000, "extra": 1}, True),
    ("0x7267", {}, False),
    ("0x2B03", {}, True),
    ("0x2B03", {"code": 1, "anything": [1, 2]}, True),
    ("0x2B03", [], False),
    ("0x2B04", {"code": "W1"}, True),
    ("0x2B04", "warning", False),
    ("0x4815", {}, False),
    ("0x4813", {"posNum": 1, "posX": 1.0, "posY": 1.0, "encodorValue": 1}, True),
]


@pytest.mark.parametrize(("cmd", "payload", "valid"), LITERALS)
def test_literal_payload(cmd: str, payload: Any, valid: bool) -> None:
    assert is_valid(cmd, payload) is valid


def test_0x4806_is_0x4804_as_a_reply() -> None:
    request = spec_examples()["0x4804"][0]
    assert is_valid("0x4806", request)
    assert is_valid("0x4806", {**request, "extra": 1})
    assert not is_valid("0x4804", {**request, "extra": 1})
    assert not is_valid("0x4806", {k: v for k, v in request.items() if k != "detectSrc"})
    reply_props = schema("0x4806")["properties"]
    request_props = schema("0x4804")["properties"]
    assert reply_props.keys() == request_props.keys()
    assert schema("0x4806")["required"] == schema("0x4804")["required"]
