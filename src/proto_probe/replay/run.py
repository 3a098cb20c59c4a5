"""One replay: recordings in, a `findings.Report` out (the orchestration over plan, driver, compare).

Each file is planned from its own records (`plan.build_plan`); its connections are replayed in
order against the target, all files into one new session (one controller, like the recordings'
one controller each).  After the wire part, each file is checked by the rule engine as ``check``
would (its *old* findings) and so is the new session (its *new* findings).  The report holds:

- one REPLAY-DIFF finding per exchange that went otherwise than recorded (`compare`), saying
  when the new reply also breaks a rule; a difference on an exchange whose recorded reply broke
  a rule the target no longer breaks is "fixed" (a warning, not a failure);
- REPLAY-CONN: a connection the target closed while the recording went on (or the reverse, a
  warning), or a target that could no longer be reached (the replay stops there: ``aborted``);
- the new session's findings the recording did not have (regressions the diff may also show);
- ``changes``: fixed / still failing / new, like ``st replay``; ``skipped``: frames not sent.

The verdict judges the controller (the client's requests are the recording's, not the target's).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..capture.sources import file_kind, read_records
from ..check.findings import Finding, Report
from ..check.run import check_records
from ..errors import UsageError
from ..protocol.catalog import Profile, hexword
from ..trace.marks import Deliberate
from ..trace.messages import MessageReader
from ..trace.records import Record
from .compare import Changes, Difference, classify, compare_step
from .data import CONN_RULE, DIFF_RULE, ReplayData, ReplayRule, load_replay_data
from .driver import ConnResult, Driver, TargetLost, collector_paused
from .plan import UNKNOWN, ConnPlan, PlanOptions, Step, build_plan


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    files: tuple[str, ...]
    host: str
    port: int
    plan: PlanOptions = field(default_factory=PlanOptions)
    timeout: float | None = None  #: reply timeout (default the profile's)
    timing: str = "fast"  #: fast (as replies arrive) | recorded
    strict: bool = False


@dataclass
class ConnOutcome:
    """One recorded connection and its replay."""

    file: str
    plan: ConnPlan
    result: ConnResult | None = None  #: None when not replayed (aborted before, or nothing to send)
    findings: list[Finding] = field(default_factory=list)  #: its REPLAY-* findings

    @property
    def name(self) -> str:
        return f"{Path(self.file).name}#{self.plan.conn}"

    @property
    def skipped(self) -> list[Step]:
        return [s for s in self.plan.steps if s.skipped is not None]


@dataclass
class ReplayResult:
    report: Report
    rules: tuple[Any, ...]  #: the rules (replay's and the engine's) for the renderers
    connections: list[ConnOutcome]
    changes: Changes
    records: list[Record]  #: the new session
    aborted: str | None = None

    @property
    def exit_code(self) -> int:
        return 2 if self.aborted is not None else self.report.exit_code


Progress = Callable[[ConnOutcome], None]


def run_replay(options: ReplayOptions, profile: Profile, progress: Progress | None = None) -> ReplayResult:
    """Replay every file's connections against the target; see the module docstring."""
    data = load_replay_data(profile)
    timeout = profile.reply_timeout if options.timeout is None else options.timeout
    reader = MessageReader(profile)  #: one parse cache for the recordings and the new session
    planned: list[tuple[str, list[Record], list[ConnPlan]]] = []
    for path in options.files:
        records = list(read_records(path, profile))
        planned.append((path, records, build_plan(records, data, options.plan, timeout, reader)))
    driver = Driver(options.host, options.port, profile, timeout=timeout, timing=options.timing, reader=reader)
    outcomes: list[ConnOutcome] = []
    aborted: str | None = None
    replayed = 0
    with collector_paused():
        for path, _, plans in planned:
            for plan in plans:
                outcome = ConnOutcome(path, plan)
                outcomes.append(outcome)
                if aborted is not None or not any(s.skipped is None for s in plan.steps):
                    continue
                try:
                    outcome.result = driver.replay(plan)
                except TargetLost as exc:
                    if replayed == 0:
                        raise UsageError(str(exc)) from None  # unreachable from the start: usage, exit 2
                    aborted = f"{exc} (connection {plan.conn} of {path}); the rest of the replay was not run"
                    outcome.findings.append(_finding(data.rule(CONN_RULE), None, aborted, outcome, ()))
                    continue
                replayed += 1
                if progress is not None:
                    progress(outcome)
    driver.pairer.finish()
    # the rule engine's passes come after the wire part: reporting, not replay's cost per request
    old = [f for path, records, _ in planned for f in recorded_findings(path, records, profile, timeout)]
    recording = "replay"
    new_check, engine = check_records(driver.records, profile, recording=recording, reply_timeout=timeout)
    new = [f for f in new_check.findings if f.side == "controller"]
    changes = classify([f for f in old if f.side == "controller"], new)
    fixed_frames = _frames_by_file(old, changes.fixed)
    new_by_frame: dict[int, list[Finding]] = {}
    for f in changes.new:
        for n in f.frames:
            new_by_frame.setdefault(n, []).append(f)
    compared = failed = 0
    additions: dict[tuple[str, str], list[int]] = {}
    for outcome in outcomes:
        if outcome.result is None:
            continue
        result = outcome.result
        for step in outcome.plan.steps:
            if step.skipped is not None or step.seq not in result.seen:
                continue
            compared += 1
            for d in compare_step(
                step, result.seen.get(step.seq, UNKNOWN), result.extra.get(step.seq, ()), data.tolerance
            ):
                if d.severity == "warning" and d.changes and all(c.kind == "added" for c in d.changes):
                    frames = fixed_frames.get(outcome.file, {})
                    if step.seq in frames or step.recorded.seq in frames:
                        continue  # the recorded reply lacked a required field: that is the fix
                    for c in d.changes:
                        key = (hexword(d.command) if d.command is not None else "-", _path(c.path))
                        additions.setdefault(key, []).append(step.seq)
                    continue
                outcome.findings.append(_diff_finding(data, d, outcome, fixed_frames, new_by_frame))
        outcome.findings += _conn_findings(data, outcome)
        failed += sum(1 for f in outcome.findings if f.rule == DIFF_RULE and f.severity == "error")
    findings = [f for o in outcomes for f in o.findings]
    for (command, path_text), seqs in additions.items():
        findings.append(
            Finding(
                DIFF_RULE,
                "warning",
                command,
                f"{command} carries {path_text}, not in the recorded replies ({len(seqs)} replies): an "
                "addition the spec is silent on, an observation",
                tuple(seqs[:20]),
                None,
                side="controller",
            )
        )
    findings += [f for f in changes.new if f not in findings]
    report = Report("replay", f"{options.host}:{options.port}", profile.name, findings, strict=options.strict)
    report.judge = "controller"
    report.coverage.merge(engine.coverage)
    report.coverage.count_rule(DIFF_RULE, n=compared - failed)
    report.coverage.count_rule(DIFF_RULE, failed=True, n=failed)
    report.extra.update(
        recordings=list(options.files),
        timing=options.timing,
        connections=[_conn_json(o) for o in outcomes],
        changes=changes.to_json(),
        skipped=[
            {
                "recording": o.file,
                "frame": s.seq,
                "command": None if s.command is None else hexword(s.command),
                "why": s.skipped,
            }
            for o in outcomes
            for s in o.skipped
        ],
    )
    if aborted is not None:
        report.extra["aborted"] = aborted
    rules = (*data.rules, *engine.rules)
    return ReplayResult(report, rules, outcomes, changes, driver.records, aborted)


