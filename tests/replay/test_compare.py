"""The replay's pure core: the comparison policy (what is and is not a difference), the plan's masks
and re-addressing, fixed / still failing / new."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

import pytest

from proto_probe.check.findings import Finding
from proto_probe.protocol.catalog import load_profile
from proto_probe.protocol.numeric import Tolerance, read_path
from proto_probe.replay.compare import classify, compare_step, diff
from proto_probe.replay.data import load_replay_data
from proto_probe.replay.plan import PlanOptions, Seen, build_plan, parse_map
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import FrameDecoder, encode

PROFILE = load_profile()
DATA = load_replay_data(PROFILE)
TOL = DATA.tolerance


@pytest.mark.parametrize(
    ("recorded", "now"),
    [
        ({"a": 8, "b": [1, 2]}, {"b": [1.0, 2.0], "a": 8.0}),  # number spelling, key order
        ({"x": 0.1 + 0.2}, {"x": 0.3}),  # within the stored numbers' tolerance
        ({"deg": math.degrees(2.0)}, {"deg": 2.0 * 180.0 / math.pi}),  # the other degree formula
        ({"s": "GB018", "t": True, "n": None}, {"s": "GB018", "t": True, "n": None}),
    ],
)
def test_what_the_spec_makes_meaningless_is_no_difference(recorded: object, now: object) -> None:
    assert diff(recorded, now, TOL) == []


def test_differences_have_paths_and_say_what_changed() -> None:
    recorded = {"conveyor": {"userCoord": 4, "speed": 9.0}, "pos": [1.0, 2.0], "ok": True, "gone": 1}
    now = {"conveyor": {"userCoord": 1, "speed": "9"}, "pos": [1.0, 2.5], "ok": 1, "new": 2}
    text = sorted(str(c) for c in diff(recorded, now, TOL))
    assert text == [
        'conveyor.speed: recorded 9.0, now "9"',
        "conveyor.userCoord: recorded 4, now 1",
        "gone: recorded 1, now missing",
        "new: not recorded, now 2",
        "ok: recorded true, now 1",  # a bool is never a number
        "pos[1]: recorded 2.0, now 2.5",
    ]
    assert [c.kind for c in diff(recorded, now, TOL) if str(c).startswith("new")] == ["added"]


def test_integral_numbers_compare_exactly() -> None:
    # a relative tolerance would take a heartbeat time 1 s off for the same number
    assert diff({"time": 1797510475927}, {"time": 1797510476927}, Tolerance(1e-6, 1e-6))


def test_masked_fields_keep_their_type_and_ignored_ones_vanish() -> None:
    masks = [read_path("conveyor.encoderValue")]
    assert diff({"conveyor": {"encoderValue": 1.0}}, {"conveyor": {"encoderValue": 77.0}}, TOL, masks) == []
    [change] = diff({"conveyor": {"encoderValue": 1.0}}, {"conveyor": {"encoderValue": "77"}}, TOL, masks)
    assert change.kind == "type"
    ignored = [read_path("conveyor.userCoord")]
    assert diff({"conveyor": {"userCoord": 4}}, {"conveyor": {}}, TOL, (), ignored) == []


def test_dotted_paths_and_maps() -> None:
    assert read_path("position.posToMove[2][1]") == ("position", "posToMove", 2, 1)
    assert parse_map(["3=8", " 4 = 9"], "conveyor") == {3: 8, 4: 9}
    for bad in (["3"], ["a=b"], ["3=8", "3=9"]):
        with pytest.raises(ValueError, match="--map-conveyor"):
            parse_map(bad, "conveyor")


def test_live_masks_come_from_replay_yaml_and_rules_yaml() -> None:
    assert ("conveyor", "encoderValue") in DATA.live[0x4808]
    assert ("position", "posToMove") in DATA.live[0x4832]  # rules.yaml's parameter group mask
    assert DATA.rule("REPLAY-DIFF").side == "controller"


def session(*frames: tuple[Direction, int, Mapping[str, object]]) -> list[Record]:
    records = [Record(0, 1.0, 1, None, ConnEvent("open"))]
    for i, (d, command, payload) in enumerate(frames):
        item = FrameDecoder().feed(encode(command, json.dumps(payload).encode()))[0]
        records.append(Record(len(records), 1.0 + i * 0.01, 1, d, item))
    return records


C, S = Direction.C2S, Direction.S2C
IDS = {"robot": 1, "conveyorID": 3}


def test_the_plan_pairs_readdresses_and_masks_derived_fields() -> None:
    records = session(
        (C, 0x4816, IDS),
        (S, 0x4817, {**IDS, "sensorPos": {"X": 1.0}}),
        (C, 0x4822, IDS),
        (C, 0x4816, IDS),
        (S, 0x4817, {**IDS, "sensorPos": {"X": 2.0}}),
        (C, 0x4837, {**IDS, "type": 1}),
    )
    [conn] = build_plan(records, DATA, PlanOptions(map_conveyor={3: 8}))
    first, calc, second, move = conn.steps
    assert json.loads(first.data[6:-4]) == {"robot": 1, "conveyorID": 8}
    assert first.recorded.payload["conveyorID"] == 8 and first.recorded.command == 0x4817
    assert ("sensorPos",) not in first.masked and ("sensorPos",) in second.masked  # computed by 0x4822
    assert calc.expects == () and calc.recorded.kind == "none"
    assert move.skipped is not None and "allow-motion" in move.skipped
    now = Seen("reply", 0x4817, {"conveyorID": 8, "robot": 1, "sensorPos": {"X": 5.0}})
    assert compare_step(second, now, (), TOL) == []
    assert [d.message for d in compare_step(first, now, (), TOL)] == [
        "0x4817 to 0x4816: sensorPos.X: recorded 1.0, now 5.0"
    ]
    assert "no reply" in compare_step(first, Seen("none"), (), TOL)[0].message


def f(rule: str, command: str) -> Finding:
    return Finding(rule, "error", command, "m", side="controller")


def test_fixed_still_failing_and_new() -> None:
    changes = classify([f("A", "0x1"), f("B", "0x2")], [f("B", "0x2"), f("C", "0x3")])
    assert [x.rule for x in changes.fixed] == ["A"]
    assert [x.rule for x in changes.still] == ["B"]
    assert [x.rule for x in changes.new] == ["C"]


def test_missing_extra_reworded_and_corrupt_replies_are_differences() -> None:
    records = session((C, 0x4805, IDS), (S, 0x4806, {**IDS, "x": 1}), (C, 0x4801, IDS))
    [conn] = build_plan(records, DATA, PlanOptions())
    asked, told = conn.steps
    assert "answered by 0x4803, recorded 0x4806" in compare_step(asked, Seen("reply", 0x4803, {}), (), TOL)[0].message
    assert "now reply 0x4806 with a bad CRC" in compare_step(asked, Seen("corrupt", 0x4806), (), TOL)[0].message
    # a set the spec documents no reply to: a reply now is a difference, as is an unsolicited one
    assert "no reply recorded, now reply 0x4803" in compare_step(told, Seen("reply", 0x4803, {}), (), TOL)[0].message
    [extra] = compare_step(told, Seen("none"), [Seen("reply", 0x4808, {})], TOL)
    assert "1 unsolicited 0x4808 not recorded" in extra.message
    # the recording ended before the reply was due: nothing to compare
    assert compare_step(asked, Seen("unknown"), (), TOL) == []
