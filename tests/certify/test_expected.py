"""The expected-state model (pure): exchanges in, mismatches out, as behavior.md documents."""

from __future__ import annotations

import ast
import copy
import itertools
from pathlib import Path
from typing import Any

import pytest

from proto_probe.certify.expected import ControllerModel, Exchange, Mismatch
from proto_probe.certify.plan import load_plan
from proto_probe.protocol.catalog import load_profile
from proto_probe.protocol.numeric import Difference, differences

PROFILE = load_profile()
PLAN = load_plan(PROFILE).model
EXAMPLES = {m.command: m.schema.get("examples", [{}])[0] for m in PROFILE}
ROBOT = 1


class Session:
    """Feeds a model exchanges numbered like a recording's frames."""

    def __init__(self, conveyors: tuple[int, ...] = (8, 9)) -> None:
        self.model = ControllerModel(PLAN, ROBOT, conveyors)
        self.seq = itertools.count()
        self.found: list[Mismatch] = []

    def send(
        self, command: int, on: int = 8, reply_command: int | None = None, reply: Any = None, **fields: Any
    ) -> list[Mismatch]:
        payload = {"robot": ROBOT, "conveyorID": on, **fields}
        frames = (next(self.seq),) if reply_command is None else (next(self.seq), next(self.seq))
        out = self.model.apply(Exchange(command, payload, reply_command, reply, frames))
        self.found += out
        return out

    def set(self, command: int, on: int = 8, **over: Any) -> dict[str, Any]:
        payload = {**copy.deepcopy(EXAMPLES[command]), **over}
        payload.pop("robot", None)
        payload.pop("conveyorID", None)
        self.send(command, on, **payload)
        return payload

    def reset(self, on: int = 8) -> None:
        for command in (0x4836, 0x4815, 0x4821):
            self.send(command, on)


def reply_of(command: int, on: int = 8, **over: Any) -> dict[str, Any]:
    reply: dict[str, Any] = copy.deepcopy(EXAMPLES[command])
    reply.update(robot=ROBOT, conveyorID=on)
    reply.update(over)
    return reply


def test_set_then_inquire_returns_what_was_set() -> None:
    s = Session()
    sent = s.set(0x483A)
    assert (
        s.send(
            0x483B,
            reply_command=0x483C,
            reply=reply_of(
                0x483C, pos=[*sent["pos"], None], delayDetectTime=sent["delayDetectTime"], isWait=sent["isWait"]
            ),
        )
        == []
    )
    s.set(0x483A, delayDetectTime=2.5)
    [m] = s.send(
        0x483B,
        reply_command=0x483C,
        reply=reply_of(0x483C, pos=sent["pos"], delayDetectTime=0.5, isWait=sent["isWait"]),
    )
    assert (m.rule, m.command) == ("MODEL-SET-INQUIRE", 0x483A)
    assert "delayDetectTime: expected 2.5, got 0.5" in m.message and "set by 0x483A" in m.message
    assert m.frames == (3, 4, 5)  # the set, then the inquiry and its reply


def test_live_fields_are_masked_and_numbers_compared_with_tolerance() -> None:
    s = Session()
    sent = s.set(0x4801)
    reply = reply_of(
        0x4803,
        compensation={"encoderVal": 66.0000000001, "time": 10},
        conveyor={**sent["conveyor"], "encoderValue": 72361},
        track=sent["track"],
    )
    assert s.send(0x4802, reply_command=0x4803, reply=reply) == []
    reply["conveyor"] = {**reply["conveyor"], "encoderValue": 99, "speed": 3.5}
    assert s.send(0x4802, reply_command=0x4803, reply=reply) == []
    reply["conveyor"] = {**reply["conveyor"], "encoderResolution": 44.4}
    [m] = s.send(0x4802, reply_command=0x4803, reply=reply)
    assert m.rule == "MODEL-STABLE" and m.command == 0x4803 and "conveyor.encoderResolution" in m.message


def test_wrong_types_and_missing_fields_are_left_to_the_schema_rules() -> None:
    s = Session()
    sent = s.set(0x4801)
    conveyor = {k: v for k, v in sent["conveyor"].items() if k != "userCoord"}
    conveyor["speed"] = "9.0"
    reply = reply_of(0x4803, compensation=sent["compensation"], conveyor=conveyor, track=sent["track"])
    assert s.send(0x4802, reply_command=0x4803, reply=reply) == []


