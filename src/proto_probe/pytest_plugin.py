"""pytest plugin: ``pytest --proto-probe-target HOST:PORT`` certifies a controller as test items.

Registered as the ``pytest11`` entry point ``proto_probe``, so it is loaded into every pytest run
where proto-probe is installed: without ``--proto-probe-target`` or ``--proto-probe-check`` it does
nothing at all.

With it, the run gets one item per named scenario of the profile's certification plan, one for
exploration and one for robustness (run in that order, on one connection), then one item per
rule group (FRAME, REQUEST, REPLY, PAIR, WF, STATE, HEARTBEAT, CONN, MODEL, ROBUST, SCENARIO),
which judges the findings of the whole session.  A failure lists its findings with their
evidence (the recording and its frame numbers); pytest's own ``--junitxml`` reports the items.

``--proto-probe-target`` may be given for several controllers: one certification each, its items
under a collector of its own (``proto-probe-HOST:PORT``; with one target it stays ``proto-probe``),
each item carrying the target, the worker and the host in its ``user_properties`` (properties of the
JUnit test case).  Under pytest-xdist (``-n N``, ``--tx ssh=...``) the items of one controller must
run on one worker, in order: they share one session, and a controller talks to one client at a time.
Each is marked ``xdist_group`` by its target, and the ``load`` and ``worksteal`` distributions
(``-n N`` alone means ``load``) become ``loadgroup``, which sends a group to one worker; ``loadscope``
and ``loadfile`` keep a collector on one worker already; ``each`` would certify every controller from
every worker at once and is refused.

With ``--proto-probe-replay FILE`` as well, the items are a replay instead: one per recorded
connection (`pytest_replay`, docs/replay.md).  ``--proto-probe-check DIR_OR_GLOB`` adds one item per
recording or capture file, checked as ``proto-probe check`` does, with a JSON summary of the whole
run (`pytest_check`).

Errors as the command line has them (`errors`): a usage or input error stops the session with
one line, a bad option as pytest's usage error, one found on connecting (an unreachable target)
with exit 2; a bug of ours is an error of the item, with pytest's traceback as for any test.
"""

from __future__ import annotations

import platform
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest

from .check.findings import JUDGES, Finding
from .errors import InputError, NotConformant, UsageError
from .report.terminal import render_findings

