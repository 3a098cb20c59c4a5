"""Exploration: a Hypothesis state machine whose rules are the profile's requests.

Each example starts from a known controller state (the plan's reset sequence on every touched
conveyor), draws a swarm (the subset of request kinds it may use, so that deep workflows are
reached instead of being drowned by every other request), then runs requests whose payloads
come from the catalog's schemas narrowed to the profile's domain of valid input (domain.yaml,
`strategies.within_domain`: every error finding stands on input the controller had to accept),
with the touched ids only.  Preconditions follow
behavior.md's workflows: sensor calibration only with sensor identification, a calibration point
recorded at most once per attempt, 0x4837 right after a 0x4831, robot motion only when allowed.

After each request the groups of stored state it may change are read back (the invariants: set
then inquire, copy, clear, calibration points, taught poses); the model and the shared rules
check every exchange; a new error finding (any finding with
--strict) fails the example, Hypothesis shrinks it to a minimal sequence, and the requests of the
last failing run, reset included, become the reproduction.  Shrinking re-runs examples against
the live target, so it has a time budget; after it, only the final replay talks to the target.

The run's time budget (`certify_budget`) ends exploration between two steps or examples, leaving
``reserve()`` seconds for the phases after it; the result says how far it got.  A target lost
(`TargetLost`) ends it too, and the run after it.  Both stop Hypothesis the one way it offers
without a failure: from then on every example is rejected before it sends anything, and the run
that Hypothesis ends (or calls flaky, or unsatisfiable) is read by what stopped it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from hypothesis import HealthCheck, Phase, Verbosity, reject, seed, settings
from hypothesis import strategies as st
from hypothesis.control import current_build_context
from hypothesis.errors import Flaky, Unsatisfiable
from hypothesis.stateful import RuleBasedStateMachine, initialize, precondition, rule, run_state_machine_as_test

from ..check.findings import Finding
from ..errors import NotConformant
from ..protocol.catalog import hexword
from .budget import Budget, left_for, per_unit
from .driver import Driver, Sent, TargetLost
from .plan import Plan, Request, ordered
from .strategies import pinned, within_domain


class ConformanceFailure(NotConformant):
    """An example showed a defect: the failure Hypothesis shrinks (any exception fails an example,
    as an assertion does).  Not an error: it never leaves `Explorer.run`."""

    def __init__(self, findings: list[Finding]) -> None:
        super().__init__("; ".join(f"{f.rule} {f.command}: {f.message}" for f in findings))
        self.findings = findings


#: a progress line at least every this many examples, or this many seconds
PROGRESS_EXAMPLES = 10
PROGRESS_SECONDS = 10.0


@dataclass
class ExplorationResult:
    examples: int = 0
    failing: list[Finding] = field(default_factory=list)
    reproduction: list[Sent] | None = None
    note: str = ""
    requests: int = 0  #: requests sent by the exploration (resets and read-backs included)
    cut: bool = False  #: the time budget ended it before its examples were done


class Explorer:
    def __init__(
        self,
        driver: Driver,
        plan: Plan,
        *,
        examples: int,
        steps: int,
        seed: int,
        allow_motion: bool,
        strict: bool,
        shrink_time: float,
        progress: Callable[..., None] = lambda message, left=None: None,
        budget: Budget | None = None,
        reserve: Callable[[], float] = lambda: 0.0,
    ) -> None:
        self.driver = driver
        self.plan = plan
        self.ids = driver.ids
        self.examples = examples
        self.steps = steps
        self.seed = seed
        self.strict = strict
        self.shrink_time = shrink_time
        self.progress = progress
        self.budget = budget or Budget(None)
        self.reserve = reserve
        self._started = time.monotonic()
        self._steps_at_start = driver.steps
        self._last_progress = 0.0
        profile = plan.profile
        copy_command = plan.model.copy[0]
        self.kinds = [
            m.command
            for m in profile
            if m.kind == "request"
            and (allow_motion or not m.moves_robot)
            and (m.command != copy_command or len(self.ids.conveyors) > 1)
        ]
        ids = self.ids
        pins: dict[str, list[int]] = {"robot": [ids.robot]}
        for m in profile:
            for name in m.conveyor_fields:
                pins[name] = list(ids.conveyors)
        domain = plan.domain
        self.strategies = {k: within_domain(domain, k, pinned(profile.messages[k].schema, pins)) for k in self.kinds}
        self.result = ExplorationResult()
        self._known: set[Any] = set()
        self._triggers: set[Any] = set()
        self._first_failure: float | None = None
        self._lost: TargetLost | None = None  #: the target went away: every example from here on is rejected

    # -- what a step may do -----------------------------------------------------------------------

    def eligible(self, kind: int) -> list[int]:
        """The conveyors a request of this kind may go to now (none: the rule is not enabled)."""
        if kind in self.driver.quarantined:
            return []
        model = self.driver.model
        cal = self.plan.model.calibration
        conveyors = list(self.ids.conveyors)
        if kind in self.plan.sensor_calibration:
            return [c for c in conveyors if self.driver.workflow_allows(kind, c)]
        if kind == cal.record:
            return [c for c in conveyors if (pts := model.points(c)) is not None and cal.points - pts]
        return conveyors

    def _payload(self, kind: int, conveyor: int, data: st.DataObject) -> Any:
        payload = dict(data.draw(self.strategies[kind], label=hexword(kind)))
        schema = self.plan.profile.messages[kind].schema
        if "conveyorID" in payload:
            payload["conveyorID"] = conveyor
        copy_command, src, dst = self.plan.model.copy
        if kind == copy_command:
            pairs = [(a, b) for a in self.ids.conveyors for b in self.ids.conveyors if a != b]
            payload[src], payload[dst] = data.draw(st.sampled_from(pairs), label="copy")
        cal = self.plan.model.calibration
        if kind == cal.record:
            free = sorted(cal.points - (self.driver.model.points(conveyor) or frozenset()))
            payload[cal.field] = data.draw(st.sampled_from(free), label="point")
        return ordered(payload, schema)

    def step(self, kind: int, data: st.DataObject) -> None:
        self._go_on()
        conveyor = data.draw(st.sampled_from(self.eligible(kind)), label="conveyor")
        payload = self._payload(kind, conveyor, data)
        mark = self.driver.log.mark()
        with self._unless_lost():
            before = self.plan.inquire_before_move.get(kind)
            if before is not None:
                self.driver.request(Request(before, {"robot": self.ids.robot, "conveyorID": conveyor}))
            result = self.driver.request(Request(kind, payload))
            if result.answer is not None:
                self._check(kind, payload, conveyor)
        self._judge(mark)

    def _check(self, kind: int, payload: Any, conveyor: int) -> None:
        """The invariants: read back what the request may have changed (the model compares)."""
        _, _, dst = self.plan.model.copy
        where = payload.get(dst, conveyor) if kind == self.plan.model.copy[0] else conveyor
        for group in self.plan.affected(kind):
            key = payload.get(group.key) if group.key else None
            for request in self.plan.inquiries(group, self.ids, where, key):
                if self.driver.workflow_allows(request.command, where):
                    self.driver.request(request)

    def begin_example(self, data: st.DataObject) -> set[int]:
        self._go_on()
        self.result.examples += 1
        now = time.monotonic()
        if self._first_failure is None and (
            self.result.examples % PROGRESS_EXAMPLES == 0 or now - self._last_progress >= PROGRESS_SECONDS
        ):
            self._last_progress = now
            self.progress(
                f"exploration: example {self.result.examples} of {max(self.examples, self.result.examples)}, "
                f"{self.driver.steps - self._steps_at_start} requests",
                left=self.left(),
            )
        self.driver.begin_unit("exploration")
        mark = self.driver.log.mark()
        with self._unless_lost():
            self.driver.reset()
        self._judge(mark)
        # swarm: each kind is switched off with probability 1/2 (shrinks towards all switched on)
        enabled = {k for k in self.kinds if not data.draw(st.booleans(), label=f"off {hexword(k)}")}
        return enabled or set(self.kinds)

    # -- the time budget ---------------------------------------------------------------------------

    def available(self) -> float:
        """Seconds exploration may still take (inf without a budget)."""
        return self.budget.left() - self.reserve() if self.budget.limited else math.inf

    def left(self) -> float:
        """The estimate of what is left of the run: the examples still to go (at the rate so far,
        within what the budget gives exploration), then the phases after it."""
        done = self.result.examples
        each = per_unit(time.monotonic() - self._started, done, math.inf)
        explore = left_for(self.examples - done, each, self.available()) if done else self.available()
        return explore + self.reserve()

    def _go_on(self) -> None:
        """Before a step or an example: reject it (Hypothesis drops it, no failure, and sends
        nothing) once the target is lost or exploration's time is spent; then the run ends.

        While a failure shrinks, the shrinking time (and the budget) only stops the re-runs: the
        final replay still runs, so the reproduction is the one that failed last."""
        if self._lost is not None or self.result.cut:
            reject()
        out_of_time = self.budget.limited and self.available() <= 0
        if self._first_failure is None:
            if out_of_time:
                self.result.cut = True
                reject()
            return
        if not current_build_context().is_final and (
            out_of_time or time.monotonic() - self._first_failure > self.shrink_time
        ):
            reject()  # the shrinking budget is spent: only the final replay talks to the target

    @contextmanager
    def _unless_lost(self) -> Iterator[None]:
        """Requests of an example: when the target is lost, the example is rejected and the run
        ends (`run` raises the `TargetLost` once Hypothesis is done)."""
        try:
            yield
        except TargetLost as exc:
            self._lost = exc
            reject()

    def _judge(self, mark: int) -> None:
        fresh = self.driver.log.since(mark)
        failing = []
        for f in fresh:
            key = self.driver.log.key(f)
            if key in self._triggers:
                failing.append(f)
            elif key not in self._known and (self.strict or f.severity == "error"):
                self._triggers.add(key)
                failing.append(f)
        if failing:
            if self._first_failure is None:
                self._first_failure = time.monotonic()
                self.progress(f"exploration: {failing[0].rule} {failing[0].command}: shrinking the example")
            self.result.failing = failing
            self.result.reproduction = list(self.driver.sent)
            raise ConformanceFailure(failing)

    # -- the run ----------------------------------------------------------------------------------

    def machine(self) -> type[RuleBasedStateMachine]:
        explorer = self
        namespace: dict[str, Any] = {}

        @initialize(data=st.data())
        def start(self: Any, data: st.DataObject) -> None:
            self.enabled = explorer.begin_example(data)

        namespace["start"] = start
        for kind in self.kinds:
            namespace[f"send_{kind:04X}"] = _rule_for(explorer, kind)
        return type("ControllerMachine", (RuleBasedStateMachine,), namespace)

    def run(self) -> ExplorationResult:
        self._known = self.driver.log.keys()
        self._started = self._last_progress = time.monotonic()
        self._steps_at_start = self.driver.steps
        machine = self.machine()
        seeded = seed(self.seed)(machine)
        config = settings(
            max_examples=self.examples,
            stateful_step_count=self.steps,
            database=None,
            deadline=None,
            derandomize=False,
            phases=[Phase.generate, Phase.shrink],
            print_blob=False,
            suppress_health_check=list(HealthCheck),
            verbosity=Verbosity.quiet,
            report_multiple_bugs=False,
        )
        try:
            run_state_machine_as_test(seeded, settings=config)  # type: ignore[no-untyped-call, unused-ignore]  # typed in newer Hypothesis
        except ConformanceFailure as exc:
            self.result.failing = exc.findings
        except (Flaky, Unsatisfiable) as exc:
            interrupt = _interrupt(exc)
            if interrupt is not None:  # Hypothesis saw the run cut short mid-draw and called it flaky
                raise interrupt from None
            # stopped (read below): how Hypothesis may end a run whose examples are all rejected
            if self._lost is None and not self.result.cut:
                if isinstance(exc, Unsatisfiable):  # nothing else rejects every example
                    raise
                self.result.note = (
                    "the failing example did not fail again when replayed: the reproduction is "
                    "the smallest sequence that failed"
                )
        if self._lost is not None:
            raise self._lost
        if self.result.cut:
            self.result.note = (
                f"cut by the time budget after {self.result.examples} of {self.examples} examples "
                "(the last one cut short)"
            )
        self.result.requests = self.driver.steps - self._steps_at_start
        return self.result


def _interrupt(exc: BaseException) -> BaseException | None:
    """The Ctrl-C (`KeyboardInterrupt`) behind an error Hypothesis raised while handling it, if any."""
    seen: BaseException | None = exc.__context__
    while seen is not None:
        if not isinstance(seen, Exception):
            return seen
        seen = seen.__context__
    return None


def _rule_for(explorer: Explorer, kind: int) -> Any:
    def send(self: Any, data: st.DataObject) -> None:
        explorer.step(kind, data)

    send.__name__ = f"send_{kind:04X}"

    def allowed(self: Any) -> bool:
        return kind in getattr(self, "enabled", ()) and bool(explorer.eligible(kind))

    return rule(data=st.data())(precondition(allowed)(send))
