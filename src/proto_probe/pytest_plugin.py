"""pytest plugin: ``pytest --proto-probe-target HOST:PORT`` certifies a controller as test items.

Registered as the ``pytest11`` entry point ``proto_probe``, so it is loaded into every pytest run
where proto-probe is installed: without ``--proto-probe-target`` it does nothing at all.

With it, the run gets one item per named scenario of the profile's certification plan, one for
exploration and one for robustness (run in that order, on one connection), then one item per
rule group (FRAME, REQUEST, REPLY, PAIR, WF, STATE, HEARTBEAT, CONN, MODEL, ROBUST, SCENARIO),
which judges the findings of the whole session.  A failure lists its findings with their
evidence (the recording and its frame numbers); pytest's own ``--junitxml`` reports the items.

With ``--proto-probe-replay FILE`` as well, the items are a replay instead: one per recorded
connection (`pytest_replay`, docs/replay.md).

Errors as the command line has them (`errors`): a usage or input error stops the session with
one line, a bad option as pytest's usage error, one found on connecting (an unreachable target)
with exit 2; a bug of ours is an error of the item, with pytest's traceback as for any test.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .check.findings import Finding
from .errors import InputError, NotConformant, UsageError
from .report.terminal import render_findings

_RUN = pytest.StashKey["_Run"]()
GROUP_ORDER = ("FRAME", "REQUEST", "REPLY", "PAIR", "WF", "STATE", "HEARTBEAT", "CONN", "MODEL", "ROBUST", "SCENARIO")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("proto-probe", "certify a controller (proto-probe certify as test items)")
    group.addoption(
        "--proto-probe-target",
        metavar="HOST:PORT",
        default=None,
        help="certify the controller at HOST:PORT (nothing happens without this option)",
    )
    group.addoption("--proto-probe-profile", metavar="P", default=None, help="firmware profile (default rtl-22.07)")
    group.addoption("--proto-probe-seed", metavar="N", type=int, default=None, help="exploration seed")
    group.addoption("--proto-probe-examples", metavar="N", type=int, default=None, help="exploration examples")
    group.addoption(
        "--proto-probe-conveyor",
        metavar="ID",
        type=int,
        action="append",
        default=None,
        help="a conveyor id certify may touch (repeatable; default 8 and 9)",
    )
    group.addoption("--proto-probe-robot", metavar="N", type=int, default=1, help="the robot certify may touch")
    group.addoption(
        "--proto-probe-allow-motion",
        action="store_true",
        default=False,
        help="also send the commands that move the robot",
    )
    group.addoption("--proto-probe-strict", action="store_true", default=False, help="warnings fail too")
    group.addoption("--proto-probe-record", metavar="F.mcap", default=None, help="the recording of the session")
    group.addoption("--proto-probe-timeout", metavar="S", type=float, default=None, help="per-request timeout")
    group.addoption(
        "--proto-probe-idle", metavar="S", type=float, default=None, help="the keep-alive scenario's idle period"
    )
    group.addoption(
        "--proto-probe-max-time",
        metavar="S",
        type=float,
        default=None,
        help="the certification's time budget (default certify's; 0: no limit)",
    )
    group.addoption(
        "--proto-probe-replay",
        metavar="FILE",
        action="append",
        default=None,
        help="replay this recording against --proto-probe-target instead of certifying: one item per "
        "recorded connection (repeatable)",
    )
    group.addoption(
        "--proto-probe-ignore", metavar="PATH", action="append", default=None, help="replay: a reply field not compared"
    )
    group.addoption(
        "--proto-probe-map-conveyor", metavar="A=B", action="append", default=None, help="replay: send conveyor A as B"
    )


def pytest_report_header(config: pytest.Config) -> list[str]:
    target = config.getoption("proto_probe_target")
    if target is not None and config.getoption("proto_probe_replay"):
        return [f"proto-probe: replaying {', '.join(config.getoption('proto_probe_replay'))} against {target}"]
    return [] if target is None else [f"proto-probe: certifying {target}"]


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    target = config.getoption("proto_probe_target")
    if target is None:
        return
    if config.getoption("proto_probe_replay"):
        from .pytest_replay import ReplayRun, replay_items

        items.extend(replay_items(session, ReplayRun(config)))
        return
    run = _Run(config)
    config.stash[_RUN] = run
    items.extend(CertifyCollector.from_parent(session, name="proto-probe", run=run).collect())


def pytest_unconfigure(config: pytest.Config) -> None:
    run = config.stash.get(_RUN, None)
    if run is not None:
        run.close()


class _Run:
    """The one certification of a pytest session, opened by the first item that needs it."""

    def __init__(self, config: pytest.Config) -> None:
        from .certify.options import DEFAULT_EXAMPLES, DEFAULT_MAX_TIME, CertifyOptions
        from .certify.plan import load_plan
        from .commands.certify import parse_target
        from .protocol.catalog import DEFAULT_PROFILE, load_profile

        o = config.getoption
        try:
            profile = load_profile(o("proto_probe_profile") or DEFAULT_PROFILE)
            self.options = CertifyOptions(
                target=parse_target(o("proto_probe_target")),
                profile=profile.name,
                seed=o("proto_probe_seed"),
                examples=o("proto_probe_examples") or DEFAULT_EXAMPLES,
                robot=o("proto_probe_robot"),
                conveyors=tuple(o("proto_probe_conveyor") or (8, 9)),
                allow_motion=o("proto_probe_allow_motion"),
                strict=o("proto_probe_strict"),
                timeout=o("proto_probe_timeout"),
                idle=o("proto_probe_idle"),
                record=Path(o("proto_probe_record")) if o("proto_probe_record") else None,
                max_time=_max_time(o("proto_probe_max_time"), DEFAULT_MAX_TIME),
            )
            self.plan = load_plan(profile)
        except (UsageError, InputError) as exc:
            raise pytest.UsageError(f"proto-probe: {exc}") from None
        self.cert: Any = None
        self._closer: Any = None

    def certification(self) -> Any:
        if self.cert is None:
            from .certify.run import Certification

            try:
                cert = Certification(self.options)
                self.cert = cert.__enter__()
            except (UsageError, InputError) as exc:
                pytest.exit(f"proto-probe: {exc}", returncode=exc.exit_code)
            self._closer = cert
        return self.cert

    def close(self) -> None:
        if self._closer is not None:
            self._closer.__exit__(None, None, None)
            self._closer = self.cert = None


class CertifyFailure(NotConformant):
    """Findings that fail a pytest item (not an error: pytest reports them as the item's failure)."""

    def __init__(self, findings: list[Finding]) -> None:
        super().__init__(f"{len(findings)} finding(s)")
        self.findings = findings


class CertifyCollector(pytest.Collector):
    def __init__(self, *, run: _Run, **kw: Any) -> None:
        super().__init__(**kw)
        self.run = run

    def collect(self) -> Iterator[pytest.Item]:
        for scenario in self.run.plan.scenarios:
            yield PhaseItem.from_parent(self, name=f"scenario[{scenario.id}]", run=self.run, scenario=scenario.id)
        for phase in ("exploration", "robustness"):
            yield PhaseItem.from_parent(self, name=phase, run=self.run, phase=phase)
        for group in GROUP_ORDER:
            yield RuleGroupItem.from_parent(self, name=f"rules[{group}]", run=self.run, group=group)


class _CertifyItem(pytest.Item):
    def __init__(self, *, run: _Run, **kw: Any) -> None:
        super().__init__(**kw)
        self.run = run

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, CertifyFailure):
            return render_findings(excinfo.value.findings)
        return str(super().repr_failure(excinfo))

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.run.plan.profile.data_file("certify.yaml"), None, f"proto-probe {self.name}"


