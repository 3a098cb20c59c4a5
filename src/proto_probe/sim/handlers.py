"""The controller's answer to each request, keyed by the spec's message name.

A handler gets the controller, a request that is valid against its (lenient) schema, with the
undocumented fields left out, and the time; it changes the state of its (robot, conveyorID)
(a set stores the fields it carries, which may be only some: sim/partial.py) and returns the
reply payloads, in the order of the reply commands the catalog documents for that request
(`state.Controller` pairs them).  Pure.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from ..errors import InputError
from .calibration import degrees_of, pose_of, three_point_frame, to_frame
from .partial import IDENTITY, merged
from .store import LIMIT_AXIS, CalibPoint, Conveyor, Json, Params, SensorRecord, belt_for

if TYPE_CHECKING:
    from .state import Controller

Handler = Callable[["Controller", Json, float], list[Json]]
HANDLERS: dict[str, Handler] = {}


def handles(name: str) -> Callable[[Handler], Handler]:
    def register(fn: Handler) -> Handler:
        HANDLERS[name] = fn
        return fn

    return register


class Rejected(InputError):
    """A valid request the controller can do nothing with now (0x481B before its two samples):
    input that cannot be used.  `state.Controller.receive` logs it and leaves the request
    unanswered; it never leaves the sim."""


def _deg(ctl: Controller, pose: Sequence[float]) -> list[float]:
    return degrees_of(pose, ctl.variation.to_degrees)


def _ids(req: Json) -> Json:
    return {"robot": int(req["robot"]), "conveyorID": int(req["conveyorID"])}


def _carried(req: Json) -> Json:
    """The parameters a set carries: everything but the ids (a partial set carries fewer)."""
    return {k: v for k, v in req.items() if k not in IDENTITY}


# -- conveyor and identification parameters (0x4801-0x4808) ---------------------------------


@handles("TRACK_CONVEYOR_CONVEYORPARAM_SET")
def _conveyor_set(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    conv.params.conveyor = merged(conv.params.conveyor, _carried(req))
    conv.belt = belt_for(conv.params, now, conv.belt)
    return []


@handles("TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE")
def _conveyor_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    stored = copy.deepcopy(conv.params.conveyor)
    stored["conveyor"]["encoderValue"] = float(conv.belt.reading(now).value)
    return [
        {"compensation": stored["compensation"], "conveyor": stored["conveyor"], **_ids(req), "track": stored["track"]}
    ]


@handles("TRACK_CONVEYOR_POSCHECKPARAM_SET")
def _poscheck_set(ctl: Controller, req: Json, now: float) -> list[Json]:
    params = ctl.conv(req, now).params
    params.poscheck = merged(params.poscheck, _carried(req))
    return []


@handles("TRACK_CONVEYOR_POSCHECKPARAM_INQUIRE")
def _poscheck_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    stored = copy.deepcopy(ctl.conv(req, now).params.poscheck)
    return [{"conveyorID": int(req["conveyorID"]), **stored, "robot": int(req["robot"])}]


@handles("TRACK_CONVEYOR_REALTIME_INQUIRE")
def _realtime(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    speed = float(conv.params.conveyor["conveyor"]["speed"])
    return [
        {
            "conveyor": {"encoderValue": float(conv.belt.reading(now).value), "speed": speed},
            "conveyorID": int(req["conveyorID"]),
            "robot": int(req["robot"]),
        }
    ]


# -- user frame calibration (0x480E-0x4815) -------------------------------------------------


def _user_frame_reply(ctl: Controller, req: Json, conv: Conveyor) -> Json:
    frame = list(conv.params.user_frame)
    return {
        **_ids(req),
        "userCoord": int(conv.params.conveyor["conveyor"]["userCoord"]),
        "userFrame": frame,
        "userFrameDeg": _deg(ctl, frame),
    }


@handles("TRACK_CONVEYOR_USERCOORD_INQUIRE")
def _user_frame(ctl: Controller, req: Json, now: float) -> list[Json]:
    return [_user_frame_reply(ctl, req, ctl.conv(req, now))]


@handles("TRACK_CONVEYOR_USERCOORD_CALIBRATION")
def _record_point(ctl: Controller, req: Json, now: float) -> list[Json]:
    """Point posNum from the robot's current position and the encoder; a repeat overwrites."""
    conv = ctl.conv(req, now)
    pose = ctl.sample_pose(req["robot"])
    conv.params.points[int(req["posNum"])] = CalibPoint(pose[0], pose[1], pose[2], conv.belt.reading(now).value)
    return []


@handles("TRACK_CONVEYOR_USERCOORD_CALCULATE")
def _calculate_frame(ctl: Controller, req: Json, now: float) -> list[Json]:
    """The frame from points 1, 2, 3: result false (frame unchanged) if one is missing or
    the points are degenerate (1 and 2 together, or 3 on the line through them)."""
    conv = ctl.conv(req, now)
    pts = conv.params.points
    status = {"O": 1 in pts, "X": 2 in pts, "Y": 3 in pts}
    frame = None
    if all(status.values()):
        p1, p2, p3 = (pts[n] for n in (1, 2, 3))
        frame = three_point_frame((p1.x, p1.y, p1.z), (p2.x, p2.y, p2.z), (p3.x, p3.y, p3.z))
    if frame is not None:
        conv.params.user_frame = frame
    return [{"result": frame is not None, "status": status}]


