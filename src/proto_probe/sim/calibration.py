"""The reference controller's geometry: poses, Euler angles and the 3-point user frame.

A pose is ``(x, y, z, a, b, c)``: millimetres, then Euler angles in radians.  The angle
convention is the NRC pendant's A, B, C: rotations about the fixed X, Y and Z axes applied in
that order, i.e. ``R = Rz(c) @ Ry(b) @ Rx(a)`` (intrinsic Z-Y'-X'').  Pure maths, no IO.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

Vec = tuple[float, float, float]
Pose = tuple[float, float, float, float, float, float]
Matrix = tuple[Vec, Vec, Vec]  #: rows

#: the robot's pose at power-on: the first taught pose of the spec's 0x4832 example
HOME_POSE: Pose = (460.0, 0.0, 637.0, math.pi, 0.0, 0.0)
IDENTITY_FRAME: Pose = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
#: shorter than this (mm) an axis of the 3-point frame is degenerate
MIN_AXIS_MM = 1e-3


def pose_of(values: Sequence[float]) -> Pose:
    """A pose from any 6 numbers (ValueError otherwise)."""
    if len(values) != 6:
        raise ValueError(f"a pose has 6 numbers (x, y, z, a, b, c), got {len(values)}")
    x, y, z, a, b, c = (float(v) for v in values)
    pose = (x, y, z, a, b, c)
    if not all(math.isfinite(v) for v in pose):
        raise ValueError(f"a pose has finite numbers only, got {list(values)}")
    return pose


def degrees_of(pose: Sequence[float], to_degrees: Callable[[float], float] = math.degrees) -> list[float]:
    """The pose with its angles (entries 3..5) in degrees (by ``to_degrees``), positions unchanged."""
    return [*(float(v) for v in pose[:3]), *(to_degrees(v) for v in pose[3:6])]


def _sub(p: Vec, q: Vec) -> Vec:
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _dot(p: Vec, q: Vec) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _scale(p: Vec, k: float) -> Vec:
    return (p[0] * k, p[1] * k, p[2] * k)


def _cross(p: Vec, q: Vec) -> Vec:
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _norm(p: Vec) -> float:
    return math.sqrt(_dot(p, p))


def rotation(a: float, b: float, c: float) -> Matrix:
    """``Rz(c) @ Ry(b) @ Rx(a)`` as rows."""
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return (
        (cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa),
        (sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa),
        (-sb, cb * sa, cb * ca),
    )


def euler_of(m: Matrix) -> Vec:
    """The (a, b, c) of a rotation matrix, b in [-pi/2, pi/2]; at gimbal lock a is 0."""
    b = math.atan2(-m[2][0], math.hypot(m[0][0], m[1][0]))
    if math.hypot(m[0][0], m[1][0]) < 1e-12:
        return (0.0, b, math.atan2(-m[0][1], m[1][1]))
    return (math.atan2(m[2][1], m[2][2]), b, math.atan2(m[1][0], m[0][0]))


def three_point_frame(origin: Vec, on_x: Vec, towards_y: Vec) -> Pose | None:
    """The user frame through 3 taught points, or None when they are degenerate.

    Origin at point 1; x axis towards point 2 (along the belt); y axis in the plane of the
    three points, towards point 3 (Gram-Schmidt); z = x cross y.  None when points 1 and 2
    coincide or point 3 lies on the x axis (within `MIN_AXIS_MM`).
    """
    ex = _sub(on_x, origin)
    length = _norm(ex)
    if length < MIN_AXIS_MM:
        return None
    ex = _scale(ex, 1.0 / length)
    v = _sub(towards_y, origin)
    ey = _sub(v, _scale(ex, _dot(v, ex)))
    length = _norm(ey)
    if length < MIN_AXIS_MM:
        return None
    ey = _scale(ey, 1.0 / length)
    ez = _cross(ex, ey)
    # the axes are the matrix's columns
    m: Matrix = ((ex[0], ey[0], ez[0]), (ex[1], ey[1], ez[1]), (ex[2], ey[2], ez[2]))
    a, b, c = euler_of(m)
    return (origin[0], origin[1], origin[2], a, b, c)


def to_frame(frame: Sequence[float], point: Vec) -> Vec:
    """A base-frame point expressed in ``frame`` (a pose: origin and Euler angles)."""
    m = rotation(frame[3], frame[4], frame[5])
    d = _sub(point, (frame[0], frame[1], frame[2]))
    # R transposed times d
    return (
        m[0][0] * d[0] + m[1][0] * d[1] + m[2][0] * d[2],
        m[0][1] * d[0] + m[1][1] * d[1] + m[2][1] * d[2],
        m[0][2] * d[0] + m[1][2] * d[1] + m[2][2] * d[2],
    )


def from_frame(frame: Sequence[float], point: Vec) -> Vec:
    """A point given in ``frame`` expressed in the base frame (inverse of `to_frame`)."""
    m = rotation(frame[3], frame[4], frame[5])
    return (frame[0] + _dot(m[0], point), frame[1] + _dot(m[1], point), frame[2] + _dot(m[2], point))
