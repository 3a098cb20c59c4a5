"""The reference controller's behaviour, pure: requests in, replies out.

`Controller.receive(command, payload, now)` validates the request against the profile's
schema (a set against a lenient copy: it may carry only some fields, undocumented ones are
ignored: sim/partial.py), applies it to the state of its (robot, conveyorID) and returns the replies.  The time
and the robot's jogging come in as arguments and data; nothing here reads a clock, opens a
socket or prints.  State is shared by every client of one controller.

Handlers are keyed by the spec's message NAME, and the reply command comes from the catalog
(`MessageSpec.replies_for`): a renumbered firmware line is a new profile, not new code.

The choices where the spec is silent (behavior.md, "Not documented") are listed in
`CHOICES` and in the docstrings of the handlers concerned.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import InternalError
from ..protocol.catalog import Profile, hexword, load_profile
from ..protocol.domain import load_domain
from ..protocol.validation import SchemaChecker, without_undocumented
from .calibration import Pose
from .faults import FaultSet
from .handlers import HANDLERS, Rejected
from .partial import is_set
from .poses import DEFAULT_JOG, JogScript
from .reply import Reply
from .store import Conveyor, Json, Params, Robot, belt_for
from .variation import DEFAULT, Variation

CHOICES = """\
- An invalid request (unknown command, a reply or push word sent as a request, bad frame, bad
  JSON, a wrong type or out-of-range value, a missing field of a request that is not a set) is
  logged and ignored: no state change, no reply.
- A set (0x4801, 0x4804, 0x4823, 0x4830, 0x483A) that carries only some documented fields stores
  those (nested too: 0x4801 with only conveyor.userCoord changes only that); the others keep
  their values.  It must carry robot and conveyorID; its undocumented fields are ignored.
- Any other request with a field missing or an undocumented one is invalid (ignored).
- 0x4814 answers with the point as it is after clearing (zeros).
- 0x4815 discards all recorded user-frame points; 0x4821 discards the sensor samples (0x4819
  record), not the grab pose nor the sensor position.
- 0x481A alternates: the first sample after a clear latches the sensor trigger (IO_ fields: the
  encoder, as if the piece passed the sensor now), the next ones record the robot's touch of
  the piece (calib_ fields: x, y in the user frame, and the encoder).
- 0x4822 sets sensorPos X, Y from the record (X = calib_X minus the belt travel since the
  trigger); Z, A, B, C keep their values; without both samples it does nothing.
- 0x4830 stores its 7 values as sent; posToMove[type-1] becomes the pose taught by 0x4833 since
  the previous 0x4830 (types not taught since keep their pose), even when the values differ.
- 0x4835 copies everything an inquiry returns (not the live encoder count, not the poses taught
  and not yet persisted); 0x4836 resets the same to the defaults and drops the taught poses.
- A number beyond the range of a double (``1e999``, a 400-digit integer) is an out-of-range
  value like any other: the request is ignored.