def _point_reply(num: int, point: CalibPoint | None) -> Json:
    if point is None:
        return {"posNum": num, "posX": 0.0, "posY": 0.0, "encodorValue": 0.0}
    return {"posNum": num, "posX": point.x, "posY": point.y, "encodorValue": float(point.encoder)}


@handles("RACK_CONVEYOR_CALIBRATION_INQUIRE")
def _point_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    num = int(req["posNum"])
    return [_point_reply(num, ctl.conv(req, now).params.points.get(num))]


@handles("TRACK_CONVEYOR_CALIBRATION_CLEAR")
def _point_clear(ctl: Controller, req: Json, now: float) -> list[Json]:
    num = int(req["posNum"])
    ctl.conv(req, now).params.points.pop(num, None)
    return [_point_reply(num, None)]


@handles("TRACK_CONVEYOR_CALIBRATION_CANCEL")
def _points_cancel(ctl: Controller, req: Json, now: float) -> list[Json]:
    ctl.conv(req, now).params.points.clear()
    return []


# -- sensor position calibration (0x4816-0x4823) --------------------------------------------


def _sensor_reply(ctl: Controller, req: Json, conv: Conveyor) -> Json:
    pos = dict(conv.params.sensor_pos)
    deg = {k: (ctl.variation.to_degrees(v) if k in "ABC" else v) for k, v in pos.items()}
    return {**_ids(req), "sensorPos": pos, "sensorPosDeg": deg}


def _grab_reply(ctl: Controller, req: Json, conv: Conveyor) -> Json:
    grab = dict(conv.params.grab)
    deg = {k: (ctl.variation.to_degrees(v) if k in "ABC" else v) for k, v in grab.items()}
    return {**_ids(req), "grabGesture": grab, "grabGestureDeg": deg}


@handles("TRACK_CONVEYOR_SENSORPOS_INQUIRE")
def _sensor_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    return [_sensor_reply(ctl, req, ctl.conv(req, now))]


@handles("TRACK_CONVEYOR_SENSORPOS_CALIBRATION_INQUIRE")
def _sensor_record(ctl: Controller, req: Json, now: float) -> list[Json]:
    return [ctl.conv(req, now).params.sensor_record.payload()]