def test_copy_makes_the_destination_equal_the_source() -> None:
    s = Session()
    sent = s.set(0x483A, on=8, delayDetectTime=4.0)
    s.send(0x4835, srcConveyorID=8, dstConveyorID=9)
    good = reply_of(0x483C, 9, **{k: sent[k] for k in ("delayDetectTime", "isWait", "pos")})
    assert s.send(0x483B, 9, 0x483C, good) == []
    s.set(0x483A, on=8, delayDetectTime=5.0)
    s.send(0x4835, srcConveyorID=8, dstConveyorID=9)
    [m] = s.send(0x483B, 9, 0x483C, good)
    assert (m.rule, m.command) == ("MODEL-COPY", 0x4835)
    assert "copied from conveyor 8" in m.message and "expected 5.0, got 4.0" in m.message


def test_copy_of_an_unknown_source_asserts_nothing() -> None:
    s = Session()
    s.send(0x4835, srcConveyorID=8, dstConveyorID=9)
    assert s.send(0x483B, 9, 0x483C, reply_of(0x483C, 9)) == []


def test_clear_resets_to_the_defaults_seen_after_the_first_clear() -> None:
    s = Session()
    s.reset()
    defaults = reply_of(0x4817, sensorPos=dict.fromkeys("XYZABC", 0.0), sensorPosDeg=dict.fromkeys("XYZABC", 0.0))
    assert s.send(0x4816, reply_command=0x4817, reply=defaults) == []  # learnt
    s.set(0x4823)
    s.reset()
    [m] = s.send(0x4816, reply_command=0x4817, reply=reply_of(0x4817))  # still the set values
    assert (m.rule, m.command) == ("MODEL-CLEAR", 0x4836)
    s.reset()
    assert s.send(0x4816, reply_command=0x4817, reply=defaults) == []


def test_calculation_result_is_true_exactly_with_three_points() -> None:
    s = Session()
    s.reset()
    s.send(0x4811, posNum=1)
    s.send(0x4811, posNum=2)
    [m] = s.send(0x4810, reply_command=0x3C02, reply={"result": True})
    assert (m.rule, m.command) == ("MODEL-CALC", 0x4810)
    assert "result true with points [1, 2] recorded, expected false" in m.message
    status = {"O": True, "X": True, "Y": False}
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": False, "status": status}) == []
    [m] = s.send(0x4810, reply_command=0x3C02, reply={"result": False, "status": {"O": True, "X": False, "Y": False}})
    assert "status.X false but point 2 is recorded" in m.message
    s.send(0x4811, posNum=3)
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": True}) == []
    s.send(0x4814, reply_command=0x4813, reply=reply_of(0x4813), posNum=2)
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": True})[0].rule == "MODEL-CALC"
    s.send(0x4836)  # what a clear does to the points is not documented: nothing asserted
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": True}) == []
    s.send(0x4815)  # cancel discards them all
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": True})[0].rule == "MODEL-CALC"


def test_three_points_give_true_when_they_span_a_plane() -> None:
    s = Session()
    s.reset()
    for n in (1, 2, 3):
        s.send(0x4811, posNum=n)
    # not read back: a false result may be a degenerate frame, nothing asserted
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": False}) == []
    for n, (x, y) in zip((1, 2, 3), ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0)), strict=True):
        s.send(0x4812, reply_command=0x4813, reply={"posNum": n, "posX": x, "posY": y, "encodorValue": 0}, posNum=n)
    [m] = s.send(0x4810, reply_command=0x3C02, reply={"result": False})
    assert m.rule == "MODEL-CALC" and "expected true" in m.message
    s.send(0x4811, posNum=3)  # re-recorded where point 2 is: on one line, false is fine
    s.send(0x4812, reply_command=0x4813, reply={"posNum": 3, "posX": 200.0, "posY": 0.0, "encodorValue": 0}, posNum=3)
    assert s.send(0x4810, reply_command=0x3C02, reply={"result": False}) == []


def range_reply(position: dict[str, Any], poses: list[list[float]]) -> dict[str, Any]:
    return reply_of(0x4832, position={**position, "posToMove": poses})


def test_teaching_changes_nothing_until_persisted_then_holds_the_taught_coordinate() -> None:
    s = Session()
    sent = s.set(0x4830)
    poses = [[float(i)] * 6 for i in range(7)]
    assert s.send(0x4831, reply_command=0x4832, reply=range_reply(sent["position"], poses)) == []
    s.send(0x4833, reply_command=0x4834, reply=reply_of(0x4834, type=3, value=12.5), type=3)
    [m] = s.send(0x4831, reply_command=0x4832, reply=range_reply({**sent["position"], "trackRangeYMin": 12.5}, poses))
    assert (m.rule, m.command) == ("MODEL-TEACH", 0x4833)
    s.send(0x4833, reply_command=0x4834, reply=reply_of(0x4834, type=3, value=12.5), type=3)
    s.set(0x4830)
    taught = [p[:] for p in poses]
    taught[2] = [9.0, 12.5, 9.0, 9.0, 9.0, 9.0]
    assert s.send(0x4831, reply_command=0x4832, reply=range_reply(sent["position"], taught)) == []
    s.send(0x4833, reply_command=0x4834, reply=reply_of(0x4834, type=5, value=-3.0), type=5)
    s.set(0x4830)
    [m] = s.send(0x4831, reply_command=0x4832, reply=range_reply(sent["position"], taught))
    assert (m.rule, m.command) == ("MODEL-TEACH", 0x4830)
    assert "position.posToMove[4][2]: expected -3.0, got 4.0" in m.message