"""


def _outsized(value: Any, path: str = "") -> str | None:
    """The path of the first number that is no finite double, if any."""
    if isinstance(value, bool):
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else path or "(payload)"
    if isinstance(value, int):
        return None if abs(value) <= _DOUBLE_MAX else path or "(payload)"
    if isinstance(value, dict):
        items: Any = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = _outsized(item, f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


_DOUBLE_MAX = int(sys.float_info.max)

#: why a request lies outside the domain of valid input (empty: inside), as the domain says
Outside = Callable[[int, Any], Sequence[object]]


@dataclass(frozen=True, slots=True)
class Outcome:
    """What one request did: the replies to send, or why it was ignored.

    ``ignored`` says why an invalid request was dropped; ``note`` why a valid one changed
    nothing (e.g. 0x4822 without samples).
    """

    replies: tuple[Reply, ...] = ()
    ignored: str | None = None
    note: str | None = None


class Controller:
    """One simulated controller: every robot 1-4 and conveyor 1-9, shared by all clients."""

    def __init__(
        self,
        profile: Profile | None = None,
        *,
        jog: JogScript = DEFAULT_JOG,
        faults: FaultSet | None = None,
        variation: Variation | None = None,
        outside: Outside | None = None,
    ) -> None:
        self.profile = profile if profile is not None else load_profile()
        self.jog = jog
        self.faults = faults if faults is not None else FaultSet()
        self.variation = variation if variation is not None else DEFAULT
        if self.variation.ignore_outside_domain and outside is None:
            outside = load_domain(self.profile).outside
        #: the domain of valid input's judgement (the profile's domain.yaml unless given), used by
        #: the ignore-outside-domain variation
        self.outside = outside
        self._checkers: dict[int, SchemaChecker] = {}
        self._conveyors: dict[tuple[int, int], Conveyor] = {}
        self._robots: dict[int, Robot] = {}

    # -- state access (tests read it too) --------------------------------------------------

    def conveyor(self, robot: int, conveyor_id: int, now: float) -> Conveyor:
        key = (int(robot), int(conveyor_id))
        conv = self._conveyors.get(key)
        if conv is None:
            params = Params()
            conv = self._conveyors[key] = Conveyor(params, belt_for(params, now))
        return conv

    def robot(self, robot: int) -> Robot:
        return self._robots.setdefault(int(robot), Robot())

    # -- the one entry point ---------------------------------------------------------------

    def check(self, command: int, payload: Any) -> str | None:
        """Why this request would be ignored, or None when it is a valid request."""
        return self._judge(command, payload)[0]

    def _judge(self, command: int, payload: Any) -> tuple[str | None, Any]:
        """Why the request is ignored (None: it is not), and the documented fields it carries."""
        spec = self.profile.get(command)
        if spec is None:
            return f"unknown command {hexword(command)}", None
        if spec.kind != "request":
            return f"{spec.hex} {spec.name} is a {spec.kind}, not a request", None
        if spec.name not in HANDLERS:
            return f"{spec.hex} {spec.name} is not simulated", None
        checker = self._checkers.get(command)
        if checker is None:
            checker = self._checkers[command] = SchemaChecker(spec)
        verdict = checker.judge(payload)  # what check judges: errors, and deviations from the documented shape
        if verdict.issues:
            first = verdict.issues[0]
            more = f" (+{len(verdict.issues) - 1} more)" if len(verdict.issues) > 1 else ""
            return f"{spec.hex} schema violation: {first}{more}", None
        # the sim's reading where the spec is silent: a set may leave documented fields out (the
        # vendor's HMI saves partial sets) and its undocumented fields are ignored; every other
        # request is answered only in its documented shape
        if verdict.deviations and not is_set(spec):
            return f"{spec.hex} not in its documented shape: {verdict.deviations[0]}", None
        outsized = _outsized(payload)
        if outsized is not None:
            return f"{spec.hex} out of range: {outsized} is beyond the range of a double", None
        carried = without_undocumented(payload, verdict.deviations)
        missing = [d.path for d in verdict.deviations if d.kind == "missing"]
        if missing and self.variation.partial_sets == "reject":
            more = f" (+{len(missing) - 1} more)" if len(missing) > 1 else ""
            why = f"partial set rejected (variation partial-sets=reject): leaves out {missing[0]}{more}"
            return f"{spec.hex} {why}", None
        if self.variation.ignore_outside_domain and self.outside is not None:
            outside = self.outside(command, carried)
            if outside:
                more = f" (+{len(outside) - 1} more)" if len(outside) > 1 else ""
                return (
                    f"{spec.hex} outside the domain of valid input (variation ignore-outside-domain): "
                    f"{outside[0]}{more}",
                    None,
                )
        return None, carried

    def receive(self, command: int, payload: Any, now: float) -> Outcome:
        """Apply one request at time ``now`` (seconds) and return its replies."""
        reason, payload = self._judge(command, payload)
        if reason is not None:
            return Outcome(ignored=reason)
        if self.faults.swallows(command):
            return Outcome(note=f"{hexword(command)} swallowed by an injected fault")
        spec = self.profile.messages[command]
        try:
            payloads = HANDLERS[spec.name](self, payload, now)
        except Rejected as exc:
            return Outcome(note=f"{spec.hex} did nothing: {exc}")
        commands = spec.replies_for(payload)
        if len(commands) != len(payloads):  # a bug of the sim, not of the client
            raise InternalError(
                f"{spec.hex}: handler made {len(payloads)} replies, the catalog documents {len(commands)}"
            )
        replies = [Reply(c, p) for c, p in zip(commands, payloads, strict=True)]
        return Outcome(tuple(self.faults.alter(command, replies)))

    # -- helpers of the handlers -----------------------------------------------------------

    def conv(self, req: Json, now: float) -> Conveyor:
        """The state a request's robot and conveyorID name."""
        return self.conveyor(req["robot"], req["conveyorID"], now)

    def sample_pose(self, robot: int) -> Pose:
        """The operator jogs to the scenario's next pose (if any), then the sample is taken."""
        r = self.robot(robot)
        scripted = self.jog.pose_at(r.jogs)
        if scripted is not None:
            r.pose = scripted
            r.jogs += 1
        return r.pose
