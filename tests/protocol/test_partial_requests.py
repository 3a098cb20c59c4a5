"""Requests judged by what the spec documents: partial sets and undocumented fields are client
deviations (warnings), wrong types and missing identity fields stay errors, 0x4804's conditional
fields follow the table, and the state rules compare only what a partial set carried.

The payload shapes come from the vendor's public HMI (inexbot/Robot-HMI-React,
src/layout/pages/craft/ConveyorBeltTracking/conveyor/): what each page's save button sends,
written here as the JSON it produces (values are ours).
"""

from __future__ import annotations

import copy
import itertools
from typing import Any

import pytest

from proto_probe.certify.expected import ControllerModel, Exchange
from proto_probe.certify.plan import load_plan
from proto_probe.check.findings import Finding
from proto_probe.protocol.catalog import hexword, load_profile
from tests.helpers.traces import Trace, conveyor_reply, found, ident, payload, position_reply

PROFILE = load_profile()
HMI = "inexbot/Robot-HMI-React src/layout/pages/craft/ConveyorBeltTracking/conveyor/"
IDENTIFICATION = {"type": 0, "communication": 0, "sensorTrg": 1}
DEVIATIONS = {"REQUEST-PARTIAL", "REQUEST-UNDOCUMENTED-FIELD"}

#: (source, command, payload, the (rule, command) findings expected); never an error
VENDOR_HMI: list[tuple[str, int, dict[str, Any], set[tuple[str, str]]]] = [
    # the save of the basic page: no posRecordMode, speed or track, and a checkSpeed of its own
    (
        HMI + "Basic/index.js",
        0x4801,
        {
            **ident(),
            "conveyor": {
                "maxEncoderVal": 2147483647,
                "minEncoderVal": -2147483648,
                "encoderDirection": 1,
                "encoderResolution": 44.33,
                "userCoord": 4,
                "checkSpeed": 0,
            },
            "compensation": {"time": 10, "encoderVal": 66},
        },
        {("REQUEST-PARTIAL", "0x4801"), ("REQUEST-UNDOCUMENTED-FIELD", "0x4801")},
    ),
    # the identification page sends only the chosen detect type's field (type 0 misspelt visinoID)
    (
        HMI + "Discern/index.js",
        0x4804,
        {**ident(), "detectSrc": {"type": 0, "visinoID": 3}, "identification": IDENTIFICATION},
        {("REQUEST-PARTIAL", "0x4804"), ("REQUEST-UNDOCUMENTED-FIELD", "0x4804")},
    ),
    (
        HMI + "Discern/index.js",
        0x4804,
        {**ident(), "detectSrc": {"type": 1, "DI_capturePos": 0}, "identification": IDENTIFICATION},
        {("REQUEST-PARTIAL", "0x4804")},
    ),
    (
        HMI + "Discern/index.js",
        0x4804,
        {**ident(), "detectSrc": {"type": 2, "globalVar": "GB001"}, "identification": IDENTIFICATION},
        {("REQUEST-PARTIAL", "0x4804")},
    ),
    # the position page: one release sends the whole range, another grabheight for receLatestPos
    (HMI + "Setsite/index.js", 0x4830, payload(0x4830), set()),
    (
        HMI + "Setsite/index.js (an earlier release)",
        0x4830,
        {
            **ident(),
            "position": {
                "trackStartXPoint": 1.0,
                "trackRangeXMax": 2.0,
                "trackRangeYMin": -3.0,
                "trackRangeYMax": 3.0,
                "trackRangeZMin": 0.0,
                "trackRangeZMax": 5.0,
                "grabheight": 7.0,
            },
        },
        {("REQUEST-PARTIAL", "0x4830"), ("REQUEST-UNDOCUMENTED-FIELD", "0x4830")},
    ),
    (HMI + "Setsite/index.js (标记, 至此)", 0x4833, {**ident(), "type": 3}, set()),
    (HMI + "Basic/index.js (polled)", 0x4807, ident(), set()),
    (HMI + "Basic/index.js (复制参数)", 0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2}, set()),
    (HMI + "Basic/index.js (清空参数)", 0x4836, ident(), set()),
    # no save of 0x4823 or 0x483A is in the HMI sources read: these are shaped like its other
    # saves (the fields of one form, the rest left out)
    (
        "shaped like the HMI's saves",
        0x4823,
        {**ident(), "sensorPos": {"X": 1.0, "Y": 2.0, "Z": 3.0}},
        {("REQUEST-PARTIAL", "0x4823")},
    ),
    (
        "shaped like the HMI's saves",
        0x483A,
        {**ident(), "isWait": True, "delayDetectTime": 0.5},
        {("REQUEST-PARTIAL", "0x483A")},
    ),
    (
        "shaped like the HMI's saves",
        0x4830,
        {**ident(), "position": {"trackStartXPoint": 120.5}},
        {("REQUEST-PARTIAL", "0x4830")},
    ),
]