def test_records_keyed_by_point_number_are_separate() -> None:
    s = Session()
    s.reset()
    p1 = {"posNum": 1, "posX": 1.0, "posY": 2.0, "encodorValue": 5}
    p2 = {"posNum": 2, "posX": 7.0, "posY": 8.0, "encodorValue": 9}
    assert s.send(0x4812, reply_command=0x4813, reply=p1, posNum=1) == []
    assert s.send(0x4812, reply_command=0x4813, reply=p2, posNum=2) == []
    assert s.send(0x4812, reply_command=0x4813, reply=p1, posNum=1) == []
    s.send(0x4811, posNum=1)  # re-recorded: learnt again
    assert s.send(0x4812, reply_command=0x4813, reply=p2 | {"posNum": 1}, posNum=1) == []
    assert s.send(0x4812, reply_command=0x4813, reply=p2, posNum=2) == []
    [m] = s.send(0x4812, reply_command=0x4813, reply=p2 | {"posX": 0.5}, posNum=2)
    assert (m.rule, m.command) == ("MODEL-STABLE", 0x4813) and "posX: expected 7.0, got 0.5" in m.message


def test_a_calibrate_reply_is_what_the_next_inquiry_returns() -> None:
    s = Session()
    record = reply_of(0x4819)
    s.send(0x481A, reply_command=0x4819, reply=record)
    assert s.send(0x4818, reply_command=0x4819, reply=record) == []
    changed = copy.deepcopy(record)
    changed["sensorCalibration"]["calib_X"] += 1
    assert s.send(0x4818, reply_command=0x4819, reply=changed)[0].rule == "MODEL-STABLE"
    s.send(0x4821)  # cancel: forgotten
    assert s.send(0x4818, reply_command=0x4819, reply=record) == []


def test_other_robots_conveyors_and_unanswered_inquiries_are_ignored() -> None:
    s = Session(conveyors=(8,))
    s.set(0x483A)
    assert s.model.apply(Exchange(0x483B, {"robot": 2, "conveyorID": 8}, 0x483C, reply_of(0x483C), (1, 2))) == []
    assert s.send(0x483B, 3, 0x483C, reply_of(0x483C, 3)) == []
    assert s.send(0x483B) == []
    assert s.send(0x483B, reply_command=0x4803, reply={}) == []


def test_identification_type_follows_sets_and_copies() -> None:
    s = Session()
    path = ("identification", "type")
    assert s.model.value_of(8, "identification", path) is None
    s.set(0x4804, identification={"communication": 0, "sensorTrg": 1, "type": 1})
    assert s.model.value_of(8, "identification", path) == 1
    s.send(0x4835, srcConveyorID=8, dstConveyorID=9)
    assert s.model.value_of(9, "identification", path) == 1


@pytest.mark.parametrize(
    ("expected", "actual", "diffs"),
    [
        ({"a": 1}, {"a": 1.0, "b": 2}, []),
        ({"a": [1, 2]}, {"a": [1, 2, None]}, []),
        ({"a": [1, 2]}, {"a": [1, 3]}, [(("a", 1), 2, 3)]),
        ({"p": {2: {1: 5.0}}}, {"p": [[0], [0], [0, 5.0000001, 0]]}, []),
        ({"p": {2: {1: 5.0}}}, {"p": [[0], [0], [0, 6, 0]]}, [(("p", 2, 1), 5.0, 6)]),
        ({"a": True}, {"a": 1}, []),
        ({"a": "x"}, {"a": "y"}, [(("a",), "x", "y")]),
        ({"a": 1e9}, {"a": 1e9 + 100}, []),
        ({"a": 1e9}, {"a": 1e9 + 10000}, [(("a",), 1e9, 1e9 + 10000)]),
    ],
)
def test_differences(expected: Any, actual: Any, diffs: list[Any]) -> None:
    assert differences(expected, actual, PLAN.tolerance) == [Difference(*d) for d in diffs]


def test_the_model_is_written_from_the_spec_not_from_the_sim() -> None:
    tree = ast.parse((Path(__file__).resolve().parents[2] / "src/proto_probe/certify/expected.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not any(m and ("sim" in m or "socket" in m or "hypothesis" in m) for m in imported), imported