@handles("TRACK_CONVEYOR_SENSORPOS_CALIBRATE")
def _sensor_sample(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    pose = ctl.sample_pose(req["robot"])
    reading = conv.belt.reading(now)
    rec = conv.params.sensor_record
    stamp = int(now * 1000)
    if not rec.io_taken:
        rec.io_taken, rec.io_value, rec.io_circles, rec.io_time = True, reading.value, reading.circles, stamp
        rec.io_count = math.floor(conv.belt.raw(now))
    else:
        ux, uy, _ = to_frame(conv.params.user_frame, pose[:3])
        rec.calib_taken, rec.calib_x, rec.calib_y = True, ux, uy
        rec.calib_value, rec.calib_circles, rec.calib_time = reading.value, reading.circles, stamp
        rec.calib_count = math.floor(conv.belt.raw(now))
    return [rec.payload()]


@handles("TRACK_CONVEYOR_SENSOR_GRABGESTURE_INQUIRE")
def _grab_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    return [_grab_reply(ctl, req, ctl.conv(req, now))]


@handles("TRACK_CONVEYOR_SENSOR_GRABGESTURE_CALIBRATE")
def _grab_calibrate(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    pose = ctl.sample_pose(req["robot"])
    conv.params.grab = {"Z": pose[2], "A": pose[3], "B": pose[4], "C": pose[5]}
    return [_grab_reply(ctl, req, conv)]


@handles("TRACK_CONVEYOR_SENSORPOS_CALIBRATION_CLEAR")
def _sensor_clear(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    if int(req["type"]) == 0:
        conv.params.sensor_record = SensorRecord()
        return [conv.params.sensor_record.payload()]
    conv.params.grab = dict.fromkeys(conv.params.grab, 0.0)
    return [_grab_reply(ctl, req, conv)]


@handles("TRACK_CONVEYOR_SENSORPOS_CALIBRATION_CANCEL")
def _sensor_cancel(ctl: Controller, req: Json, now: float) -> list[Json]:
    ctl.conv(req, now).params.sensor_record = SensorRecord()
    return []


@handles("TRACK_CONVEYOR_SENSORPOS_CALCULATE")
def _sensor_calculate(ctl: Controller, req: Json, now: float) -> list[Json]:
    """X = calib_X minus the belt travel (mm) from the trigger to the touch; Y = calib_Y."""
    conv = ctl.conv(req, now)
    rec = conv.params.sensor_record
    if not (rec.io_taken and rec.calib_taken):
        raise Rejected("needs a sensor trigger and a touch sample (0x481A twice) first")
    c = conv.params.conveyor["conveyor"]
    counts_per_mm = float(c["encoderResolution"]) * (1 if c["encoderDirection"] >= 0 else -1)
    if counts_per_mm == 0:
        raise Rejected("encoderResolution is 0: the belt travel cannot be computed")
    travel = (rec.calib_count - rec.io_count) / counts_per_mm
    conv.params.sensor_pos = {**conv.params.sensor_pos, "X": rec.calib_x - travel, "Y": rec.calib_y}
    return []


@handles("TRACK_CONVEYOR_SENSORPOS_SET")
def _sensor_set(ctl: Controller, req: Json, now: float) -> list[Json]:
    params = ctl.conv(req, now).params
    params.sensor_pos = {**params.sensor_pos, **req.get("sensorPos", {})}
    return []


# -- tracking range (0x4830-0x4837) ---------------------------------------------------------


@handles("TRACK_CONVEYOR_POSITION_SET")
def _position_set(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    conv.params.position = {**conv.params.position, **req.get("position", {})}
    for limit_type, pose in conv.taught.items():
        conv.params.pos_to_move[limit_type - 1] = pose
    conv.taught.clear()
    return []


@handles("TRACK_CONVEYOR_POSITION_INQUIRE")
def _position_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    p = ctl.conv(req, now).params
    return [
        {
            "conveyorID": int(req["conveyorID"]),
            "position": {"posToMove": [list(pose) for pose in p.pos_to_move], **p.position},
            "robot": int(req["robot"]),
        }
    ]


@handles("TRACK_CONVEYOR_POSITION_CALIBRATION")
def _position_teach(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    limit_type = int(req["type"])
    pose = ctl.sample_pose(req["robot"])
    conv.taught[limit_type] = pose
    return [{**_ids(req), "type": limit_type, "value": pose[LIMIT_AXIS[limit_type - 1]]}]


@handles("TRACK_CONVEYOR_POSITION_TO_MOVE")
def _position_move(ctl: Controller, req: Json, now: float) -> list[Json]:
    ctl.robot(req["robot"]).pose = ctl.conv(req, now).params.pos_to_move[int(req["type"]) - 1]
    return []


# -- parameter management (0x4835, 0x4836) --------------------------------------------------


@handles("TRACK_CONVEYOR_PARAM_COPY")
def _copy(ctl: Controller, req: Json, now: float) -> list[Json]:
    robot, src, dst = int(req["robot"]), int(req["srcConveyorID"]), int(req["dstConveyorID"])
    if src != dst:
        target = ctl.conveyor(robot, dst, now)
        target.params = ctl.conveyor(robot, src, now).params.copy()
        target.belt = belt_for(target.params, now, target.belt)
    return []


@handles("TRACK_CONVEYOR_PARAM_CLEAR")
def _clear(ctl: Controller, req: Json, now: float) -> list[Json]:
    conv = ctl.conv(req, now)
    conv.params = Params()
    conv.taught.clear()
    conv.belt = belt_for(conv.params, now, conv.belt)
    return []


# -- wait point (0x483A-0x483F) -------------------------------------------------------------


@handles("TRACK_CONVEYOR_WAITPOINT_SET")
def _wait_set(ctl: Controller, req: Json, now: float) -> list[Json]:
    p = ctl.conv(req, now).params
    if "delayDetectTime" in req:
        p.wait_delay = req["delayDetectTime"]
    if "isWait" in req:
        p.wait_is_wait = bool(req["isWait"])
    if "pos" in req:
        p.wait_pos = pose_of(req["pos"])
    return []


@handles("TRACK_CONVEYOR_WAITPOINT_INQUIRE")
def _wait_inquire(ctl: Controller, req: Json, now: float) -> list[Json]:
    p = ctl.conv(req, now).params
    return [
        {
            "conveyorID": int(req["conveyorID"]),
            "delayDetectTime": p.wait_delay,
            "isWait": p.wait_is_wait,
            "pos": [*p.wait_pos, None],
            "posDeg": [*_deg(ctl, p.wait_pos), 0.0],
            "robot": int(req["robot"]),
        }
    ]


@handles("TRACK_CONVEYOR_WAITPOINT_CALIBRATE")
def _wait_calibrate(ctl: Controller, req: Json, now: float) -> list[Json]:
    p = ctl.conv(req, now).params
    p.wait_pos = ctl.sample_pose(req["robot"])
    return [{**_ids(req), "pos": [*p.wait_pos, 0.0], "posDeg": [*_deg(ctl, p.wait_pos), 0.0]}]


@handles("TRACK_CONVEYOR_WAITPOINT_CALIBRATE_MOVE")
def _wait_move(ctl: Controller, req: Json, now: float) -> list[Json]:
    ctl.robot(req["robot"]).pose = ctl.conv(req, now).params.wait_pos
    return []


# -- heartbeat ------------------------------------------------------------------------------


@handles("HEARTBEAT")
def _heartbeat(ctl: Controller, req: Json, now: float) -> list[Json]:
    return [{"time": int(req["time"])}]
