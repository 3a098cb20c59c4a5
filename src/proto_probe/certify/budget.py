"""The run's time budget (``certify --max-time S``): when to stop, and how long what is left takes.

The budget bounds the whole run, from the start of `Certification` to its report.  The phases
run in order and each stops cleanly between its units of work (a scenario, an exploration step
or example, a robustness case) once the budget is spent; nothing is cut in the middle of a
request.  Exploration has no fixed share: it gets what is left after the scenarios, less what
the robustness phase is expected to need (its requests, counted from the plan before it runs,
times the mean round trip measured so far), so that a slow controller still gets every phase.
Hypothesis has no wall-clock stop of its own, so exploration asks the budget before each step
and each example and, once it is spent, rejects every example from there on (`hypothesis.reject`:
Hypothesis ends the run without a failure, nothing to shrink, and no request is sent).

Estimates are plain arithmetic over what was measured (``left_for``): the core passes them in its
progress events and the CLI renders them ("~40 s left").  Pure but for the clock, which is injected.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

#: a robustness estimate is this much larger than requests x the mean round trip (probes that
#: wait for a second try, a controller slower on bad input)
MARGIN = 1.25
#: the round trip assumed before any request was timed
FIRST_GUESS = 0.05


class Budget:
    """How long the run may take (``seconds`` None: unbounded) and what was cut to keep it."""

    def __init__(self, seconds: float | None, clock: Callable[[], float] = time.monotonic) -> None:
        if seconds is not None and not seconds > 0:
            raise ValueError(f"a time budget must be positive, got {seconds}")
        self.seconds = seconds
        self.clock = clock
        self.start = clock()
        self.deadline = math.inf if seconds is None else self.start + seconds
        self.cut: dict[str, str] = {}  #: phase -> what the budget left out of it

    @property
    def limited(self) -> bool:
        return self.seconds is not None

    def elapsed(self) -> float:
        return self.clock() - self.start

    def left(self) -> float:
        """Seconds until the deadline (inf when unbounded; 0 once spent)."""
        return max(0.0, self.deadline - self.clock())

    def spent(self, reserve: float = 0.0) -> bool:
        """Whether less than ``reserve`` seconds are left (for the phases still to come)."""
        return self.limited and self.left() <= reserve

    def cut_short(self, phase: str, what: str) -> None:
        self.cut[phase] = what

    def to_json(self) -> dict[str, Any]:
        return {"max_time": self.seconds, "elapsed": round(self.elapsed(), 3), "cut": dict(self.cut)}


def per_unit(seconds: float, units: int, default: float = FIRST_GUESS) -> float:
    """The mean cost of one unit of work so far (``default`` before any)."""
    return seconds / units if units > 0 else default


def left_for(units: int, each: float, available: float = math.inf) -> float:
    """How long ``units`` more units take at ``each`` seconds, at most ``available``."""
    return min(max(0, units) * each, max(0.0, available))
