"""The certifier's pure parts: the safety gate, the plan's data, the findings roll-up."""

from __future__ import annotations

import json

import pytest

from proto_probe.certify.gate import Gate, UnsafeRequest
from proto_probe.certify.plan import Ids, build_request, load_plan
from proto_probe.certify.results import FindingLog
from proto_probe.check.findings import Finding, Severity
from proto_probe.protocol.catalog import load_profile
from proto_probe.wire.frame import encode

PROFILE = load_profile()
PLAN = load_plan(PROFILE)
GATE = Gate.for_profile(PROFILE, 1, [8, 9], allow_motion=False, read_only=PLAN.robustness.read_only)


def body(value: object) -> bytes:
    return json.dumps(value).encode()


@pytest.mark.parametrize(
    ("command", "payload", "needle"),
    [
        (0x4836, {"robot": 1, "conveyorID": 3}, "conveyorID 3"),
        (0x4836, {"robot": 2, "conveyorID": 8}, "robot 2"),
        (0x4836, {"robot": True, "conveyorID": 8}, "robot True"),
        (0x4836, {"robot": 1, "conveyorID": 8.0}, "conveyorID 8.0"),
        (0x4836, {"robot": 1}, "without conveyorID"),
        (0x4835, {"robot": 1, "srcConveyorID": 8, "dstConveyorID": 1}, "dstConveyorID 1"),
        (0x4837, {"robot": 1, "conveyorID": 8, "type": 1}, "moves the robot"),
        (0x483F, {"robot": 1, "conveyorID": 8}, "moves the robot"),
        (0x48FF, {"robot": 1}, "without conveyorID"),
    ],
)
def test_the_gate_refuses(command: int, payload: dict[str, object], needle: str) -> None:
    with pytest.raises(UnsafeRequest, match=needle):
        GATE.check(command, body(payload))


def test_the_gate_lets_through_what_is_allowed() -> None:
    GATE.check(0x4836, body({"robot": 1, "conveyorID": 9}))
    GATE.check(0x4835, body({"robot": 1, "srcConveyorID": 9, "dstConveyorID": 8}))
    GATE.check(0x7266, body({"time": 1}))
    GATE.check(0x4812, b'{"robot":1,"conveyorID":8,"posNum":2')  # broken JSON, read-only, our ids
    GATE.check(0x4812, b"")
    Gate.for_profile(PROFILE, 1, [8], allow_motion=True).check(0x4837, body({"robot": 1, "conveyorID": 8, "type": 1}))


def test_malformed_payloads_only_for_read_only_inquiries_and_only_with_our_ids() -> None:
    with pytest.raises(UnsafeRequest, match="only read-only inquiries"):
        GATE.check(0x4836, b'{"robot":1,"conveyorID":8')
    with pytest.raises(UnsafeRequest, match="spells conveyorID 3"):
        GATE.check(0x4812, b"{robot:1,conveyorID:3,posNum:2}")


def test_raw_bytes_are_judged_by_every_header_they_hold() -> None:
    GATE.check_bytes(bytes(range(1, 0x4E)))
    good = encode(0x4812, body({"robot": 1, "conveyorID": 8, "posNum": 1}))
    GATE.check_bytes(good[:-1] + b"\x00")  # bad CRC, our ids
    bad = encode(0x4836, body({"robot": 1, "conveyorID": 2}))
    with pytest.raises(UnsafeRequest, match="conveyorID 2"):
        GATE.check_bytes(b"\x01\x02" + bad[:-1] + b"\x00")  # a bad CRC does not make it safe
    with pytest.raises(UnsafeRequest, match="sync byte"):
        GATE.check_garbage(b"\x01N\x02")


def test_every_scenario_step_is_a_valid_request_of_the_allowed_ids() -> None:
    ids = Ids(1, (8, 9), 3.0)
    for scenario in PLAN.scenarios:
        for step in scenario.steps:
            if step.command is None:
                continue
            request = build_request(step, ids, PROFILE)
            assert request is not None, (scenario.id, step)
            spec = PROFILE.messages[request.command]
            assert spec.validate(request.payload) == [], (scenario.id, request)
            if not spec.moves_robot:
                GATE.check(request.command, body(request.payload))
    one = Ids(1, (8,), 3.0)
    copy_step = next(s for s in PLAN.scenarios[0].steps if s.command == 0x4835)
    assert build_request(copy_step, one, PROFILE) is None  # needs a second conveyor: skipped


def test_the_sweep_sends_every_request_of_the_catalog() -> None:
    sweep = next(s for s in PLAN.scenarios if s.id == "sweep")
    sent = {s.command for s in sweep.steps}
    assert sent == {m.command for m in PROFILE if m.kind == "request"}


def test_every_rule_of_the_plan_is_declared_with_its_section() -> None:
    for rule in PLAN.rules.values():
        assert rule.id.split("-")[0] in ("MODEL", "ROBUST", "SCENARIO") and rule.section and rule.description
    assert {r.id for r in PLAN.rules.values() if r.id.startswith("ROBUST-")} and all(
        r.severity == "warning" for r in PLAN.rules.values() if r.id.startswith("ROBUST-")
    )


def finding(
    rule: str, command: str | None, message: str, frames: tuple[int, ...], severity: Severity = "error"
) -> Finding:
    return Finding(rule, severity, command, message, frames, side="controller")


def test_the_roll_up_merges_repeats_and_folds_ours_into_the_shared_finding() -> None:
    log = FindingLog(PLAN.rules)
    log.add([finding("STATE-COPY", "0x4835", "0x4803 for robot 1 conveyor 9 does not return 5.0", (10, 11))], "engine")
    log.add([finding("STATE-COPY", "0x4835", "0x4803 for robot 1 conveyor 9 does not return 7.0", (20, 21))], "engine")
    log.add([finding("MODEL-COPY", "0x4835", "0x4803 differs from copied: a: expected 1, got 2", (9, 11))], "certify")
    log.add([finding("MODEL-CLEAR", "0x4836", "0x4806 differs from the defaults: x", (30,))], "certify")
    log.add([finding("STATE-CLEAR", "0x4836", "0x4806 still returns the values", (30,), "warning")], "engine")
    log.add([finding("REQUEST-SCHEMA", "0x4812", "client sent a broken 0x4812", (40,))], "engine")
    log.add([finding("CONN-CLOSED-ON-MALFORMED", "0x4812", "closed after it", (40, 41), "warning")], "engine")
    log.add([finding("ROBUST-DISCONNECT", "0x4812", "closed", (40, 41), "warning")], "certify")
    shown, aside = log.roll_up(frozenset({40}), frozenset({"CONN-CLOSED-ON-MALFORMED"}))
    by_rule = {f.rule: f for f in shown}
    assert set(by_rule) == {"STATE-COPY", "MODEL-CLEAR", "STATE-CLEAR", "CONN-CLOSED-ON-MALFORMED"}
    assert by_rule["STATE-COPY"].frames == (9, 10, 11, 20, 21) and "(seen 2 times)" in by_rule["STATE-COPY"].message
    assert by_rule["MODEL-CLEAR"].severity == "error"  # not folded into a warning: that would hide an error
    assert by_rule["CONN-CLOSED-ON-MALFORMED"].frames == (40, 41)
    assert [f.rule for f in aside] == ["REQUEST-SCHEMA"]  # about our own broken frame