class PhaseItem(_CertifyItem):
    def __init__(self, *, scenario: str | None = None, phase: str | None = None, **kw: Any) -> None:
        super().__init__(**kw)
        self.scenario = scenario
        self.phase = phase

    def runtest(self) -> None:
        cert = self.run.certification()
        if self.scenario is not None:
            scenario = next(s for s in cert.plan.scenarios if s.id == self.scenario)
            result = cert.run_scenario(scenario)
            if result.status == "skipped":
                pytest.skip(result.reason)
            if result.findings:
                raise CertifyFailure(result.findings)
            return
        mark = cert.log.mark()
        getattr(cert, f"run_{self.phase}")()
        cert.phase_status[self.phase] = "done"
        failing = cert.failing(cert.log.since(mark))
        if failing:
            raise CertifyFailure(failing)


class RuleGroupItem(_CertifyItem):
    def __init__(self, *, group: str, **kw: Any) -> None:
        super().__init__(**kw)
        self.group = group

    def runtest(self) -> None:
        report = self.run.certification().report()
        failing = [f for f in report.failing if f.rule.split("-", 1)[0] == self.group]
        if failing:
            raise CertifyFailure(failing)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.run.plan.profile.data_file("rules.yaml"), None, f"proto-probe {self.name}"


def _max_time(value: float | None, default: float) -> float | None:
    if value is None:
        return default
    if value < 0:
        raise UsageError(f"--proto-probe-max-time must be seconds >= 0, got {value:g}")
    return value or None
