"""The controller's expected state, as behavior.md documents it (pure: no IO, no clock).

The model is told every exchange certify has with the controller (a request, and its reply when
one came) and answers with the `Mismatch`es between what the controller said and what it should
have said.  It tracks, for each touched conveyor of the one robot certify drives:

- each stored group of data (conveyor parameters, identification, sensor position, tracking
  range, wait point, ...) as a pattern the next inquiry must match, or as unknown;
- the user-frame calibration points recorded, hence 0x4810's expected 0x3C02 result;
- tracking limits taught by 0x4833 and not yet persisted by 0x4830;
- the defaults each conveyor showed right after its first clear (what 0x4836 resets to).

Where behavior.md leaves something open (what 0x4820 clears exactly, the taught poses after a
copy, a set with a value outside the domain of valid input, ...), the model forgets and learns
the value again at the next inquiry: it asserts only what is documented, and that stored data
reads the same twice (a warning: inferred).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..check.parameters import Group
from ..protocol.catalog import hexword
from ..protocol.numeric import (
    Difference,
    FieldPath,
    as_float,
    as_int,
    differences,
    render,
    replaced,
    summarize,
    value_at,
    without_paths,
)
from .plan import ModelPlan

MAX_EVIDENCE = 24  #: frames kept as evidence of one expectation
MAX_SHOWN = 3  #: differing fields spelled out in one message


@dataclass(frozen=True, slots=True)
class Exchange:
    """One request and what came back (``reply`` is the parsed payload of the documented reply)."""

    command: int
    payload: Any
    reply_command: int | None = None
    reply: Any = None
    frames: tuple[int, ...] = ()  #: seq numbers of the request and reply records

    @property
    def answered(self) -> bool:
        return self.reply_command is not None and isinstance(self.reply, dict)


@dataclass(frozen=True, slots=True)
class Mismatch:
    rule: str
    command: int  #: the command the finding names
    message: str
    frames: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class _Expectation:
    """Why a group should read as its pattern: the rule and command a mismatch is reported under."""

    rule: str
    command: int
    why: str
    frames: tuple[int, ...] = ()


@dataclass(slots=True)
class _Slot:
    pattern: Any  #: None: unknown, learnt at the next inquiry
    because: _Expectation
    #: path prefix -> a different reason for that part (the taught poses inside the range)
    parts: dict[FieldPath, _Expectation] = field(default_factory=dict)
    learning_defaults: bool = False


@dataclass(slots=True)
class _Conveyor:
    slots: dict[tuple[str, Any], _Slot] = field(default_factory=dict)
    points: set[int] | None = None  #: None: unknown
    points_frames: tuple[int, ...] = ()
    #: limit type -> the coordinate taught and not yet persisted (None: taught, value not seen)
    taught: dict[int, float | None] = field(default_factory=dict)
    #: whether `taught` is all that is pending (False after a clear or copy: unknown leftovers)
    taught_exact: bool = False
    taught_frames: tuple[int, ...] = ()


class ControllerModel:
    def __init__(self, plan: ModelPlan, robot: int, conveyors: Sequence[int]) -> None:
        self.plan = plan
        self.robot = robot
        self.conveyors = {c: _Conveyor() for c in conveyors}
        self.defaults: dict[tuple[int, str], Any] = {}
        #: rule -> comparisons made (the coverage of the model's rules)
        self.checks: Counter[str] = Counter()
        self._by_set = plan.by_set
        self._by_inquire = plan.by_inquire

    # -- queries (for the explorer's preconditions) ---------------------------------------------

    def points(self, conveyor: int) -> frozenset[int] | None:
        pts = self.conveyors[conveyor].points
        return None if pts is None else frozenset(pts)

    def value_of(self, conveyor: int, group: str, path: FieldPath) -> Any:
        """What the model expects at ``path`` of a group's reply (None when unknown)."""
        slot = self.conveyors[conveyor].slots.get((group, None))
        return None if slot is None else value_at(slot.pattern, path)

    # -- the one entry point ----------------------------------------------------------------------

    def apply(self, ex: Exchange) -> list[Mismatch]:
        """Update the expected state with one exchange; the mismatches it shows."""
        if not isinstance(ex.payload, dict) or as_int(ex.payload.get("robot", self.robot)) != self.robot:
            return []
        plan = self.plan
        out: list[Mismatch] = []
        if ex.command == plan.copy[0]:
            self._copy(ex)
            return out
        conveyor = as_int(ex.payload.get("conveyorID"))
        state = None if conveyor is None else self.conveyors.get(conveyor)
        if state is None or conveyor is None:
            return out
        if ex.command == plan.clear:
            self._clear(conveyor, state, ex)
        if ex.command in self._by_set:
            group = self._by_set[ex.command]
            domain = plan.domain
            if domain is not None and domain.outside(ex.command, ex.payload):
                # outside the domain of valid input: the controller may have stored, clamped or
                # ignored it (undocumented), so the group is learnt again at the next inquiry
                self._forget(state, group, ex)
            else:
                self._set(state, group, ex)
        if ex.command in self._by_inquire:
            out += self._inquire(conveyor, state, self._by_inquire[ex.command], ex)
        out += self._calibration(state, ex)
        self._teach(state, ex)
        effect = plan.effects.get(ex.command)
        if effect is not None:
            for name in effect.forget:
                self._forget(state, plan.groups[name], ex)
            for name, fields in effect.learn if ex.answered else ():
                self._learn(state, plan.groups[name], fields, ex)
        return out

    # -- stored groups --------------------------------------------------------------------------

    def _set(self, state: _Conveyor, group: Group, ex: Exchange) -> None:
        pattern = group.carried(ex.payload)
        why = _Expectation("MODEL-SET-INQUIRE", ex.command, f"set by {hexword(ex.command)}", ex.frames)
        slot = _Slot(pattern, why)
        teach = self.plan.teach
        if group.name == teach.group and ex.command == teach.persist:
            self._persist(state, slot, ex)
        state.slots[(group.name, None)] = slot

    def _inquire(self, conveyor: int, state: _Conveyor, group: Group, ex: Exchange) -> list[Mismatch]:
        if not ex.answered or ex.reply_command != group.reply:
            return []
        key = as_int(ex.payload.get(group.key)) if group.key else None
        observed = group.observed(ex.reply)
        slot = state.slots.get((group.name, key))
        learnt = _Expectation("MODEL-STABLE", group.reply, f"as read by {hexword(group.inquire)} before", ex.frames)
        if slot is None or slot.pattern is None:
            if slot is not None and slot.learning_defaults:
                self.defaults[(conveyor, group.name)] = without_paths(observed, group.taught)
            state.slots[(group.name, key)] = _Slot(observed, learnt)
            return []
        diffs = differences(slot.pattern, observed, self.plan.tolerance)
        state.slots[(group.name, key)] = _Slot(observed, learnt)
        found = _report(hexword(group.reply), slot, diffs, ex.frames) if diffs else []
        failed = {m.rule for m in found}
        for rule in {slot.because.rule, *(p.rule for p in slot.parts.values())} - failed:
            self.checks[rule] += 1
        return found

    def _forget(self, state: _Conveyor, group: Group, ex: Exchange) -> None:
        key = as_int(ex.payload.get(group.key)) if group.key else None
        for k in list(state.slots):
            if k[0] == group.name and (key is None or k[1] == key):
                del state.slots[k]

    def _learn(self, state: _Conveyor, group: Group, fields: Iterable[str], ex: Exchange) -> None:
        slot = state.slots.get((group.name, None))
        pattern = dict(slot.pattern) if slot is not None and isinstance(slot.pattern, dict) else {}
        pattern.update(group.carried(ex.reply, fields))
        why = _Expectation("MODEL-STABLE", group.reply, f"as {hexword(ex.command)} answered", ex.frames)
        state.slots[(group.name, None)] = _Slot(without_paths(pattern, group.live), why)

    # -- copy and clear -------------------------------------------------------------------------

    def _copy(self, ex: Exchange) -> None:
        _, src_key, dst_key = self.plan.copy
        src, dst = as_int(ex.payload.get(src_key)), as_int(ex.payload.get(dst_key))
        if src not in self.conveyors or dst not in self.conveyors or src == dst:
            return
        source, target = self.conveyors[src], self.conveyors[dst]
        for group in self.plan.groups.values():
            if not group.parameter:
                continue
            slot = source.slots.get((group.name, None))
            if slot is None or slot.pattern is None:
                target.slots.pop((group.name, None), None)
                continue
            why = _Expectation(
                "MODEL-COPY",
                ex.command,
                f"copied from conveyor {src} by {hexword(ex.command)}",
                _cap(slot.because.frames + ex.frames),
            )
            target.slots[(group.name, None)] = _Slot(without_paths(slot.pattern, group.taught), why)
        for group in self.plan.groups.values():  # whatever else the copy carried: learnt again
            if not group.parameter:
                self._forget(target, group, Exchange(ex.command, {}))
        target.taught, target.taught_exact = {}, False
        target.points = None  # whether the calibration points are copied is not documented

    def _clear(self, conveyor: int, state: _Conveyor, ex: Exchange) -> None:
        for group in self.plan.groups.values():
            if not group.parameter:
                continue
            why = _Expectation(
                "MODEL-CLEAR",
                ex.command,
                f"the defaults conveyor {conveyor} showed after its first {hexword(ex.command)}",
                ex.frames,
            )
            default = self.defaults.get((conveyor, group.name))
            state.slots[(group.name, None)] = _Slot(default, why, learning_defaults=default is None)
        state.points = None
        state.taught, state.taught_exact = {}, False

    # -- calibration points and 0x4810 ----------------------------------------------------------

    def _calibration(self, state: _Conveyor, ex: Exchange) -> list[Mismatch]:
        cal = self.plan.calibration
        point = as_int(ex.payload.get(cal.field))
        if ex.command == cal.cancel:
            state.points, state.points_frames = set(), ex.frames
        elif ex.command == cal.record and state.points is not None and point in cal.points:
            state.points.add(point)
            state.points_frames = _cap(state.points_frames + ex.frames)
        elif ex.command == cal.clear and state.points is not None:
            state.points.discard(point)
            state.points_frames = _cap(state.points_frames + ex.frames)
        elif ex.command == cal.calculate and state.points is not None and ex.answered:
            return self._check_calculation(state, ex)
        return []

    def _check_calculation(self, state: _Conveyor, ex: Exchange) -> list[Mismatch]:
        cal = self.plan.calibration
        assert state.points is not None
        recorded = sorted(state.points)
        complete = state.points >= cal.points
        problems = []
        result = ex.reply.get("result")
        if isinstance(result, bool) and result and not complete:
            problems.append(
                f"result true with points {render(recorded) if recorded else 'none'} recorded, expected false"
            )
        elif result is False and complete and self._spans_plane(state):
            problems.append(
                f"result false with points {render(recorded)} recorded, read back not on one line, expected true"
            )
        status = ex.reply.get("status")
        if isinstance(status, dict):
            for key, point in sorted(cal.status.items()):
                got = status.get(key)
                if isinstance(got, bool) and got != (point in state.points):
                    problems.append(
                        f"status.{key} {render(got)} but point {point} is "
                        f"{'recorded' if point in state.points else 'not recorded'}"
                    )
        if not problems:
            self.checks["MODEL-CALC"] += 1
            return []
        reply = hexword(ex.reply_command or 0)
        return [
            Mismatch(
                "MODEL-CALC",
                ex.command,
                f"{reply} answering {hexword(ex.command)}: " + "; ".join(problems),
                _cap(state.points_frames + ex.frames),
            )
        ]

    def _spans_plane(self, state: _Conveyor) -> bool:
        """Whether the recorded points, as read back, are known and not on one line."""
        cal = self.plan.calibration
        xy = []
        for point in sorted(cal.points):
            slot = state.slots.get((cal.readback, point))
            pattern = None if slot is None else slot.pattern
            if not isinstance(pattern, dict):
                return False
            x, y = as_float(pattern.get(cal.xy[0])), as_float(pattern.get(cal.xy[1]))
            if x is None or y is None or not (math.isfinite(x) and math.isfinite(y)):
                return False
            xy.append((x, y))
        (ax, ay), (bx, by), (cx, cy) = xy[:3]
        area2 = abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))
        scale = max(abs(v) for p in xy for v in p) or 1.0
        return area2 > 1e-6 * scale * scale

    # -- tracking-range teaching ----------------------------------------------------------------

    def _teach(self, state: _Conveyor, ex: Exchange) -> None:
        teach = self.plan.teach
        if ex.command != teach.command:
            return
        limit = as_int(ex.payload.get(teach.field))
        value = ex.reply.get(teach.value) if ex.answered else None
        if limit is not None and limit in teach.coordinate:
            state.taught[limit] = value if as_float(value) is not None else None
            state.taught_frames = _cap(state.taught_frames + ex.frames)
        slot = state.slots.get((teach.group, None))
        if slot is not None and slot.pattern is not None:
            slot.because = _Expectation(
                "MODEL-TEACH",
                ex.command,
                f"unchanged: {hexword(ex.command)} taught without {hexword(teach.persist)}",
                _cap(slot.because.frames + ex.frames),
            )

    def _persist(self, state: _Conveyor, slot: _Slot, ex: Exchange) -> None:
        """0x4830: the range as sent, and posToMove[type-1] holding each coordinate taught since."""
        teach = self.plan.teach
        previous = state.slots.get((teach.group, None))
        old_poses = value_at(previous.pattern, teach.poses) if previous is not None else None
        poses: dict[int, Any] = {}
        if state.taught_exact:  # untaught limits keep their pose
            if isinstance(old_poses, list):
                poses = dict(enumerate(old_poses))
            elif isinstance(old_poses, dict):
                poses = dict(old_poses)
        for limit, value in state.taught.items():
            # a newly taught pose is the robot's pose then: only the coordinate answered is known
            if value is None:
                poses.pop(limit - 1, None)
            else:
                poses[limit - 1] = {teach.coordinate[limit]: value}
        if poses:
            slot.pattern = replaced(slot.pattern, teach.poses, poses)
            slot.parts[teach.poses] = _Expectation(
                "MODEL-TEACH",
                ex.command,
                f"taught by {hexword(teach.command)} and persisted by {hexword(ex.command)}",
                _cap(state.taught_frames + ex.frames),
            )
        state.taught, state.taught_exact, state.taught_frames = {}, True, ()


# -- reporting ---------------------------------------------------------------------------------


def _report(reply: str, slot: _Slot, diffs: list[Difference], frames: tuple[int, ...]) -> list[Mismatch]:
    by_reason: dict[_Expectation, list[Difference]] = {}
    for d in diffs:
        reason = slot.because
        for prefix, part in slot.parts.items():
            if d.path[: len(prefix)] == prefix:
                reason = part
        by_reason.setdefault(reason, []).append(d)
    out = []
    for reason, ds in by_reason.items():
        shown = summarize(ds, MAX_SHOWN)
        out.append(
            Mismatch(
                reason.rule, reason.command, f"{reply} differs from {reason.why}: {shown}", _cap(reason.frames + frames)
            )
        )
    return out


def _cap(frames: tuple[int, ...]) -> tuple[int, ...]:
    unique = tuple(dict.fromkeys(frames))
    return unique if len(unique) <= MAX_EVIDENCE else unique[: MAX_EVIDENCE // 2] + unique[-MAX_EVIDENCE // 2 :]
