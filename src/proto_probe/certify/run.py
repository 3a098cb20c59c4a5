"""``proto-probe certify``: drive a controller through the conformance suite, with evidence.

Phases, in order (``--phases`` picks some):

1. scenarios: the named workflows of ``conformance/<profile>/certify.yaml``, deterministic,
   each from the reset state: every request once, three-point calibration, clear and cancel,
   sensor calibration, range teaching with and without persisting, copy and clear, wait point,
   heartbeat keep-alive across an idle period longer than the controller's timeout;
2. exploration: a seeded Hypothesis state machine over every request (`certify_machine`);
3. robustness: malformed frames and invalid requests (`certify_robust`).

Everything sent and received is recorded to MCAP and fed, as it happens, to the shared rule
engine (the rules of ``check``) and to the expected-state model.  The core prints nothing: it
emits `RunEvent`s, and the CLI (or the pytest plugin) renders them.  `Certification` is a context
manager holding the connection, the recording, and (without a target) the built-in sim.

``--max-time`` bounds the run (`certify_budget`): each phase stops between two units of work once
the budget is spent, exploration leaves the robustness phase the time it is expected to need, and
the report says what was cut.  A reproduction is replayed whole.
"""

from __future__ import annotations

import contextlib
import os
import random
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal

from ..check.findings import Coverage, Finding, Report
from ..errors import UsageError
from ..protocol.catalog import Profile, hexword, load_profile
from ..wire.frame import payload_bytes
from .budget import Budget
from .client import Client, TargetUnreachable, TraceSink
from .driver import Driver, Sent, TargetLost
from .expected import ControllerModel
from .exploration import ExplorationResult, Explorer
from .gate import Gate
from .options import (
    BUILTIN_IDLE,
    BUILTIN_IDLE_TIMEOUT,
    PHASES,
    CertifyOptions,
    RunEvent,
    UnitResult,
    default_recording,
)
from .plan import Ids, Plan, Request, Scenario, build_request, load_plan
from .reproduction import ReproCase, Reproduction, case_of, read_reproduction, write_reproduction
from .results import FindingLog
from .robustness import CaseLog, Robustness


@contextlib.contextmanager
def hypothesis_storage(configured: str | None) -> Iterator[None]:
    """Hypothesis keeps caches in ``./.hypothesis``: certify runs in users' folders, so while it
    draws, that goes to a temporary folder, unless ``configured`` (HYPOTHESIS_STORAGE_DIRECTORY,
    which Hypothesis reads itself) says where."""
    if configured:
        yield
        return
    from hypothesis import configuration

    previous = getattr(configuration, "__hypothesis_home_directory", None)  # module global, not mangled
    with tempfile.TemporaryDirectory(prefix="proto-probe-hypothesis-") as folder:
        configuration.set_hypothesis_home_dir(folder)
        try:
            yield
        finally:
            configuration.set_hypothesis_home_dir(previous)