def _check(command: int, body: Any) -> tuple[list[Finding], Any]:
    tr = Trace()
    tr.open()
    tr.request(command, body)
    return tr.run()


@pytest.mark.parametrize(
    ("source", "command", "body", "expected"),
    VENDOR_HMI,
    ids=[f"{hexword(c)}-{i}" for i, (_, c, _, _) in enumerate(VENDOR_HMI)],
)
def test_vendor_hmi_requests_are_warnings_never_errors(
    source: str, command: int, body: dict[str, Any], expected: set[tuple[str, str]]
) -> None:
    findings, engine = _check(command, body)
    assert found(findings) == expected, (source, [str(f) for f in findings])
    assert all(f.severity == "warning" for f in findings), source
    assert engine.coverage.rules["REQUEST-SCHEMA"]["failed"] == 0


def test_deviation_findings_name_the_fields() -> None:
    _, command, body, _ = VENDOR_HMI[0]
    by_rule = {f.rule: f for f in _check(command, body)[0]}
    assert by_rule["REQUEST-PARTIAL"].message == (
        "client sent 0x4801 TRACK_CONVEYOR_CONVEYORPARAM_SET without documented field(s) conveyor.posRecordMode, "
        "conveyor.speed, track (a partial set); expected every field of rtl-22.07/0x4801.json"
    )
    assert by_rule["REQUEST-UNDOCUMENTED-FIELD"].message == (
        "client sent 0x4801 TRACK_CONVEYOR_CONVEYORPARAM_SET with undocumented field(s) conveyor.checkSpeed; "
        "expected only the fields of rtl-22.07/0x4801.json"
    )


ERRORS: list[tuple[str, int, dict[str, Any]]] = [
    # a field the HMI fills with Number("") of a text box it could not parse: NaN, sent as null
    ("a wrong type (null)", 0x4801, {**ident(), "conveyor": {"userCoord": None}}),
    ("a wrong type (string id)", 0x4804, {"robot": 1, "conveyorID": "1", "detectSrc": {"type": 1}}),
    ("a wrong type (nested)", 0x4830, {**ident(), "position": {"trackStartXPoint": "120.5"}}),
    ("out of range", 0x4801, {**ident(), "conveyor": {"userCoord": 10}}),
    ("not in the enum", 0x4804, {**ident(), "detectSrc": {"type": 3}}),
    ("too few entries", 0x483A, {**ident(), "pos": [1.0, 2.0, 3.0]}),
    ("no robot", 0x4801, {"conveyorID": 1, "conveyor": {"userCoord": 4}}),
    ("no conveyorID", 0x4830, {"robot": 1, "position": {"trackStartXPoint": 1.0}}),
    ("no posNum (which point)", 0x4811, ident()),
    ("no posNum (which point)", 0x4812, ident()),
    ("no posNum (which point)", 0x4814, ident()),
    ("no type (what to clear)", 0x4820, ident()),
    ("no type (which limit)", 0x4833, ident()),
    ("no dstConveyorID", 0x4835, {"robot": 1, "srcConveyorID": 1}),
    ("no time", 0x7266, {}),
]