def recorded_findings(path: str, records: Sequence[Record], profile: Profile, timeout: float) -> list[Finding]:
    """The recording's own findings, as ``check`` finds them (a certify recording's marks applied):
    the *old* side of fixed / still failing / new."""
    deliberate: tuple[Deliberate, ...] = ()
    if file_kind(path) == "mcap":
        from ..recording.reader import read_deliberate

        deliberate = tuple(read_deliberate(path))
    checked, _ = check_records(records, profile, recording=path, reply_timeout=timeout, deliberate=deliberate)
    return checked.findings


def _path(path: tuple[str | int, ...]) -> str:
    from ..protocol.numeric import format_path

    return format_path(path) or "(payload)"


def _frames_by_file(old: Sequence[Finding], fixed: Sequence[Finding]) -> dict[str, dict[int, str]]:
    """recording -> frame -> rule, for the recorded findings whose (rule, command) is fixed."""
    keys = {(f.rule, f.command) for f in fixed}
    out: dict[str, dict[int, str]] = {}
    for f in old:
        if (f.rule, f.command) in keys:
            for n in f.frames:
                out.setdefault(f.recording or "", {}).setdefault(n, f.rule)
    return out


def _finding(
    rule: ReplayRule,
    command: int | None,
    message: str,
    o: ConnOutcome,
    frames: tuple[int, ...],
    *,
    severity: str | None = None,
    details: tuple[str, ...] = (),
) -> Finding:
    return Finding(
        rule.id,
        (severity or rule.severity),  # type: ignore[arg-type]
        None if command is None else hexword(command),
        message,
        frames,
        o.file,
        side=rule.side,
        details=details,
    )


