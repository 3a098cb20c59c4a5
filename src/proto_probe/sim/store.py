"""What the reference controller stores per (robot, conveyorID) and per robot, and the defaults.

`Params` is everything an inquiry returns (copied by 0x4835, reset by 0x4836); the belt's
motion and the poses taught but not yet persisted live beside it in `Conveyor`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from .belt import Belt
from .calibration import HOME_POSE, IDENTITY_FRAME, Pose

Json = dict[str, Any]


def default_conveyor_param() -> Json:
    """0x4801's fields at power-on and after 0x4836: the shapes of the spec's examples."""
    return {
        "compensation": {"encoderVal": 0.0, "time": 0.0},
        "conveyor": {
            "encoderDirection": 1,
            "encoderResolution": 1.0,
            "maxEncoderVal": 2147483647.0,
            "minEncoderVal": -2147483648.0,
            "posRecordMode": 0,
            "speed": 0.0,
            "userCoord": 1,
        },
        "track": {"height": 0, "track_on_run_mode_with_target_overrun": 0},
    }


def default_poscheck_param() -> Json:
    """0x4804's fields at power-on and after 0x4836: vision identification over Ethernet."""
    return {
        "detectSrc": {
            "type": 0,
            "globalVar": "",
            "DI_capturePos": 0,
            "visionID": 1,
            "vision_io_filter_type": 0,
            "vision_latch_encoder_value_type": 0,
        },
        "identification": {"communication": 0, "sensorTrg": 0, "type": 0},
    }


#: 0x4830's position fields, in limit-type order 1..7 (0x4833 type = index + 1)
POSITION_FIELDS = (
    "trackStartXPoint",
    "trackRangeXMax",
    "trackRangeYMin",
    "trackRangeYMax",
    "trackRangeZMin",
    "trackRangeZMax",
    "receLatestPos",
)
#: which coordinate of the pose a limit type is taught from: x for 1, 2, 7; y for 3, 4; z for 5, 6
LIMIT_AXIS = (0, 0, 1, 1, 2, 2, 0)
SENSOR_KEYS = ("X", "Y", "Z", "A", "B", "C")


@dataclass(slots=True)
class CalibPoint:
    """A user-frame calibration point (0x4811): the robot's position and the encoder."""

    x: float
    y: float
    z: float
    encoder: int


@dataclass(slots=True)
class SensorRecord:
    """0x4819's record: the sensor trigger (IO_) and the robot's touch of the piece (calib_)."""

    io_taken: bool = False
    io_value: int = 0
    io_circles: int = 0
    io_time: int = 0
    calib_taken: bool = False
    calib_x: float = 0.0
    calib_y: float = 0.0
    calib_value: int = 0
    calib_circles: int = 0
    calib_time: int = 0
    #: the unwrapped counts of both samples, for the belt travel between them (not on the wire)
    io_count: int = 0
    calib_count: int = 0

    def payload(self) -> Json:
        return {
            "sensorCalibration": {
                "IO_encodorCircles": self.io_circles,
                "IO_encodorValue": float(self.io_value),
                "IO_time": self.io_time,
                "calib_X": self.calib_x,
                "calib_Y": self.calib_y,
                "calib_encodorCircles": self.calib_circles,
                "calib_encodorValue": float(self.calib_value),
                "calib_time": self.calib_time,
            }
        }


def _zero_poses() -> list[Pose]:
    return [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for _ in POSITION_FIELDS]


@dataclass(slots=True)
class Params:
    """Everything of one (robot, conveyorID) that an inquiry returns."""

    conveyor: Json = field(default_factory=default_conveyor_param)
    poscheck: Json = field(default_factory=default_poscheck_param)
    user_frame: Pose = IDENTITY_FRAME
    points: dict[int, CalibPoint] = field(default_factory=dict)
    sensor_record: SensorRecord = field(default_factory=SensorRecord)
    sensor_pos: dict[str, float] = field(default_factory=lambda: dict.fromkeys(SENSOR_KEYS, 0.0))
    grab: dict[str, float] = field(default_factory=lambda: dict.fromkeys(("Z", "A", "B", "C"), 0.0))
    position: dict[str, float] = field(default_factory=lambda: dict.fromkeys(POSITION_FIELDS, 0.0))
    pos_to_move: list[Pose] = field(default_factory=_zero_poses)
    wait_delay: float = 0.0
    wait_is_wait: bool = False
    wait_pos: Pose = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def copy(self) -> Params:
        return copy.deepcopy(self)


@dataclass(slots=True)
class Conveyor:
    params: Params
    belt: Belt
    #: poses taught by 0x4833 since the last 0x4830, by limit type 1..7
    taught: dict[int, Pose] = field(default_factory=dict)


@dataclass(slots=True)
class Robot:
    pose: Pose = HOME_POSE
    jogs: int = 0  #: how many scripted jogs this robot has done


def belt_for(params: Params, now: float, belt: Belt | None = None) -> Belt:
    """The belt that the conveyor parameters describe, continuing ``belt``'s count from ``now``."""
    c = params.conveyor["conveyor"]
    return (belt or Belt(0.0, now)).retuned(
        now,
        speed=c["speed"],
        resolution=c["encoderResolution"],
        direction=c["encoderDirection"],
        minimum=c["minEncoderVal"],
        maximum=c["maxEncoderVal"],
    )