@pytest.mark.parametrize(("what", "command", "body"), ERRORS, ids=[f"{hexword(c)}-{w}" for w, c, _ in ERRORS])
def test_wrong_types_ranges_and_missing_identity_stay_errors(what: str, command: int, body: dict[str, Any]) -> None:
    findings, _ = _check(command, body)
    rules = {rule for rule, word in found(findings) if word == hexword(command)}
    assert "REQUEST-SCHEMA" in rules, (what, [str(f) for f in findings])
    assert not rules & DEVIATIONS, what  # one verdict per request: its errors


#: detectSrc fields documented only with their type (the table: 当工件检测信号源为...时生效)
CONDITIONAL = {0: "visionID", 1: "DI_capturePos", 2: "globalVar"}
FULL_DETECT = payload(0x4804)["detectSrc"]


@pytest.mark.parametrize("kind", sorted(CONDITIONAL))
@pytest.mark.parametrize(
    "left_out",
    [frozenset(s) for n in range(4) for s in itertools.combinations(sorted(CONDITIONAL.values()), n)],
    ids=lambda s: "+".join(sorted(s)) or "none",
)
def test_0x4804_conditional_fields_follow_the_detect_type(kind: int, left_out: frozenset[str]) -> None:
    detect = {k: v for k, v in FULL_DETECT.items() if k not in left_out}
    detect["type"] = kind
    findings, _ = _check(0x4804, {**ident(), "detectSrc": detect, "identification": IDENTIFICATION})
    if CONDITIONAL[kind] in left_out:
        (f,) = findings
        assert (f.rule, f.severity) == ("REQUEST-PARTIAL", "warning")
        assert f"detectSrc.{CONDITIONAL[kind]} (a partial set)" in f.message
        assert not any(f"detectSrc.{name}" in f.message for name in left_out - {CONDITIONAL[kind]})
    else:  # the other types' fields may be left out: not even a deviation
        assert findings == [], [str(f) for f in findings]


# -- the state rules compare only what a partial set carried ----------------------------------

FULL_4801 = payload(0x4801)


def _partial_4801_then_inquire(reply: dict[str, Any]) -> tuple[list[Finding], Any]:
    tr = Trace()
    tr.open()
    tr.request(0x4801, {**ident(), "conveyor": {"userCoord": 7, "checkSpeed": 1}})
    tr.request(0x4802, ident())
    tr.reply(0x4803, reply)
    return tr.run()


def test_partial_set_then_inquiry_holding_the_carried_field_passes() -> None:
    stored = copy.deepcopy(FULL_4801)
    stored["conveyor"]["userCoord"] = 7  # everything else as the controller held it before
    findings, engine = _partial_4801_then_inquire(conveyor_reply(stored))
    assert found(findings) == {("REQUEST-PARTIAL", "0x4801"), ("REQUEST-UNDOCUMENTED-FIELD", "0x4801")}
    counts = engine.coverage.rules["STATE-PARTIAL-SET"]
    assert (counts["checked"], counts["failed"]) == (1, 0)
    assert engine.coverage.rules["STATE-SET-INQUIRE"]["not_checked"] == 1  # the partial set is not its business


def test_partial_set_then_inquiry_differing_in_the_carried_field_is_a_warning() -> None:
    # a controller that ignores sets leaving fields out (a legitimate reading: the spec shows full
    # examples but does not say a partial set is stored) answers with what it held before
    stored = copy.deepcopy(FULL_4801)
    stored["conveyor"]["userCoord"] = 3
    findings, _ = _partial_4801_then_inquire(conveyor_reply(stored))
    assert not [f for f in findings if f.severity == "error"], [str(f) for f in findings]
    (f,) = [f for f in findings if f.rule == "STATE-PARTIAL-SET"]
    assert f.severity == "warning" and f.side == "controller"
    assert "conveyor.userCoord: expected 7, got 3" in f.message
    assert "checkSpeed" not in f.message and "track" not in f.message