def _diff_finding(
    data: ReplayData,
    d: Difference,
    o: ConnOutcome,
    fixed_frames: dict[str, dict[int, str]],
    new_by_frame: dict[int, list[Finding]],
) -> Finding:
    step = d.step
    frames = (step.seq,) if step.recorded.seq is None else (step.seq, step.recorded.seq)
    message = f"connection {o.plan.conn}, frame #{step.seq}: {d.message}"
    severity = d.severity
    fixed = fixed_frames.get(o.file, {})
    was = next((fixed[n] for n in frames if n in fixed), None)
    if was is not None:
        message += f" (the recorded reply broke {was}; fixed now)"
        severity = "warning"
    if d.now is not None and d.now.seq is not None:
        breaks = sorted({f.rule for f in new_by_frame.get(d.now.seq, ())})
        if breaks:
            message += f"; the new reply also breaks {', '.join(breaks)}"
    details = [str(c) for c in d.changes]
    if step.recorded.raw:
        details.append(f"recorded frame #{step.recorded.seq}: {step.recorded.raw.hex()}")
    if d.now is not None and d.now.raw:
        details.append(f"new frame #{d.now.seq} (replay session): {d.now.raw.hex()}")
    return _finding(data.rule(DIFF_RULE), d.command, message, o, frames, severity=severity, details=tuple(details))


def _conn_findings(data: ReplayData, o: ConnOutcome) -> list[Finding]:
    r, plan = o.result, o.plan
    assert r is not None
    rule = data.rule(CONN_RULE)
    if r.closed_after is not None and not plan.closed_by_controller:
        return [
            _finding(
                rule,
                None,
                f"connection {plan.conn}: the target closed it after frame #{r.closed_after}, before the client "
                f"ended its side (the recorded controller did not); {r.not_sent} recorded frame(s) not sent",
                o,
                (r.closed_after,),
            )
        ]
    if plan.closed_by_controller and r.closed_after is None:
        return [
            _finding(
                rule,
                None,
                f"connection {plan.conn}: the recorded controller closed it, the target kept it open",
                o,
                (),
                severity="warning",
            )
        ]
    return []


def _conn_json(o: ConnOutcome) -> dict[str, Any]:
    r = o.result
    return {
        "recording": o.file,
        "conn": o.plan.conn,
        "frames": len(o.plan.steps),
        "sent": 0 if r is None else r.sent,
        "skipped": len(o.skipped),
        "not_sent": (0 if r is None else r.not_sent),
        "replayed": r is not None,
        "differences": sum(1 for f in o.findings if f.severity == "error"),
    }
