"""The sim's pure behaviour (sim/state.py): injected time and poses, no sockets.

Every reply any test here receives is validated against its catalog schema (`ask`)."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from proto_probe.protocol.catalog import hexword, load_profile
from proto_probe.sim.belt import Belt
from proto_probe.sim.calibration import rotation, three_point_frame, to_frame
from proto_probe.sim.faults import FAULTS, FaultSet
from proto_probe.sim.poses import DEFAULT_JOG, JogScript, parse_scenario
from proto_probe.sim.reply import Reply, json_text
from proto_probe.sim.state import Controller
from proto_probe.sim.variation import Variation
from proto_probe.sim.wire import ResyncDecoder
from proto_probe.wire.frame import Frame, GarbageSkipped, encode

PROFILE = load_profile()
R1C1 = {"robot": 1, "conveyorID": 1}


def valid(reply: Reply) -> Reply:
    spec = PROFILE.get(reply.command)
    assert spec is not None and spec.kind == "reply", hexword(reply.command)
    issues = spec.validate(reply.payload)
    assert not issues, f"{hexword(reply.command)}: {issues}"
    return reply


def ask(ctl: Controller, command: int, payload: Any, now: float = 0.0) -> list[Reply]:
    outcome = ctl.receive(command, payload, now)
    assert outcome.ignored is None, outcome.ignored
    return [valid(r) for r in outcome.replies]


def one(ctl: Controller, command: int, payload: Any, now: float = 0.0) -> dict[str, Any]:
    replies = ask(ctl, command, payload, now)
    assert len(replies) == 1, replies
    return replies[0].payload


def conveyor_param(**conveyor: Any) -> dict[str, Any]:
    base: dict[str, Any] = copy.deepcopy(PROFILE.messages[0x4801].schema["examples"][0])
    base["conveyor"].update(conveyor)
    return base


INQUIRIES = (0x4802, 0x4805, 0x480E, 0x4816, 0x4818, 0x481C, 0x4831, 0x483B)


def snapshot(ctl: Controller, robot: int = 1, conveyor: int = 1, now: float = 0.0) -> dict[str, Any]:
    """What every inquiry of one conveyor returns (the live encoder count included)."""
    out = {hexword(c): one(ctl, c, {"robot": robot, "conveyorID": conveyor}, now) for c in INQUIRIES}
    for n in (1, 2, 3):
        out[f"0x4812/{n}"] = one(ctl, 0x4812, {"robot": robot, "conveyorID": conveyor, "posNum": n}, now)
    return out


# -- every request of the profile, answered as the catalog says -----------------------------

REQUESTS = [m for m in PROFILE if m.kind == "request"]


@pytest.mark.parametrize("spec", REQUESTS, ids=lambda m: m.hex)
def test_every_request_example_is_answered_as_the_catalog_says(spec: Any) -> None:
    ctl = Controller()
    example = spec.schema["examples"][0]
    replies = ask(ctl, spec.command, example)
    assert tuple(r.command for r in replies) == spec.replies_for(example)


def test_identity_is_echoed_except_where_documented_absent() -> None:
    ctl = Controller()
    for spec in REQUESTS:
        example = {**spec.schema["examples"][0]}
        if "conveyorID" in example:
            example.update(robot=3, conveyorID=7)
        for reply in ask(ctl, spec.command, example):
            if reply.command in (0x4813, 0x4819, 0x3C02, 0x7267):
                assert "robot" not in reply.payload and "conveyorID" not in reply.payload
            else:
                assert (reply.payload["robot"], reply.payload["conveyorID"]) == (3, 7), hexword(reply.command)


# -- set then inquire -----------------------------------------------------------------------


def test_conveyor_parameters_round_trip_with_live_encoder() -> None:
    ctl = Controller()
    param = conveyor_param(speed=0.0)
    ask(ctl, 0x4801, param)
    got = one(ctl, 0x4802, R1C1)
    assert got["compensation"] == param["compensation"] and got["track"] == param["track"]
    assert {k: v for k, v in got["conveyor"].items() if k != "encoderValue"} == param["conveyor"]
    assert got["conveyor"]["encoderValue"] == 0.0
    assert json_text(got).count('"encoderValue":0.0') == 1  # a double, like the controller


def test_identification_parameters_round_trip() -> None:
    ctl = Controller()
    param = PROFILE.messages[0x4804].schema["examples"][0]
    ask(ctl, 0x4804, param)
    assert one(ctl, 0x4805, R1C1) == param


def test_sensor_position_set_by_hand_round_trips_with_degrees() -> None:
    ctl = Controller()
    ask(ctl, 0x4823, PROFILE.messages[0x4823].schema["examples"][0])
    got = one(ctl, 0x4816, R1C1)
    assert got["sensorPos"] == {"X": 300.0, "Y": 500.0, "Z": 0.0, "A": 2.0, "B": 3.0, "C": 1.0}
    assert got["sensorPosDeg"]["A"] == math.degrees(2.0) and got["sensorPosDeg"]["X"] == 300.0


def test_wait_point_round_trips_with_7th_entry() -> None:
    ctl = Controller()
    param = PROFILE.messages[0x483A].schema["examples"][0]
    ask(ctl, 0x483A, param)
    got = one(ctl, 0x483B, R1C1)
    assert got["pos"] == [*param["pos"], None]
    assert got["posDeg"][:3] == param["pos"][:3] and got["posDeg"][6] == 0.0
    assert got["posDeg"][3:6] == [math.degrees(v) for v in param["pos"][3:6]]
    assert (got["delayDetectTime"], got["isWait"]) == (0.5, False)


def test_state_is_per_robot_and_conveyor() -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(userCoord=7))
    assert one(ctl, 0x4802, R1C1)["conveyor"]["userCoord"] == 7
    assert one(ctl, 0x4802, {"robot": 1, "conveyorID": 2})["conveyor"]["userCoord"] == 1
    assert one(ctl, 0x4802, {"robot": 2, "conveyorID": 1})["conveyor"]["userCoord"] == 1


# -- the belt -------------------------------------------------------------------------------


def test_encoder_counts_speed_times_resolution() -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(speed=9.0, encoderResolution=44.33), now=100.0)
    assert one(ctl, 0x4807, R1C1, now=100.0)["conveyor"] == {"encoderValue": 0.0, "speed": 9.0}
    assert one(ctl, 0x4807, R1C1, now=110.0)["conveyor"]["encoderValue"] == math.floor(9.0 * 44.33 * 10)
    assert one(ctl, 0x4802, R1C1, now=110.0)["conveyor"]["encoderValue"] == math.floor(9.0 * 44.33 * 10)


def test_encoder_direction_and_constant_speed_mode() -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(speed=2.0, encoderResolution=10.0, encoderDirection=-1, posRecordMode=1))
    assert one(ctl, 0x4807, R1C1, now=3.0)["conveyor"]["encoderValue"] == -60.0


def test_encoder_wraps_between_min_and_max() -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(speed=10.0, encoderResolution=1.0, minEncoderVal=-5.0, maxEncoderVal=94.0))
    # 100 counts per wrap (-5..94): 10 counts/s, so 12.5 s -> 125 counts -> 25 after one wrap
    assert one(ctl, 0x4807, R1C1, now=12.5)["conveyor"]["encoderValue"] == 25.0
    assert Belt(0.0, 0.0, 10.0, -5, 94).reading(12.5).circles == 1


def test_changing_parameters_continues_the_count() -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(speed=1.0, encoderResolution=10.0), now=0.0)
    ask(ctl, 0x4801, conveyor_param(speed=0.0, encoderResolution=10.0), now=5.0)
    assert one(ctl, 0x4807, R1C1, now=50.0)["conveyor"]["encoderValue"] == 50.0


FINITE = st.floats(allow_nan=False, allow_infinity=False)


@given(FINITE, FINITE, FINITE, FINITE, st.floats(min_value=-1e12, max_value=1e12))
def test_any_belt_parameters_give_a_schema_valid_count(
    speed: float, resolution: float, lo: float, hi: float, t: float
) -> None:
    ctl = Controller()
    ask(ctl, 0x4801, conveyor_param(speed=speed, encoderResolution=resolution, minEncoderVal=lo, maxEncoderVal=hi))
    one(ctl, 0x4807, R1C1, now=t)
    one(ctl, 0x4802, R1C1, now=t)


# -- user-frame calibration -----------------------------------------------------------------

P1, P2, P3 = (500.0, -100.0, 20.0), (673.2, 0.0, 20.0), (400.0, 80.0, 30.0)


def jog(*points: tuple[float, float, float]) -> JogScript:
    return JogScript.of([[*p, math.pi, 0.0, 0.0] for p in points])


def test_three_points_give_the_frame_origin_x_towards_2_y_towards_3() -> None:
    ctl = Controller(jog=jog(P1, P2, P3))
    for n in (1, 2, 3):
        assert ask(ctl, 0x4811, {**R1C1, "posNum": n}) == []
    assert one(ctl, 0x4810, R1C1) == {"result": True, "status": {"O": True, "X": True, "Y": True}}
    got = one(ctl, 0x480E, R1C1)
    frame = got["userFrame"]
    assert frame[:3] == list(P1)
    assert got["userFrameDeg"] == [*frame[:3], *(math.degrees(v) for v in frame[3:])]
    # point 2 lies on the frame's +x axis, point 3 in its xy plane with y > 0
    x2 = to_frame(frame, P2)
    assert x2[0] > 0 and abs(x2[1]) < 1e-9 and abs(x2[2]) < 1e-9
    x3 = to_frame(frame, P3)
    assert x3[1] > 0 and abs(x3[2]) < 1e-9
    assert one(ctl, 0x4812, {**R1C1, "posNum": 2})["posX"] == P2[0]


@pytest.mark.parametrize("recorded", [(), (1,), (1, 2), (2, 3), (1, 3)])
def test_fewer_than_three_points_fail_and_keep_the_frame(recorded: tuple[int, ...]) -> None:
    ctl = Controller(jog=jog(P1, P2, P3))
    before = one(ctl, 0x480E, R1C1)
    for n in recorded:
        ask(ctl, 0x4811, {**R1C1, "posNum": n})
    got = one(ctl, 0x4810, R1C1)
    assert got == {"result": False, "status": {"O": 1 in recorded, "X": 2 in recorded, "Y": 3 in recorded}}
    assert one(ctl, 0x480E, R1C1) == before


def test_collinear_points_fail() -> None:
    ctl = Controller(jog=jog((0.0, 0.0, 0.0), (100.0, 0.0, 0.0), (250.0, 0.0, 0.0)))
    for n in (1, 2, 3):
        ask(ctl, 0x4811, {**R1C1, "posNum": n})
    assert one(ctl, 0x4810, R1C1)["result"] is False
    assert one(ctl, 0x480E, R1C1)["userFrame"] == [0.0] * 6


def test_clear_and_cancel_points() -> None:
    ctl = Controller(jog=jog(P1, P2, P3))
    for n in (1, 2, 3):
        ask(ctl, 0x4811, {**R1C1, "posNum": n})
    assert one(ctl, 0x4814, {**R1C1, "posNum": 2}) == {"posNum": 2, "posX": 0.0, "posY": 0.0, "encodorValue": 0.0}
    assert one(ctl, 0x4810, R1C1)["status"] == {"O": True, "X": False, "Y": True}
    ask(ctl, 0x4815, R1C1)
    assert one(ctl, 0x4810, R1C1)["status"] == {"O": False, "X": False, "Y": False}


def test_point_records_the_encoder() -> None:
    ctl = Controller(jog=jog(P1))
    ask(ctl, 0x4801, conveyor_param(speed=1.0, encoderResolution=100.0))
    ask(ctl, 0x4811, {**R1C1, "posNum": 1}, now=7.0)
    assert one(ctl, 0x4812, {**R1C1, "posNum": 1}) == {"posNum": 1, "posX": P1[0], "posY": P1[1], "encodorValue": 700.0}


def test_default_jog_makes_any_three_samples_a_real_frame() -> None:
    poses = DEFAULT_JOG.poses
    for i in range(len(poses)):
        for j in range(len(poses)):
            for k in range(len(poses)):
                if len({i, j, k}) == 3:
                    assert three_point_frame(poses[i][:3], poses[j][:3], poses[k][:3]) is not None
    ctl = Controller()
    for n in (1, 2, 3):
        ask(ctl, 0x4811, {**R1C1, "posNum": n})
    assert one(ctl, 0x4810, R1C1)["result"] is True
    frame = one(ctl, 0x480E, R1C1)["userFrame"]
    assert all(abs(v) > 1e-3 for v in frame), frame  # origin off zero, rotated about all 3 axes


@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1), st.tuples(*[st.floats(-1000, 1000)] * 3))
def test_frame_of_rotated_axes_recovers_the_rotation(
    a: float, b: float, c: float, origin: tuple[float, float, float]
) -> None:
    m = rotation(a, b, c)
    ex, ey = (m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1])
    ox, oy, oz = origin
    p2 = (ox + 100 * ex[0], oy + 100 * ex[1], oz + 100 * ex[2])
    p3 = (ox + 30 * ex[0] + 80 * ey[0], oy + 30 * ex[1] + 80 * ey[1], oz + 30 * ex[2] + 80 * ey[2])
    frame = three_point_frame(origin, p2, p3)
    assert frame is not None
    got = rotation(*frame[3:])
    for row_got, row_want in zip(got, m, strict=True):
        for g, w in zip(row_got, row_want, strict=True):
            assert abs(g - w) < 1e-6


# -- sensor calibration ---------------------------------------------------------------------


def test_sensor_calibration_computes_the_position_from_belt_travel() -> None:
    ctl = Controller(jog=jog((0.0, 0.0, 0.0), (650.0, 40.0, 10.0)))
    ask(ctl, 0x4801, conveyor_param(speed=20.0, encoderResolution=5.0))  # 100 counts/s
    ask(
        ctl,
        0x4804,
        {
            **PROFILE.messages[0x4804].schema["examples"][0],
            "identification": {"communication": 0, "sensorTrg": 1, "type": 1},
        },
    )
    first = one(ctl, 0x481A, R1C1, now=2.0)["sensorCalibration"]  # the piece passes the sensor
    assert first["IO_encodorValue"] == 200.0 and first["IO_time"] == 2000
    second = one(ctl, 0x481A, R1C1, now=6.0)["sensorCalibration"]  # the robot touches it 80 mm later
    assert (second["calib_X"], second["calib_Y"], second["calib_encodorValue"]) == (650.0, 40.0, 600.0)
    assert one(ctl, 0x4818, R1C1)["sensorCalibration"] == second
    assert ask(ctl, 0x4822, R1C1) == []
    pos = one(ctl, 0x4816, R1C1)["sensorPos"]
    assert (pos["X"], pos["Y"]) == (650.0 - 80.0, 40.0)


def test_sensor_calculate_without_samples_does_nothing() -> None:
    ctl = Controller()
    before = one(ctl, 0x4816, R1C1)
    outcome = ctl.receive(0x4822, R1C1, 0.0)
    assert outcome.replies == () and outcome.ignored is None and outcome.note is not None
    assert one(ctl, 0x4816, R1C1) == before


def test_grab_pose_and_clears() -> None:
    ctl = Controller(jog=jog((1.0, 2.0, 333.0)))
    got = one(ctl, 0x481E, R1C1)
    assert got["grabGesture"] == {"Z": 333.0, "A": math.pi, "B": 0.0, "C": 0.0}
    assert got["grabGestureDeg"]["A"] == 180.0
    one(ctl, 0x481A, R1C1)
    replies = ask(ctl, 0x4820, {**R1C1, "type": 0})
    assert [r.command for r in replies] == [0x4819]
    assert all(v == 0 for v in replies[0].payload["sensorCalibration"].values())
    assert one(ctl, 0x481C, R1C1)["grabGesture"]["Z"] == 333.0  # type 0 leaves the grab pose
    replies = ask(ctl, 0x4820, {**R1C1, "type": 1})
    assert [r.command for r in replies] == [0x481D] and replies[0].payload["grabGesture"]["Z"] == 0.0


def test_sensor_cancel_discards_the_samples() -> None:
    ctl = Controller()
    one(ctl, 0x481A, R1C1, now=1.0)
    ask(ctl, 0x4821, R1C1)
    assert one(ctl, 0x4818, R1C1)["sensorCalibration"]["IO_time"] == 0


# -- tracking range -------------------------------------------------------------------------

TEACH = [
    (460.0, 0.0, 637.0),
    (673.4, 0.0, 637.0),
    (673.4, -18.1, 637.0),
    (673.4, 52.9, 637.0),
    (673.4, 52.9, 624.8),
    (460.0, 0.0, 653.7),
    (504.2, 0.0, 637.0),
]


def test_teach_limits_persist_only_with_position_set() -> None:
    ctl = Controller(jog=jog(*TEACH))
    empty = one(ctl, 0x4831, R1C1)
    values = []
    for t in range(1, 8):
        got = one(ctl, 0x4833, {**R1C1, "type": t})
        values.append(got["value"])
        assert got["type"] == t
    assert values == [460.0, 673.4, -18.1, 52.9, 624.8, 653.7, 504.2]  # x, x, y, y, z, z, x
    assert one(ctl, 0x4831, R1C1) == empty  # nothing changes before 0x4830
    fields = (
        "trackStartXPoint",
        "trackRangeXMax",
        "trackRangeYMin",
        "trackRangeYMax",
        "trackRangeZMin",
        "trackRangeZMax",
        "receLatestPos",
    )
    ask(ctl, 0x4830, {**R1C1, "position": dict(zip(fields, values, strict=True))})
    got = one(ctl, 0x4831, R1C1)["position"]
    assert [got[f] for f in fields] == values
    assert [p[:3] for p in got["posToMove"]] == [list(p) for p in TEACH]
    assert got["trackStartXPoint"] == got["posToMove"][0][0] and got["trackRangeYMin"] == got["posToMove"][2][1]


def test_move_goes_to_the_taught_pose_and_the_wait_point() -> None:
    ctl = Controller(jog=jog(TEACH[1], TEACH[6]))
    one(ctl, 0x4833, {**R1C1, "type": 2})  # taught at TEACH[1]
    ask(ctl, 0x4830, PROFILE.messages[0x4830].schema["examples"][0])
    got = one(ctl, 0x483D, R1C1)  # the wait point, jogged to TEACH[6]
    assert got["pos"][:3] == list(TEACH[6]) and len(got["pos"]) == 7
    assert ask(ctl, 0x4837, {**R1C1, "type": 2}) == []
    assert ctl.robot(1).pose[:3] == TEACH[1]
    ask(ctl, 0x483F, R1C1)
    assert ctl.robot(1).pose[:3] == TEACH[6]
    # the script is used up: the next sample keeps the pose the robot was moved to
    ask(ctl, 0x4837, {**R1C1, "type": 2})
    assert one(ctl, 0x4833, {**R1C1, "type": 1})["value"] == TEACH[1][0]


# -- copy and clear -------------------------------------------------------------------------


def configure(ctl: Controller, robot: int = 1, conveyor: int = 1) -> None:
    ids = {"robot": robot, "conveyorID": conveyor}
    for command in (0x4801, 0x4804, 0x4823, 0x4830, 0x483A):
        ask(ctl, command, {**PROFILE.messages[command].schema["examples"][0], **ids})
    for n in (1, 2, 3):
        ask(ctl, 0x4811, {**ids, "posNum": n})
    ask(ctl, 0x4810, ids)
    ask(ctl, 0x481E, ids)


def test_copy_makes_the_destination_equal() -> None:
    ctl = Controller()
    configure(ctl)
    assert snapshot(ctl, 1, 2) != snapshot(ctl, 1, 1)
    ask(ctl, 0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    src, dst = snapshot(ctl, 1, 1), snapshot(ctl, 1, 2)
    for s in (src, dst):
        for key in ("0x4802", "0x4805", "0x480E", "0x4816", "0x481C", "0x4831", "0x483B"):
            s[key].pop("conveyorID")
    assert src == dst
    assert snapshot(ctl, 2, 2) == snapshot(Controller(), 2, 2)  # robot 2 untouched


def test_clear_resets_to_the_power_on_defaults() -> None:
    ctl = Controller()
    fresh = snapshot(Controller())
    configure(ctl)
    ask(ctl, 0x4836, R1C1)
    assert snapshot(ctl) == fresh


# -- bad input ------------------------------------------------------------------------------

BAD = [
    (0x4802, None, "empty payload"),
    (0x4802, [1, 2], "not an object"),
    (0x4802, {"robot": 5, "conveyorID": 1}, "robot out of range"),
    (0x4802, {"robot": 1, "conveyorID": 0}, "conveyorID out of range"),
    (0x4801, {**conveyor_param(), "robot": "1"}, "wrong type"),
    (0x4801, conveyor_param(encoderDirection=2), "enum"),
    (0x4811, {**R1C1, "posNum": 4}, "posNum out of range"),
    (0x483A, {**PROFILE.messages[0x483A].schema["examples"][0], "pos": [1, 2, 3]}, "short pose"),
    (0x4801, {**R1C1, "conveyor": {"userCoord": "3"}}, "wrong type in a partial set"),
    (0x4801, {**R1C1, "conveyor": {"userCoord": 10}}, "out of range in a partial set"),
    (0x4830, {**R1C1, "position": {"trackRangeXMax": None}}, "null in a partial set"),
    (0x4823, {"robot": 1, "sensorPos": {"X": 1.0}}, "a set without its conveyorID"),
    (0x4814, R1C1, "a request that is not a set leaves out a field"),
    (0x4802, {**R1C1, "extra": 1}, "undocumented field of a request that is not a set"),
    (0x4801, {**R1C1, "extra": "x" * 3, "robot": 0}, "undocumented field beside an out-of-range id"),
    (0x483A, {**PROFILE.messages[0x483A].schema["examples"][0], "pos": [0, 0, 0, math.inf, 0, 0]}, "1e999"),
    (0x4823, {**R1C1, "sensorPos": {"X": 10**400, "Y": 0, "Z": 0, "A": 0, "B": 0, "C": 0}}, "huge integer"),
    (0x4801, conveyor_param(speed=-math.inf), "infinite speed"),
    (0x9999, R1C1, "unknown command"),
    (0x4803, R1C1, "a reply word"),
    (0x2B03, {}, "a push word"),
]


@pytest.mark.parametrize(("command", "payload", "why"), BAD, ids=[b[2] for b in BAD])
def test_invalid_requests_are_ignored_without_state_change(command: int, payload: Any, why: str) -> None:
    ctl = Controller()
    configure(ctl)
    before = snapshot(ctl)
    outcome = ctl.receive(command, payload, 0.0)
    assert outcome.replies == () and outcome.ignored
    assert snapshot(ctl) == before


# -- partial sets and undocumented fields (docs/sim.md, "Partial sets") -------------------------

#: (set, the fields it carries, the inquiry, what changes in its reply: the fields and their twins)
PARTIAL = [
    (0x4801, {"conveyor": {"userCoord": 7}}, 0x4802, {"conveyor": {"userCoord": 7}}),  # 0x480F shows it too
    # the vendor HMI's basic page saves 0x4801 without posRecordMode, speed and track
    (
        0x4801,
        {
            "compensation": {"encoderVal": 5.0, "time": 2.0},
            "conveyor": {
                "encoderDirection": -1,
                "encoderResolution": 2.5,
                "maxEncoderVal": 1e6,
                "minEncoderVal": -1e6,
                "userCoord": 2,
            },
        },
        0x4802,
        {
            "compensation": {"encoderVal": 5.0, "time": 2.0},
            "conveyor": {
                "encoderDirection": -1,
                "encoderResolution": 2.5,
                "maxEncoderVal": 1e6,
                "minEncoderVal": -1e6,
                "userCoord": 2,
            },
        },
    ),
    # 0x4804 with only the fields of detect type 1 (IO)
    (
        0x4804,
        {"detectSrc": {"type": 1, "DI_capturePos": 4}, "identification": {"type": 1}},
        0x4805,
        {"detectSrc": {"type": 1, "DI_capturePos": 4}, "identification": {"type": 1}},
    ),
    (
        0x4823,
        {"sensorPos": {"X": 12.5, "C": 0.25}},
        0x4816,
        {"sensorPos": {"X": 12.5, "C": 0.25}, "sensorPosDeg": {"X": 12.5, "C": math.degrees(0.25)}},
    ),
    (0x4830, {"position": {"trackRangeYMin": -40.0}}, 0x4831, {"position": {"trackRangeYMin": -40.0}}),
    (0x483A, {"isWait": True}, 0x483B, {"isWait": True}),
    (
        0x483A,
        {"pos": [1.0, 2.0, 3.0, 0.0, 0.0, 0.5]},
        0x483B,
        {"pos": [1.0, 2.0, 3.0, 0.0, 0.0, 0.5, None], "posDeg": [1.0, 2.0, 3.0, 0.0, 0.0, math.degrees(0.5), 0.0]},
    ),
]


def _overlay(tree: Any, changes: Any) -> Any:
    if isinstance(tree, dict) and isinstance(changes, dict):
        return {**tree, **{k: _overlay(tree.get(k), v) for k, v in changes.items()}}
    return changes


@pytest.mark.parametrize(
    ("command", "carried", "inquiry", "changes"), PARTIAL, ids=[f"{hexword(p[0])}-{i}" for i, p in enumerate(PARTIAL)]
)
def test_a_partial_set_stores_what_it_carries_and_nothing_else(
    command: int, carried: dict[str, Any], inquiry: int, changes: dict[str, Any]
) -> None:
    ctl = Controller()
    configure(ctl)
    before = snapshot(ctl)
    assert ask(ctl, command, {**R1C1, **carried}) == []
    after = snapshot(ctl)
    key = hexword(inquiry)
    assert after[key] == _overlay(before[key], changes)
    if "userCoord" in carried.get("conveyor", {}):  # the user frame's inquiry names the frame number
        before["0x480E"]["userCoord"] = carried["conveyor"]["userCoord"]
    assert {k: v for k, v in after.items() if k != key} == {k: v for k, v in before.items() if k != key}


def test_undocumented_fields_of_a_set_are_ignored_at_every_level() -> None:
    ctl = Controller()
    configure(ctl)
    ask(ctl, 0x4801, {**R1C1, "conveyor": {"userCoord": 3, "vendorOnly": True}, "hmiVersion": "1.2"})
    got = one(ctl, 0x4802, R1C1)
    assert got["conveyor"]["userCoord"] == 3 and "vendorOnly" not in got["conveyor"] and "hmiVersion" not in got


def test_the_reject_variation_ignores_a_partial_set_whole() -> None:
    ctl = Controller(variation=Variation(partial_sets="reject"))
    configure(ctl)
    before = snapshot(ctl)
    outcome = ctl.receive(0x4801, {**R1C1, "conveyor": {"userCoord": 7}}, 0.0)
    assert outcome.replies == () and outcome.ignored and "partial" in outcome.ignored
    assert snapshot(ctl) == before
    ask(ctl, 0x4801, {**conveyor_param(userCoord=7), "extra": 1})  # a whole set is stored, extras or not
    assert one(ctl, 0x4802, R1C1)["conveyor"]["userCoord"] == 7


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@given(st.sampled_from([m.command for m in PROFILE] + [0x0000, 0x4800, 0xFFFF]), JSON)
def test_arbitrary_payloads_never_crash_and_replies_stay_valid(command: int, payload: Any) -> None:
    ctl = Controller()
    for reply in ctl.receive(command, payload, 0.0).replies:
        valid(reply)


@given(st.sampled_from(REQUESTS), st.data())
def test_mutated_examples_never_crash_and_replies_stay_valid(spec: Any, data: st.DataObject) -> None:
    payload = copy.deepcopy(spec.schema["examples"][0])
    key = data.draw(st.sampled_from(sorted(payload)))
    payload[key] = data.draw(JSON | st.floats(allow_nan=False) | st.integers(-(10**400), 10**400))
    ctl = Controller()
    for reply in ctl.receive(spec.command, payload, 0.0).replies:
        valid(reply)
        json_text(reply.payload)


def test_absurd_angles_still_encode_as_json() -> None:
    ctl = Controller()
    ask(ctl, 0x483A, {**PROFILE.messages[0x483A].schema["examples"][0], "pos": [0, 0, 0, 1e308, -1e308, 0]})
    text = json_text(one(ctl, 0x483B, R1C1))
    assert "1e+9999" in text and "-1e+9999" in text and "Infinity" not in text


# -- faults on the pure layer ---------------------------------------------------------------


def test_fault_registry_is_complete_and_unique() -> None:
    names = [f.name for f in FAULTS]
    assert len(names) == len(set(names))
    shared = {
        "reply-wrong-type": 0x4808,
        "reply-missing-field": 0x4803,
        "reply-wrong-command": 0x4805,
        "no-reply": 0x4807,
        "calc-early": 0x4810,
        "set-not-persisted": 0x483A,
        "copy-noop": 0x4835,
        "bad-reply-crc": 0x4832,
        "wrong-conveyor-id": 0x4817,
        "no-heartbeat": 0x7266,
        "deg-mismatch": 0x480F,
        "close-on-malformed": None,
        "slow-reply": 0x4831,
        "split-replies": None,
        "coalesce-replies": None,
    }
    by = {f.name: f.command for f in FAULTS}
    assert {n: by[n] for n in shared} == shared


def test_unknown_fault_is_a_usage_error() -> None:
    from proto_probe.errors import UsageError

    with pytest.raises(UsageError, match="unknown fault 'nope': known faults are reply-wrong-type"):
        FaultSet(["nope"])


def test_calc_early_lies_only_for_missing_points() -> None:
    ctl = Controller(faults=FaultSet(["calc-early"]), jog=jog(P1, P1, P1))
    assert one(ctl, 0x4810, R1C1)["result"] is True
    for n in (1, 2, 3):
        ask(ctl, 0x4811, {**R1C1, "posNum": n})
    assert one(ctl, 0x4810, R1C1)["result"] is False  # degenerate, all points there


def test_request_layer_faults_swallow_the_request() -> None:
    ctl = Controller(faults=FaultSet(["set-not-persisted", "copy-noop", "clear-noop"]))
    before = snapshot(ctl)
    assert ctl.receive(0x483A, PROFILE.messages[0x483A].schema["examples"][0], 0.0).note
    assert snapshot(ctl) == before
    configure(ctl)
    configured = snapshot(ctl)
    ask(ctl, 0x4836, R1C1)
    assert snapshot(ctl) == configured
    ask(ctl, 0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    assert snapshot(ctl, 1, 2) == snapshot(Controller(), 1, 2)


def test_scenario_parsing() -> None:
    script = parse_scenario({"poses": [[1, 2, 3, 0, 0, 0]], "repeat": True})
    assert script.pose_at(5) == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    assert parse_scenario([[1, 2, 3, 0, 0, 0]]).pose_at(1) is None
    bad: object
    for bad in ([], [[1, 2, 3]], {"poses": [[1, 2, 3, 0, 0, "a"]]}, {"pose": []}, [[1, 2, 3, 0, 0, True]]):
        with pytest.raises(ValueError):
            parse_scenario(bad)


# -- the receiving side: resynchronisation on evidence (sim/wire.py) ------------------------

GOOD_FRAME = encode(0x4802, b'{"robot":1,"conveyorID":1}')


def decode_all(data: bytes, step: int) -> list[Any]:
    decoder = ResyncDecoder()
    events: list[Any] = []
    for i in range(0, len(data), step):
        events.extend(decoder.feed(data[i : i + step]))
    return events + decoder.close()


@given(st.binary(max_size=48), st.sampled_from([1, 3, 1000]))
def test_a_frame_after_any_junk_is_found_and_every_byte_is_accounted_for(junk: bytes, step: int) -> None:
    data = junk + GOOD_FRAME
    events = decode_all(data, step)
    assert isinstance(events[-1], Frame) and events[-1].raw == GOOD_FRAME
    position = 0
    for event in events:  # the events tile the stream, in order
        assert event.offset == position, events
        position += event.size
    assert position == len(data)


def test_a_bogus_header_is_skipped_as_garbage() -> None:
    events = decode_all(b"\x4e\x66\x4e\x66\x00\x16" + GOOD_FRAME, 1000)
    assert isinstance(events[0], GarbageSkipped) and events[0].raw == b"\x4e\x66\x4e\x66\x00\x16"
    assert isinstance(events[1], Frame) and events[1].offset == 6


def test_the_sim_documentation_lists_every_fault_with_its_command() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "sim.md").read_text(encoding="utf-8")
    rows = {
        line.split("|")[1].strip(): line.split("|")[2].strip()
        for line in doc.splitlines()
        if line.startswith("| ") and line.count("|") == 4
    }
    for fault in FAULTS:
        word = f"0x{fault.command:04X}" if fault.command is not None else None
        assert fault.name in rows, fault.name
        assert rows[fault.name] == word or (word is None and rows[fault.name] in ("(any)", "(all)"))