_RUNS = pytest.StashKey[list["_Run"]]()
GROUP_ORDER = ("FRAME", "REQUEST", "REPLY", "PAIR", "WF", "STATE", "HEARTBEAT", "CONN", "MODEL", "ROBUST", "SCENARIO")
#: xdist distributions that keep a group of items on one worker: ``loadgroup`` by the xdist_group mark,
#: ``loadscope`` and ``loadfile`` by collector (each target has its own); ``no``: no xdist at all
_ONE_WORKER_PER_GROUP = ("no", "loadgroup", "loadscope", "loadfile")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("proto-probe", "certify a controller (proto-probe certify as test items)")
    group.addoption(
        "--proto-probe-target",
        metavar="HOST:PORT",
        action="append",
        default=None,
        help="certify the controller at HOST:PORT (repeatable: one certification per controller, each on "
        "one worker under xdist); nothing happens without this option or --proto-probe-check",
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
    group.addoption(
        "--proto-probe-check",
        metavar="DIR_OR_GLOB",
        action="append",
        default=None,
        help="check every recording and capture (.mcap, .pcap, .pcapng, by content) in a directory, matching a "
        "glob or named: one item per file (repeatable)",
    )
    group.addoption(
        "--proto-probe-summary",
        metavar="F.json",
        default=None,
        help="check: write the verdicts per file and in total as JSON (also under xdist)",
    )
    group.addoption(
        "--proto-probe-judge",
        choices=JUDGES,
        default="both",
        help="check: whose findings fail a file: controller, client or both (default)",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Options checked once, before any worker starts; xdist told to keep a controller on one worker."""
    config.addinivalue_line("markers", "xdist_group(name): pytest-xdist's loadgroup runs a group on one worker")
    targets = _targets(config)
    if config.getoption("proto_probe_summary") and not config.getoption("proto_probe_check"):
        raise pytest.UsageError("proto-probe: --proto-probe-summary is the summary of --proto-probe-check's files")
    if config.getoption("proto_probe_check"):
        from .pytest_check import CheckSession

        try:
            session = CheckSession(config)
        except UsageError as exc:
            raise pytest.UsageError(f"proto-probe: {exc}") from None
        config.pluginmanager.register(session, "proto-probe-check")
    if not targets:
        return
    if len(targets) > 1 and config.getoption("proto_probe_replay"):
        raise pytest.UsageError("proto-probe: --proto-probe-replay takes one --proto-probe-target")
    if hasattr(config, "workerinput"):  # an xdist worker: it names each item's group, the controller schedules
        config.option.loadgroup = True  # (xdist sets it from the command line's --dist alone)
        return
    dist = getattr(config.option, "dist", "no")  # pytest-xdist's option, when it is installed
    if dist == "each":
        raise pytest.UsageError(
            "proto-probe: --dist each would certify every controller from every worker at once; "
            "use --dist loadgroup (what -n N becomes with --proto-probe-target)"
        )
    if dist not in _ONE_WORKER_PER_GROUP:
        config.option.dist = "loadgroup"


def _targets(config: pytest.Config) -> list[str]:
    """The ``--proto-probe-target`` values, each well-formed and given once (pytest's usage error otherwise)."""
    from .commands.certify import parse_target

    targets: list[str] = config.getoption("proto_probe_target") or []
    try:
        for target in targets:
            parse_target(target)
    except UsageError as exc:
        raise pytest.UsageError(f"proto-probe: {exc}") from None
    twice = sorted({t for t in targets if targets.count(t) > 1})
    if twice:
        raise pytest.UsageError(f"proto-probe: --proto-probe-target {twice[0]} is given twice")
    return targets


def pytest_report_header(config: pytest.Config) -> list[str]:
    targets = config.getoption("proto_probe_target")
    if not targets:
        return []
    if config.getoption("proto_probe_replay"):
        return [f"proto-probe: replaying {', '.join(config.getoption('proto_probe_replay'))} against {targets[0]}"]
    dist = getattr(config.option, "dist", "no")
    how = "" if dist == "no" else f" (each on one worker: --dist {dist})"
    return [f"proto-probe: certifying {', '.join(targets)}{how}"]


@pytest.hookimpl(tryfirst=True)  # before xdist's own (before 3.9 it named the groups there)
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    targets = config.getoption("proto_probe_target")
    if not targets:
        return
    if config.getoption("proto_probe_replay"):
        from .pytest_replay import ReplayRun, replay_items

        items.extend(_grouped(replay_items(session, ReplayRun(config)), targets[0]))
        return
    runs = config.stash[_RUNS] = [_Run(config, target, several=len(targets) > 1) for target in targets]
    for run in runs:
        name = f"proto-probe-{run.target}" if len(runs) > 1 else "proto-probe"
        # nodeid given: the session's own is empty, and the ids would start with "::"
        collector = CertifyCollector.from_parent(session, name=name, nodeid=name, run=run)
        items.extend(_grouped(collector.collect(), run.target))


def _grouped(items: Iterable[pytest.Item], target: str) -> Iterator[pytest.Item]:
    """The items of one controller, marked to run on one worker (xdist's loadgroup), with the target's properties."""
    from .pytest_check import worker_id

    for item in items:
        item.add_marker(pytest.mark.xdist_group(name=target))
        item.user_properties += [
            ("proto-probe-target", target),
            ("proto-probe-worker", worker_id(item.config)),
            ("proto-probe-host", platform.node()),
        ]
        yield item


def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> None:
    """A controller's session ends with its last item, before the worker goes on to another controller."""
    if isinstance(item, _CertifyItem) and getattr(nextitem, "run", None) is not item.run:
        item.run.close()


def pytest_unconfigure(config: pytest.Config) -> None:
    for run in config.stash.get(_RUNS, []):
        run.close()


class _Run:
    """The certification of one controller in a pytest session, opened by the first item that needs it.

    ``several``: one of several controllers: its recording is named after it.  A controller that
    cannot be reached stops the session (exit 2) when it is the only one and no xdist worker runs
    it; otherwise it fails its own items (a worker cannot stop the run: xdist takes that for a crash).
    """

    def __init__(self, config: pytest.Config, target: str, *, several: bool = False) -> None:
        from .certify.options import DEFAULT_EXAMPLES, DEFAULT_MAX_TIME, CertifyOptions, default_recording
        from .certify.plan import load_plan
        from .commands.certify import parse_target
        from .protocol.catalog import DEFAULT_PROFILE, load_profile

        o = config.getoption
        self.target, self.several = target, several
        self.stops_session = not several and not hasattr(config, "workerinput")
        record = Path(o("proto_probe_record")) if o("proto_probe_record") else None
        if several:  # workers start at the same second: the default name would be the same file
            record = _per_target(record or default_recording(), target)
        try:
            profile = load_profile(o("proto_probe_profile") or DEFAULT_PROFILE)
            self.options = CertifyOptions(
                target=parse_target(target),
                profile=profile.name,
                seed=o("proto_probe_seed"),
                examples=o("proto_probe_examples") or DEFAULT_EXAMPLES,
                robot=o("proto_probe_robot"),
                conveyors=tuple(o("proto_probe_conveyor") or (8, 9)),
                allow_motion=o("proto_probe_allow_motion"),
                strict=o("proto_probe_strict"),
                timeout=o("proto_probe_timeout"),
                idle=o("proto_probe_idle"),
                record=record,
                max_time=_max_time(o("proto_probe_max_time"), DEFAULT_MAX_TIME),
            )
            self.plan = load_plan(profile)
        except (UsageError, InputError) as exc:
            raise pytest.UsageError(f"proto-probe: {exc}") from None
        self.cert: Any = None
        self._closer: Any = None
        self.closed = False
        self.failed = ""  #: why the controller could not be certified (when its items fail with it)

    def certification(self) -> Any:
        if self.failed:
            raise TargetFailure(self.failed)
        if self.closed:  # a new session would judge only what came after: a wrong verdict
            raise TargetFailure(f"the certification of {self.target} ended before this item: its items run in order")
        if self.cert is None:
            from .certify.run import Certification

            try:
                cert = Certification(self.options)
                self.cert = cert.__enter__()
            except (UsageError, InputError) as exc:
                if self.stops_session:
                    pytest.exit(f"proto-probe: {exc}", returncode=exc.exit_code)
                self.failed = f"proto-probe: {exc}"
                raise TargetFailure(self.failed) from None
            self._closer = cert
        return self.cert

    def close(self) -> None:
        if self._closer is not None:
            self._closer.__exit__(None, None, None)
            self._closer = self.cert = None
            self.closed = True


def _per_target(path: Path, target: str) -> Path:
    """``site.mcap`` for target ``10.0.0.5:6001``: ``site-10.0.0.5-6001.mcap``."""
    name = re.sub(r"[^A-Za-z0-9.-]+", "-", target).strip("-")
    return path.with_name(f"{path.stem}-{name}{path.suffix}")


class TargetFailure(Exception):
    """A controller that cannot be certified (unreachable, refused): each of its items fails with it."""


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
        if isinstance(excinfo.value, TargetFailure):
            return str(excinfo.value)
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