def test_partial_set_read_back_as_carried_counts_as_stored() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4801, {**ident(), "conveyor": {"userCoord": 7}})
    stored = copy.deepcopy(FULL_4801)
    stored["conveyor"]["userCoord"] = 7
    tr.request(0x4802, ident())
    tr.reply(0x4803, conveyor_reply(stored))
    tr.request(0x4802, ident())  # nothing in between changes it, yet it is lost
    stored["conveyor"]["userCoord"] = 2
    tr.reply(0x4803, conveyor_reply(stored))
    findings, _ = tr.run()
    (f,) = [f for f in findings if f.severity == "error"]
    assert (f.rule, f.command) == ("STATE-SET-INQUIRE", "0x4801")
    assert "conveyor.userCoord: expected 7, got 2" in f.message


def test_a_copy_of_a_partial_set_not_read_back_is_not_checked() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4801, {**ident(), "conveyor": {"userCoord": 7}})
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    tr.request(0x4802, ident(conveyor=2))
    tr.reply(0x4803, {**conveyor_reply(FULL_4801), "conveyorID": 2})  # the source ignored the partial set
    findings, engine = tr.run()
    assert not [f for f in findings if f.severity == "error"], [str(f) for f in findings]
    assert engine.coverage.rules["STATE-COPY"]["not_checked"] >= 1


def test_partial_range_set_asserts_only_its_fields() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4830, payload(0x4830))
    tr.request(0x4830, {**ident(), "position": {"trackStartXPoint": 99.0}})  # the HMI edits one field
    tr.request(0x4831, ident())
    full = payload(0x4830)
    full["position"]["trackStartXPoint"] = 99.0
    tr.reply(0x4832, position_reply(full))
    findings, engine = tr.run()
    assert found(findings) == {("REQUEST-PARTIAL", "0x4830")}
    assert engine.coverage.rules["STATE-SET-INQUIRE"]["failed"] == 0


def test_partial_identification_set_keeps_the_known_identification_type() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4804, payload(0x4804, identification={**IDENTIFICATION, "type": 1}))
    tr.request(0x4804, {**ident(), "detectSrc": {"type": 1, "DI_capturePos": 2}})  # identification left out
    tr.request(0x481A, ident())
    tr.reply(0x4819)
    findings, engine = tr.run()
    assert found(findings) == {("REQUEST-PARTIAL", "0x4804")}, [str(f) for f in findings]
    assert engine.coverage.rules["WF-SENSOR-IDENT"]["checked"] == 1


def test_certify_model_asserts_only_what_a_partial_set_carried() -> None:
    model = ControllerModel(load_plan(PROFILE).model, 1, (1,))
    model.apply(Exchange(0x4801, {**ident(), "conveyor": {"userCoord": 7}}, frames=(0,)))
    stored = conveyor_reply(FULL_4801)
    assert (
        model.apply(
            Exchange(0x4802, ident(), 0x4803, {**stored, "conveyor": {**stored["conveyor"], "userCoord": 7}}, (1, 2))
        )
        == []
    )
    model.apply(Exchange(0x4801, {**ident(), "conveyor": {"userCoord": 7}}, frames=(3,)))
    (m,) = model.apply(Exchange(0x4802, ident(), 0x4803, stored, (4, 5)))
    assert m.rule == "MODEL-SET-INQUIRE" and "conveyor.userCoord: expected 7, got 4" in m.message


def test_request_with_only_deviations_may_be_answered_or_ignored() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4802, {**ident(), "source": "hmi"})
    tr.reply(0x4803, conveyor_reply(FULL_4801))
    findings, engine = tr.run()
    assert found(findings) == {("REQUEST-UNDOCUMENTED-FIELD", "0x4802")}
    assert engine.coverage.rules["PAIR-REPLY"]["checked"] == 1
    # never answered: the reaction to an undocumented field is the controller's choice
    tr.request(0x4802, {**ident(), "source": "hmi"})
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    tr.reply(0x7267, {"time": 1})
    assert ("PAIR-REPLY", "0x4802") not in found(tr.check())
    # a valid request of the same command is still owed its reply
    tr.request(0x4802, ident())
    tr.wait(3)
    tr.request(0x7266, {"time": 2})
    tr.reply(0x7267, {"time": 2})
    assert ("PAIR-REPLY", "0x4802") in found(tr.check())
