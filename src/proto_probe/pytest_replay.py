"""The pytest plugin's replay items: ``pytest --proto-probe-replay FILE --proto-probe-target HOST:PORT``.

One item per recorded connection, in order.  The connections share one controller (a later
connection may rely on what an earlier one stored), so the first item runs the whole replay and
every item then judges its own connection: its REPLAY-* findings and the rule breaks the new
session shows on it that the recording did not.  A connection not replayed (the target was lost
before it, or it held nothing to send) is skipped with the reason.  Loaded by `pytest_plugin`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .check.findings import Finding
from .errors import UsageError


class ReplayRun:
    """The one replay of a pytest session, run by the first item that needs it."""

    def __init__(self, config: pytest.Config) -> None:
        from .commands.certify import parse_target
        from .protocol.catalog import DEFAULT_PROFILE, load_profile
        from .protocol.numeric import read_path
        from .replay.plan import PlanOptions, build_plan, parse_map
        from .replay.run import ReplayOptions

        o = config.getoption
        try:
            self.profile = load_profile(o("proto_probe_profile") or DEFAULT_PROFILE)
            host, port = parse_target(o("proto_probe_target")[0])
            plan = PlanOptions(
                map_conveyor=parse_map(o("proto_probe_map_conveyor") or [], "conveyor"),
                allow_motion=o("proto_probe_allow_motion"),
                ignore=tuple(read_path(p) for p in o("proto_probe_ignore") or ()),
            )
            files = tuple(o("proto_probe_replay"))
            self.options = ReplayOptions(
                files, host, port, plan, o("proto_probe_timeout"), strict=o("proto_probe_strict")
            )
            from .capture.sources import read_records
            from .replay.data import load_replay_data

            data = load_replay_data(self.profile)
            #: (file, connection number) of every recorded connection, for the items' names
            self.connections = [
                (f, p.conn) for f in files for p in build_plan(list(read_records(f, self.profile)), data, plan)
            ]
        except (UsageError, ValueError) as exc:
            raise pytest.UsageError(f"proto-probe: {exc}") from None
        self.record = o("proto_probe_record")
        self.result: Any = None

    def replayed(self) -> Any:
        if self.result is None:
            from .replay.run import run_replay

            try:
                self.result = run_replay(self.options, self.profile)
            except UsageError as exc:
                pytest.exit(f"proto-probe: {exc}", returncode=2)
            if self.record:
                from .recording.writer import McapWriter

                with McapWriter(self.record, self.profile, {"command": "replay"}) as writer:
                    for record in self.result.records:
                        writer.add(record)
        return self.result


class ReplayFailure(Exception):
    def __init__(self, findings: list[Finding]) -> None:
        super().__init__(f"{len(findings)} finding(s)")
        self.findings = findings


def replay_items(session: pytest.Session, run: ReplayRun) -> Iterator[pytest.Item]:
    parent = ReplayCollector.from_parent(session, name="proto-probe-replay")
    for file, conn in run.connections:
        yield ConnectionItem.from_parent(
            parent, name=f"replay[{Path(file).name}#{conn}]", run=run, file=file, conn=conn
        )


class ReplayCollector(pytest.Collector):
    def collect(self) -> Iterator[pytest.Item]:
        return iter(())


class ConnectionItem(pytest.Item):
    def __init__(self, *, run: ReplayRun, file: str, conn: int, **kw: Any) -> None:
        super().__init__(**kw)
        self.run, self.file, self.conn = run, file, conn

    def runtest(self) -> None:
        result = self.run.replayed()
        outcome = next(o for o in result.connections if o.file == self.file and o.plan.conn == self.conn)
        report = result.report
        failing = [f for f in outcome.findings if report.fails(f)]
        if outcome.result is not None:
            mine = {r.seq for r in result.records if r.conn == outcome.result.conn}
            failing += [f for f in result.changes.new if report.fails(f) and mine.intersection(f.frames)]
        elif not failing:
            pytest.skip(result.aborted or "nothing to send (every frame skipped)")
        if failing:
            raise ReplayFailure(failing)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, ReplayFailure):
            from .report.terminal import render_findings

            return render_findings(excinfo.value.findings)
        return str(super().repr_failure(excinfo))

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return Path(self.file), None, f"proto-probe {self.name}"
