"""The operator's jogging, scripted: the poses the robot is moved to before each sample.

A real calibration has an operator jog the robot to a point, then press "record".  The sim
replays a scenario instead: before each sampling command (0x4811, 0x481A, 0x481E, 0x4833,
0x483D) the robot is jogged to the scenario's next pose.  A scenario from a file keeps the
last pose once it is used up (unless it says ``repeat: true``); the built-in one repeats.

Scenario file (YAML or JSON)::

    poses:            # or the list alone at the top level
      - [500.0, -100.0, 20.0, 3.14159265359, 0.0, 0.0]
      - ...
    repeat: false
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..errors import UsageError
from ..protocol.resources import load_yaml
from .calibration import Pose, pose_of


@dataclass(frozen=True, slots=True)
class JogScript:
    poses: tuple[Pose, ...]
    repeat: bool = False

    def pose_at(self, step: int) -> Pose | None:
        """The pose of jog number ``step`` (0-based), or None when the script is used up."""
        if not self.poses:
            return None
        if self.repeat:
            return self.poses[step % len(self.poses)]
        return self.poses[step] if step < len(self.poses) else None

    @staticmethod
    def of(poses: Sequence[Sequence[float]], repeat: bool = False) -> JogScript:
        return JogScript(tuple(pose_of(p) for p in poses), repeat)


def _default_poses() -> tuple[Pose, ...]:
    """Eight poses on a circle (no three of them are collinear) in a plane tilted 8 degrees
    about x, so that any three make a non-trivial frame; the tool points down, turning."""
    centre = (560.0, -40.0, 120.0)
    radius = 150.0
    tilt = math.radians(8.0)
    out = []
    for i in range(8):
        phi = math.radians(20.0 + 45.0 * i)
        u, v = radius * math.cos(phi), radius * math.sin(phi)
        out.append(
            (
                round(centre[0] + u, 3),
                round(centre[1] + v * math.cos(tilt), 3),
                round(centre[2] + v * math.sin(tilt), 3),
                math.pi,
                0.0,
                round(math.radians(5.0 * i), 9),
            )
        )
    return tuple(out)


#: the built-in scenario: used without ``--poses``
DEFAULT_JOG = JogScript(_default_poses(), repeat=True)


def parse_scenario(data: Any, *, source: str = "scenario") -> JogScript:
    """A scenario from its parsed YAML/JSON (ValueError with a clear message if malformed)."""
    repeat = False
    if isinstance(data, dict):
        unknown = set(data) - {"poses", "repeat"}
        if unknown:
            raise ValueError(
                f"{source}: unknown key(s) {', '.join(sorted(map(str, unknown)))}; expected poses and repeat"
            )
        repeat = data.get("repeat", False)
        if not isinstance(repeat, bool):
            raise ValueError(f"{source}: repeat must be true or false, got {repeat!r}")
        data = data.get("poses")
    if not isinstance(data, list) or not data:
        raise ValueError(f"{source}: expected a non-empty list of poses [x, y, z, a, b, c]")
    poses = []
    for i, entry in enumerate(data, 1):
        if not isinstance(entry, list) or any(isinstance(v, bool) or not isinstance(v, int | float) for v in entry):
            raise ValueError(f"{source}: pose {i} must be a list of 6 numbers, got {entry!r}")
        try:
            poses.append(pose_of(entry))
        except ValueError as exc:
            raise ValueError(f"{source}: pose {i}: {exc}") from None
    return JogScript(tuple(poses), repeat)


def load_scenario(path: str | Path) -> JogScript:
    """Read a scenario file; UsageError (one line) if it is unreadable or malformed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read poses file {p}: {exc}") from None
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else load_yaml(text)
    except (ValueError, yaml.YAMLError) as exc:
        detail = " ".join(str(exc).split())
        raise UsageError(
            f"poses file {p} is not valid {'JSON' if p.suffix.lower() == '.json' else 'YAML'}: {detail}"
        ) from None
    try:
        return parse_scenario(data, source=f"poses file {p}")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
