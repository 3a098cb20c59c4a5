"""certify's time budget (``--max-time``): each phase stops between two units of work once it is
spent, the report says what was covered and what was cut, progress carries an estimate of what is
left, and the default run against a controller answering 300 ms late ends within the budget.

The budget's clock is the test's: it jumps past the deadline when a progress event says the run
got to a given point, so where the run stops does not depend on the machine's speed.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pytest

from proto_probe.certify.budget import Budget, left_for, per_unit
from proto_probe.certify.options import DEFAULT_MAX_TIME, CertifyOptions, RunEvent
from proto_probe.certify.run import Certification
from proto_probe.sim.server import running_sim
from proto_probe.sim.variation import Variation
from tests.helpers.cli import CliRunner


class JumpingClock:
    """Real time, plus whatever the test adds."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset


def run_until(tmp_path: Path, when: str, **options: Any) -> tuple[Certification, Any, list[RunEvent]]:
    """A run whose budget runs out at the first progress event whose message starts with ``when``."""
    clock, events = JumpingClock(), []

    def on_event(event: RunEvent) -> None:
        events.append(event)
        if event.kind == "progress" and event.message.startswith(when) and not clock.offset:
            clock.offset = 10 * options.get("max_time", 100.0)

    opts = CertifyOptions(seed=1, record=tmp_path / "run.mcap", max_time=100.0, **options)
    with Certification(opts, on_event=on_event, clock=clock) as cert:
        report = cert.run()
    return cert, report, events


def errors(report: Any) -> list[str]:
    return [f"{f.rule}: {f.message}" for f in report.findings if f.severity == "error"]


# -- the budget itself ------------------------------------------------------------------------------


def test_budget_arithmetic() -> None:
    now = [100.0]
    budget = Budget(30.0, lambda: now[0])
    assert budget.limited and budget.left() == 30.0 and not budget.spent(29.0) and budget.spent(30.0)
    now[0] = 125.0
    assert budget.left() == 5.0 and budget.elapsed() == 25.0 and budget.spent(5.0)
    now[0] = 200.0
    assert budget.left() == 0.0 and budget.spent()
    budget.cut_short("exploration", "3 of 100 examples run")
    assert budget.to_json() == {"max_time": 30.0, "elapsed": 100.0, "cut": {"exploration": "3 of 100 examples run"}}
    unbounded = Budget(None)
    assert not unbounded.limited and unbounded.left() == math.inf and not unbounded.spent(1e9)
    assert per_unit(3.0, 0, 0.5) == 0.5 and per_unit(3.0, 6) == 0.5
    assert left_for(10, 0.5) == 5.0 and left_for(10, 0.5, available=2.0) == 2.0 and left_for(-1, 0.5) == 0.0
    with pytest.raises(ValueError, match="positive"):
        Budget(0.0)


# -- each phase stops between units of work -----------------------------------------------------------


def test_exploration_stops_between_steps_and_the_report_says_how_far_it_got(tmp_path: Path) -> None:
    cert, report, events = run_until(tmp_path, "exploration: example 10 ", phases=("exploration", "robustness"))
    extra = report.extra
    assert extra["phases"]["exploration"]["status"] == "cut"
    assert extra["exploration"]["cut"] is True and extra["exploration"]["examples"] == 10
    assert extra["exploration"]["requests"] > 0 and "cut by the time budget" in extra["exploration"]["note"]
    assert extra["budget"]["cut"] == {"exploration": "10 of 100 examples run", "robustness": "not run"}
    assert extra["phases"]["robustness"]["status"] == "cut"
    assert {u.id: u.status for u in cert.units}["robustness"] == "skipped"
    assert errors(report) == [] and not cert.interrupted
    estimates = [e.left for e in events if e.kind == "progress" and e.message.startswith("exploration: example")]
    assert estimates and all(e is not None and 0 <= e <= 100.0 for e in estimates)


def test_robustness_stops_between_cases_and_still_reads_everything_back(tmp_path: Path) -> None:
    cert, report, _ = run_until(tmp_path, "robustness: case 10 ", phases=("robustness",))
    assert len(cert.robustness) == 10
    total = len(cert._robustness_runner().drawn()[0])
    assert report.extra["budget"]["cut"] == {"robustness": f"{total - 10} of {total} cases not run"}
    assert report.extra["phases"]["robustness"]["status"] == "cut"
    assert errors(report) == []


def test_scenarios_not_run_are_skipped_with_the_reason(tmp_path: Path) -> None:
    cert, report, _ = run_until(tmp_path, "scenario user-frame-calibration", phases=("scenarios",))
    units = {u.id: (u.status, u.reason) for u in cert.units}
    assert units["sweep"][0] == "pass" and units["user-frame-calibration"][0] == "pass"
    assert units["copy-clear"] == ("skipped", "not run: the time budget (--max-time) was spent")
    assert report.extra["phases"]["scenarios"]["status"] == "cut"
    assert report.extra["budget"]["cut"]["scenarios"].endswith("scenarios not run")


def test_the_default_budget_does_not_cut_the_built_in_sims_run(tmp_path: Path) -> None:
    options = CertifyOptions(seed=3, record=tmp_path / "r.mcap", examples=12, phases=("exploration",))
    assert options.max_time == DEFAULT_MAX_TIME
    with Certification(options) as cert:
        report = cert.run()
    assert report.extra["budget"] == {**report.extra["budget"], "max_time": DEFAULT_MAX_TIME, "cut": {}}
    assert report.extra["exploration"]["examples"] >= 12 and report.extra["exploration"]["cut"] is False


# -- the command line -------------------------------------------------------------------------------


def test_progress_shows_an_estimate_and_bad_budgets_are_usage_errors(cli: CliRunner, tmp_path: Path) -> None:
    proc = cli(
        "certify",
        "--seed",
        "1",
        "--phases",
        "exploration",
        "--examples",
        "20",
        "--max-time",
        "0",
        "--record",
        str(tmp_path / "r.mcap"),
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert "[exploration] exploration: example 10 of 20, " in proc.stderr and " s left (" in proc.stderr
    bad = cli("certify", "--max-time", "-1")
    assert bad.returncode == 2 and "--max-time" in bad.stderr and "Traceback" not in bad.stderr


# -- a slow controller -------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_default_run_against_a_controller_300_ms_late_ends_within_the_budget(tmp_path: Path) -> None:
    with running_sim(variation=Variation(latency=0.3)) as sim:
        options = CertifyOptions(target=(sim.host, sim.port), seed=1, record=tmp_path / "late.mcap")
        started = time.monotonic()
        with Certification(options) as cert:
            report = cert.run()
        took = time.monotonic() - started
    print(
        f"default run against a 300 ms-late sim: {took:.0f} s; {report.extra['phases']}; "
        f"exploration {report.extra['exploration']}"
    )
    assert took <= DEFAULT_MAX_TIME + 10 < 300
    assert errors(report) == [] and report.verdict == "pass"
    phases = report.extra["phases"]
    assert phases["scenarios"]["status"] == "done" and phases["robustness"]["status"] == "done"
    assert phases["exploration"]["status"] in ("done", "cut") and report.extra["exploration"]["examples"] >= 1