class Certification:
    """One certification run against one target; see the module docstring."""

    def __init__(
        self,
        options: CertifyOptions,
        *,
        on_event: Callable[[RunEvent], None] | None = None,
        stop: threading.Event | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.options = options
        self.profile: Profile = load_profile(options.profile)
        self.plan: Plan = load_plan(self.profile)
        self.on_event = on_event or (lambda event: None)
        self.stop = stop
        self.seed = options.seed if options.seed is not None else random.SystemRandom().randrange(2**32)
        self.record = options.record or default_recording()
        self.builtin = options.target is None
        self.units: list[UnitResult] = []
        self.exploration: ExplorationResult | None = None
        self.robustness: list[CaseLog] = []
        self.phase_status: dict[str, str] = {}
        self.phase_times: dict[str, dict[str, float]] = {}
        self._phase_start: tuple[float, int, int] | None = None  #: its clock, requests, records
        self.interrupted = False
        self.lost = ""
        self.reproduction_path: Path | None = None
        self.repro_cases: list[ReproCase] = []
        self._stack = contextlib.ExitStack()
        self._phase = ""
        self._announced: set[Any] = set()
        self._seen_mark = 0
        self._report: Report | None = None
        self._robustness: Robustness | None = None
        self._check_options()
        self.budget = Budget(options.max_time, clock)  #: ``clock``: what the budget is measured by
        #: where Hypothesis keeps its caches while exploration and robustness draw (None: a temporary folder)
        self.hypothesis_storage = os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY") or None

    def _check_options(self) -> None:
        ident = self.profile.settings.get("identity", {})
        robots, conveyors = ident.get("robot", {}), ident.get("conveyorID", {})
        o = self.options
        if not robots.get("minimum", 1) <= o.robot <= robots.get("maximum", 4):
            raise UsageError(f"--robot {o.robot} is out of range {robots.get('minimum', 1)}-{robots.get('maximum', 4)}")
        if not o.conveyors or len(set(o.conveyors)) != len(o.conveyors):
            raise UsageError("--conveyor ids must be given at least once and each only once")
        for c in o.conveyors:
            if not conveyors.get("minimum", 1) <= c <= conveyors.get("maximum", 9):
                raise UsageError(
                    f"--conveyor {c} is out of range {conveyors.get('minimum', 1)}-{conveyors.get('maximum', 9)}"
                )
        unknown = sorted(set(o.phases) - set(PHASES))
        if unknown:
            raise UsageError(f"unknown phase(s) {', '.join(unknown)}: expected {', '.join(PHASES)}")
        known = {s.id for s in self.plan.scenarios}
        bad = sorted(set(o.scenarios or ()) - known)
        if bad:
            raise UsageError(f"unknown scenario(s) {', '.join(bad)}: expected {', '.join(sorted(known))}")
        if o.examples < 1 or o.steps < 1:
            raise UsageError("--examples and --steps must be at least 1")
        if o.max_time is not None and not o.max_time > 0:
            raise UsageError(f"--max-time must be a positive number of seconds, got {o.max_time:g}")

    # -- setting up and tearing down ----------------------------------------------------------------

    def __enter__(self) -> Certification:
        try:
            self._open()
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _open(self) -> None:
        from ..check.engine import RuleEngine
        from ..recording.writer import McapWriter

        o = self.options
        timeout = o.timeout if o.timeout is not None else self.profile.reply_timeout
        hb_interval = o.heartbeat_interval
        if self.builtin:
            from ..sim.server import running_sim

            sim = self._stack.enter_context(running_sim(idle_timeout=BUILTIN_IDLE_TIMEOUT, profile=self.profile.name))
            host, port = sim.host, sim.port
            idle = o.idle if o.idle is not None else BUILTIN_IDLE
            if hb_interval is None:
                hb_interval = BUILTIN_IDLE_TIMEOUT / 3
        else:
            assert o.target is not None
            host, port = o.target
            idle = o.idle if o.idle is not None else float(self.profile.heartbeat.get("idle_timeout_s", 6.0)) + 1.0
        self.target = f"{host}:{port}"
        self.ids = Ids(o.robot, tuple(o.conveyors), idle)
        self.gate = Gate.for_profile(
            self.profile, o.robot, o.conveyors, allow_motion=o.allow_motion, read_only=self.plan.robustness.read_only
        )
        self.log = FindingLog(self.plan.rules)
        sink = self._sink = TraceSink()
        self.client = Client(
            host,
            port,
            self.profile,
            sink,
            timeout=timeout,
            rate=o.rate,
            heartbeat_interval=hb_interval,
            guard=self.gate.check,
            stop=self.stop,
        )
        try:
            self.client.connect()
        except TargetUnreachable as exc:
            raise UsageError(str(exc)) from None
        self._stack.callback(self.client.close)
        self.engine = RuleEngine(self.profile, recording=str(self.record), reply_timeout=timeout)
        writer = McapWriter(
            self.record, self.profile, {"command": "certify", "target": self.target, "seed": str(self.seed)}
        )
        self._stack.callback(writer.close)
        self._stack.callback(self.client.close)  # before the recording closes: its last records go in
        lock = threading.Lock()  # the client's records and our marks of deliberate ones share the writer

        def record(item: Any) -> None:
            with lock:
                writer.add(item)

        def mark(m: Any) -> None:
            with lock:
                writer.add_deliberate(time.time(), m)

        sink.attach([record, self._engine_feed])
        self.model = ControllerModel(self.plan.model, o.robot, o.conveyors)
        self.driver = Driver(
            self.plan,
            self.ids,
            self.gate,
            self.client,
            self.model,
            self.log,
            recording=str(self.record),
            progress=self._progress,
            on_mark=mark,
        )
        self._emit(
            "start", f"certify {self.target} profile {self.profile.name} seed {self.seed} recording {self.record}"
        )

    @property
    def _shared_ids(self) -> set[str]:
        return {r.id for r in self.engine.rules}

    def rules_info(self) -> list[Any]:
        """Every rule that judged this run (id, severity, section, description), for the reports."""
        return [*self.engine.rules, *self.plan.rules.values()]

    def _engine_feed(self, record: Any) -> None:
        found = self.engine.feed(record)
        if found:
            self.log.add(found, "engine")

    # -- events -------------------------------------------------------------------------------------

    def _emit(
        self, kind: Literal["start", "phase", "progress", "finding", "done"], message: str, left: float | None = None
    ) -> None:
        driver = getattr(self, "driver", None)
        self.on_event(RunEvent(kind, message, self._phase, driver.steps if driver else 0, len(self._announced), left))

    def _progress(self, message: str, left: float | None = None) -> None:
        """Announce the findings new since the last call, then the message (``left``: the
        estimate, in seconds, of what is left of the run)."""
        for f in self.log.since(self._seen_mark):
            key = self.log.key(f)
            if self._ours(f):
                continue  # a shared rule judging our own broken bytes: listed with the case, not announced
            if key not in self._announced:
                self._announced.add(key)
                self._emit("finding", f"{f.severity} {f.rule} {f.command or '-'}: {f.message}")
        self._seen_mark = self.log.mark()
        if message:
            self._emit("progress", message, left)

    # -- phases -------------------------------------------------------------------------------------

    def applicable(self, scenario: Scenario) -> str:
        """Why a scenario is skipped ('' when it runs)."""
        if scenario.motion and not self.options.allow_motion:
            return "moves the robot: needs --allow-motion"
        if scenario.conveyors > len(self.options.conveyors):
            return f"needs {scenario.conveyors} --conveyor ids"
        if self.options.scenarios is not None and scenario.id not in self.options.scenarios:
            return "not selected"
        if self.budget.spent():
            return "not run: the time budget (--max-time) was spent"
        return ""

    def run_scenario(self, scenario: Scenario) -> UnitResult:
        if self.phase_status.get("scenarios") != "running":
            self._start_phase("scenarios")
        why = self.applicable(scenario)
        if why:
            result = UnitResult(scenario.id, scenario.title, "skipped", why)
            self.units.append(result)
            if why.startswith("not run"):
                cut = sum(u.reason == why for u in self.units)
                self.budget.cut_short("scenarios", f"{cut} of {len(self.plan.scenarios)} scenarios not run")
            return result
        d = self.driver
        d.begin_unit(f"scenario {scenario.id}")
        mark = self.log.mark()
        d.reset()
        skipped = []
        for step in scenario.steps:
            if step.idle is not None:
                d.idle(float(step.idle if not isinstance(step.idle, str) else self.ids.idle))
                continue
            request = build_request(step, self.ids, self.profile)
            if request is None:
                skipped.append(f"{step.command:#06x} needs a second --conveyor")
                continue
            spec = self.profile.get(request.command)
            if spec is not None and spec.moves_robot and not self.options.allow_motion:
                skipped.append(f"{spec.hex} moves the robot")
                continue
            d.request(request, expect=step.expect)
        failing = self.failing(self.log.since(mark))
        result = UnitResult(
            scenario.id,
            scenario.title,
            "fail" if failing else "pass",
            "; ".join(f"skipped {s}" for s in skipped),
            failing,
        )
        if failing:
            self.repro_cases.append(case_of(f"scenario {scenario.id}", d.sent, failing))
        self.units.append(result)
        done = sum(u.id in self._scenario_ids for u in self.units)
        self._progress(f"scenario {scenario.id}: {result.status} ({done} of {len(self.plan.scenarios)})")
        return result

    @property
    def _scenario_ids(self) -> set[str]:
        return {s.id for s in self.plan.scenarios}

    def run_scenarios(self) -> list[UnitResult]:
        return [self.run_scenario(s) for s in self.plan.scenarios]

    def run_exploration(self) -> ExplorationResult:
        self._start_phase("exploration")
        o = self.options
        mark = self.log.mark()
        reserve = self._reserve()
        explorer = Explorer(
            self.driver,
            self.plan,
            examples=o.examples,
            steps=o.steps,
            seed=self.seed,
            allow_motion=o.allow_motion,
            strict=o.strict,
            shrink_time=o.shrink_time,
            progress=self._progress,
            budget=self.budget,
            reserve=reserve,
        )
        with hypothesis_storage(self.hypothesis_storage):
            self.exploration = result = explorer.run()
        if result.cut:
            self.budget.cut_short("exploration", f"{result.examples} of {o.examples} examples run")
        failing = self.failing(self.log.since(mark))
        if result.reproduction is not None and result.failing:
            self.repro_cases.append(case_of("exploration (shrunk)", result.reproduction, result.failing))
        self.units.append(
            UnitResult(
                "exploration",
                f"{result.examples} examples, seed {self.seed}",
                "fail" if failing else "pass",
                result.note,
                failing,
            )
        )
        self._progress(f"exploration: {result.examples} examples")
        return result

    def _robustness_runner(self) -> Robustness:
        if self._robustness is None:
            self._robustness = Robustness(
                self.driver, self.plan, self.gate, self.seed, progress=self._progress, budget=self.budget
            )
        return self._robustness

    def _reserve(self) -> Callable[[], float]:
        """The time the phases after exploration are expected to need, as it is measured."""
        if "robustness" not in self.options.phases or not self.budget.limited:
            return lambda: 0.0
        runner = self._robustness_runner()
        with hypothesis_storage(self.hypothesis_storage):  # the cases are drawn here
            planned = runner.planned_requests()
        return lambda: runner.estimate(planned)

    def run_robustness(self) -> list[CaseLog]:
        self._start_phase("robustness")
        mark = self.log.mark()
        runner = self._robustness_runner()
        if self.budget.spent():
            self.budget.cut_short("robustness", "not run")
            self.units.append(UnitResult("robustness", "not run", "skipped", "the time budget (--max-time) was spent"))
            return []
        try:
            with hypothesis_storage(self.hypothesis_storage):
                runner.run()
        finally:
            self.robustness = runner.log
        failing = self.failing(self.log.since(mark))
        if failing:
            self.repro_cases.append(case_of("robustness", self.driver.sent, failing))
        self.units.append(
            UnitResult("robustness", f"{len(runner.log)} cases", "fail" if failing else "pass", "", failing)
        )
        self._progress(f"robustness: {len(runner.log)} cases")
        return runner.log

    def run_reproduction(self, path: str | Path) -> list[UnitResult]:
        repro = read_reproduction(path)
        if repro.profile != self.profile.name:
            raise UsageError(f"{path} was made with profile {repro.profile}, not {self.profile.name} (give --profile)")
        for case in repro.cases:  # refuse before anything is sent
            for step in case.steps:
                if step.raw is not None:
                    self.gate.check_bytes(step.raw)
                elif step.command is not None:
                    self.gate.check(step.command, payload_bytes(step.payload))
        self._start_phase("reproduce")
        out = []
        for case in repro.cases:
            d = self.driver
            d.begin_unit(f"reproduce {case.name}")
            mark = self.log.mark()
            for step in case.steps:
                self._replay(step)
            failing = self.failing(self.log.since(mark))
            result = UnitResult(case.name, f"{len(case.steps)} steps", "fail" if failing else "pass", "", failing)
            self.units.append(result)
            out.append(result)
            self._progress(f"reproduce {case.name}: {result.status}")
        return out

    def _replay(self, step: Sent) -> None:
        d = self.driver
        if step.idle is not None:
            d.idle(step.idle)
        elif step.raw is not None:
            d.send_raw(step.raw, step.label)
            d.mark(step.label or "raw bytes", None)
        elif step.command is not None and step.invalid:
            d.send_invalid(step.command, step.payload)
            d.mark(f"{hexword(step.command)} breaking its schema", step.command)
        elif step.command is not None:
            d.request(Request(step.command, step.payload), expect=step.expect)

    def _start_phase(self, name: str) -> None:
        self._end_phase()
        self._phase = name
        self.phase_status[name] = "running"
        self._phase_start = (time.monotonic(), self.driver.steps, self._sink.count)
        self._emit("phase", name)

    def _end_phase(self) -> None:
        if self._phase_start is not None and self._phase in self.phase_status:
            t0, n0, r0 = self._phase_start
            self.phase_times[self._phase] = {
                "seconds": round(time.monotonic() - t0, 3),
                "requests": self.driver.steps - n0,
            }
            if self._sink.count > r0:  # the recording's first frame of the phase (the timeline marks it)
                self.phase_times[self._phase]["first_record"] = r0
        self._phase_start = None

    def _ours(self, f: Finding) -> bool:
        """A shared rule's finding about bytes certify broke on purpose (not the controller's)."""
        return (
            f.rule in self._shared_ids
            and f.rule not in self.plan.robustness.shared_rules_kept
            and bool(self.driver.deliberate.intersection(f.frames))
        )

    def failing(self, findings: list[Finding]) -> list[Finding]:
        """The findings that fail certify: the controller's (certify judges the controller only)."""
        out, seen = [], set()
        for f in findings:
            key = self.log.key(f)
            if self._ours(f) or f.side != "controller":
                continue
            if (self.options.strict or f.severity == "error") and key not in seen:
                seen.add(key)
                out.append(f)
        return out

    def run(self, reproduce: str | Path | None = None) -> Report:
        """Every selected phase (or a reproduction), stopping cleanly on Ctrl-C or a lost target."""
        try:
            if reproduce is not None:
                self.run_reproduction(reproduce)
            for phase in PHASES:
                if reproduce is not None or phase not in self.options.phases:
                    continue
                getattr(self, f"run_{phase}")()
                self.phase_status[phase] = "cut" if phase in self.budget.cut else "done"
        except KeyboardInterrupt:
            self.interrupted = True
            self._mark_running("interrupted")
        except TargetLost as exc:
            self.lost = str(exc)
            self._mark_running("target lost")
        return self.report()

    def _mark_running(self, status: str) -> None:
        for name, value in self.phase_status.items():
            if value == "running":
                self.phase_status[name] = status

    # -- the report ---------------------------------------------------------------------------------

    def report(self) -> Report:
        if self._report is not None:
            return self._report
        self._end_phase()
        self.driver.mark("certify", None)  # anything deliberate not marked with its case yet
        self.log.add(self.driver.check_heartbeats(), "certify")
        self.log.add(self.engine.finish(), "engine")
        findings, aside = self.log.roll_up(frozenset(self.driver.deliberate), self.plan.robustness.shared_rules_kept)
        coverage = Coverage()
        coverage.merge(self.engine.coverage)
        for f in aside:  # failures about our own broken bytes are not the controller's
            counts = coverage.rules.get(f.rule)
            if counts is not None and counts.get("failed", 0) > 0:
                counts["failed"] -= 1
        coverage.merge(self.driver.coverage)
        for rule in self.plan.rules:
            coverage.rules.setdefault(rule, {"checked": 0, "failed": 0})
        for name, checks in self.model.checks.items():
            coverage.count_rule(name, n=checks)
        for entry in self.robustness:
            entry_frames = set(entry.frames)
            entry.findings += sorted({f"{f.rule} (our own bytes)" for f in aside if entry_frames & set(f.frames)})
        report = Report(
            "certify",
            self.target,
            self.profile.name,
            findings,
            coverage,
            self.seed,
            self.options.strict,
            judge="controller",
        )
        report.extra.update(self._extra())
        report.extra["verdicts"] = {self.profile.name: report.verdict}
        if report.failing and self.repro_cases:
            path = self.options.reproduction or self.record.with_suffix(".repro.json")
            o = self.options
            write_reproduction(
                path,
                Reproduction(
                    self.profile.name,
                    self.seed,
                    self.target,
                    {
                        "robot": o.robot,
                        "conveyors": list(o.conveyors),
                        "allow_motion": o.allow_motion,
                        "timeout": self.client.timeout,
                        "strict": o.strict,
                    },
                    tuple(self.repro_cases),
                ),
            )
            self.reproduction_path = path
            report.extra["reproduction"] = str(path)
        self._report = report
        self._phase = "done"
        self._emit("done", f"verdict {report.verdict}")
        return report

    def _extra(self) -> dict[str, Any]:
        o = self.options
        extra: dict[str, Any] = {
            "recording": str(self.record),
            "builtin_sim": self.builtin,
            "options": {
                "robot": o.robot,
                "conveyors": list(o.conveyors),
                "allow_motion": o.allow_motion,
                "examples": o.examples,
                "steps": o.steps,
                "timeout": self.client.timeout,
                "rate": o.rate,
                "idle": self.ids.idle,
                "max_time": o.max_time,
            },
            "phases": {
                name: {"status": status, **self.phase_times.get(name, {})} for name, status in self.phase_status.items()
            },
            "units": [u.to_json() for u in self.units],
            "requests": self.driver.steps,
            "budget": self.budget.to_json(),
        }
        if self.exploration is not None:
            e = self.exploration
            extra["exploration"] = {"examples": e.examples, "requests": e.requests, "cut": e.cut, "note": e.note}
        if self.robustness:
            extra["robustness"] = [c.to_json() for c in self.robustness]
        if self.driver.quarantined:
            extra["quarantined"] = sorted(self.driver.quarantined.values())
        if self.interrupted:
            extra["interrupted"] = True
        if self.lost:
            extra["target_lost"] = self.lost
        return extra
