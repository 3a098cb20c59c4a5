"""The pytest plugin's check items: ``pytest --proto-probe-check DIR_OR_GLOB``, one item per file.

Every recording and capture found (a directory is searched recursively, a glob expanded; MCAP, pcap
and pcapng told apart by content, as ``proto-probe check`` does, so other files are left out; a file
named outright is always an item) is one item, checked on its own by `check.files.check_files`: a
file's findings never depend on another file, so the items may run anywhere, ``pytest -n N`` over
workers, ``--tx ssh=...`` over hosts.  An item fails when its file's verdict fails (with
``--proto-probe-strict`` and ``--proto-probe-judge`` as check's ``--strict`` and ``--judge``) and shows
the findings with their evidence; an unreadable file fails with its one line.

Each item leaves its verdict in its report's ``user_properties`` (``proto-probe-*``, plain values:
pytest's JUnit writes them as properties of the test case, and xdist carries them from a worker to
the controller process); `CheckSession`, a plugin registered by `pytest_plugin` for the run, gathers
them where the run is reported (the one process without xdist, the controller with it) into the
summary ``--proto-probe-summary F.json`` writes: each file's verdict and the total.  Loaded by
`pytest_plugin`.
"""

from __future__ import annotations

import glob
import json
import os
import platform
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from . import __version__
from .check.findings import Finding, Judge
from .errors import UsageError
from .protocol.catalog import DEFAULT_PROFILE, Profile, load_profile

_PREFIX = "proto-probe-"


def capture_files(patterns: list[str]) -> list[str]:
    """The files of ``--proto-probe-check`` patterns, in a stable order (every worker collects the same items).

    A directory gives every recording and capture under it, a glob every one it matches, a file
    itself; each file once (the first name it was found by).  UsageError when a pattern names
    nothing at all.
    """
    found: dict[str, str] = {}
    for pattern in patterns:
        path = Path(pattern)
        if path.is_file():
            names = [pattern]
        elif path.is_dir():
            names = [str(p) for p in sorted(path.rglob("*")) if _is_capture(p)]
        else:
            matches = sorted(glob.glob(pattern, recursive=True))
            if not matches:
                raise UsageError(f"--proto-probe-check {pattern}: no such file or directory, and no file matches it")
            names = [m for m in matches if _is_capture(Path(m))]
        for name in names:
            found.setdefault(os.path.realpath(name), name)
    return list(found.values())


def _is_capture(path: Path) -> bool:
    from .capture.sources import file_kind

    if not path.is_file():
        return False
    try:
        file_kind(path)
    except UsageError:
        return False
    return True


def worker_id(config: pytest.Config) -> str:
    """The xdist worker running the items (``gw0``, ...), ``main`` without xdist."""
    workerinput: dict[str, Any] = getattr(config, "workerinput", {})  # set by xdist in its workers
    return str(workerinput.get("workerid", "main"))


class CheckSession:
    """The check items of a pytest run and their summary (a pytest plugin object, registered for the run)."""

    def __init__(self, config: pytest.Config) -> None:
        o = config.getoption
        self.config = config
        self.patterns: list[str] = o("proto_probe_check")
        self.profile: Profile = load_profile(o("proto_probe_profile") or DEFAULT_PROFILE)
        self.strict: bool = o("proto_probe_strict")
        self.judge: Judge = o("proto_probe_judge")
        self.timeout: float | None = o("proto_probe_timeout")
        self.summary_path: str | None = o("proto_probe_summary")
        if self.summary_path is not None and not Path(self.summary_path).resolve().parent.is_dir():
            raise UsageError(f"cannot write {self.summary_path}: no such directory")
        self.files = capture_files(self.patterns)  # a pattern naming nothing fails here, before any worker starts
        self.results: dict[str, dict[str, Any]] = {}  #: file -> what its item reported

    # -- collection ------------------------------------------------------------------------------------

    def pytest_report_header(self) -> list[str]:
        return [f"proto-probe: checking {len(self.files)} file(s) of {', '.join(self.patterns)}"]

    def pytest_collection_modifyitems(self, session: pytest.Session, items: list[pytest.Item]) -> None:
        # nodeid given: the session's own is empty, and the ids would start with "::"
        parent = CheckCollector.from_parent(session, name="proto-probe-check", nodeid="proto-probe-check")
        items.extend(CheckItem.from_parent(parent, name=f"check[{f}]", run=self, file=f) for f in self.files)

    # -- the summary, where the run is reported ------------------------------------------------------------

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if report.when != "call":
            return
        props = {str(k): v for k, v in report.user_properties if str(k).startswith(_PREFIX)}
        file = props.get(_PREFIX + "file")
        if file is None:
            return
        entry = {k[len(_PREFIX) :]: v for k, v in props.items()}
        entry.setdefault("verdict", "error")  # the item raised before its verdict (a bug of ours: its traceback)
        entry["outcome"] = report.outcome
        entry["duration"] = round(report.duration, 3)
        self.results[str(file)] = entry

    def summary(self) -> dict[str, Any]:
        """The run's verdicts: one entry per file checked (by name), and the total."""
        files = [self.results[f] for f in sorted(self.results)]
        count = {v: sum(1 for e in files if e["verdict"] == v) for v in ("pass", "fail", "error")}
        total: dict[str, Any] = {
            "files": len(files),
            **count,
            "records": sum(int(e.get("records", 0)) for e in files),
            "errors": sum(int(e.get("errors", 0)) for e in files),
            "warnings": sum(int(e.get("warnings", 0)) for e in files),
            "verdict": "fail" if count["fail"] or count["error"] else "pass",
            "workers": sorted({str(e.get("worker", "main")) for e in files}),
        }
        return {
            "tool": "proto-probe",
            "version": __version__,
            "command": "check",
            "profile": self.profile.name,
            "judge": self.judge,
            "strict": self.strict,
            "verdict": total["verdict"],
            "total": total,
            "files": files,
        }

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        if self.summary_path is None or hasattr(session.config, "workerinput"):  # a worker: the controller writes
            return
        with open(self.summary_path, "w", encoding="utf-8") as f:
            json.dump(self.summary(), f, indent=2)
            f.write("\n")

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        total = self.summary()["total"]
        line = (
            f"proto-probe check: {total['files']} file(s): {total['pass']} pass, {total['fail']} fail, "
            f"{total['error']} error"
        )
        if self.summary_path is not None:
            line += f"; summary in {self.summary_path}"
        terminalreporter.write_line(line)


class CheckCollector(pytest.Collector):
    def collect(self) -> Iterator[pytest.Item]:
        return iter(())


class CheckFailure(Exception):
    """A file whose verdict fails: its findings are the item's failure."""

    def __init__(self, findings: list[Finding]) -> None:
        super().__init__(f"{len(findings)} finding(s)")
        self.findings = findings


class UnreadableFile(Exception):
    """A file that cannot be checked (unreadable, not a recording or capture): its one line is the failure."""


class CheckItem(pytest.Item):
    """One file, checked against the profile's rules."""

    def __init__(self, *, run: CheckSession, file: str, **kw: Any) -> None:
        super().__init__(**kw)
        self.run, self.file = run, file

    def runtest(self) -> None:
        from .capture.sources import file_kind
        from .check.files import check_files

        run = self.run
        props = self.user_properties
        props += [
            (_PREFIX + "file", self.file),
            (_PREFIX + "worker", worker_id(self.config)),
            (_PREFIX + "host", platform.node()),
        ]
        try:
            kind = file_kind(self.file)
            result = check_files(
                [self.file],
                run.profile,
                reply_timeout=run.timeout,
                strict=run.strict,
                judge=run.judge,
            )
        except UsageError as exc:
            props += [(_PREFIX + "verdict", "error"), (_PREFIX + "error", str(exc))]
            raise UnreadableFile(f"proto-probe: {exc}") from None
        report = result.report
        sides = report.sides
        props += [
            (_PREFIX + "kind", kind),
            (_PREFIX + "verdict", report.verdict),
            (_PREFIX + "records", result.records),
            (_PREFIX + "errors", sum(1 for f in report.findings if f.severity == "error")),
            (_PREFIX + "warnings", sum(1 for f in report.findings if f.severity != "error")),
            (_PREFIX + "controller", sides["controller"]),
            (_PREFIX + "client", sides["client"]),
        ]
        if report.failing:
            raise CheckFailure(report.failing)

    def repr_failure(self, excinfo: pytest.ExceptionInfo[BaseException], style: Any = None) -> str:
        if isinstance(excinfo.value, CheckFailure):
            from .report.terminal import render_findings

            return render_findings(excinfo.value.findings)
        if isinstance(excinfo.value, UnreadableFile):
            return str(excinfo.value)
        return str(super().repr_failure(excinfo))

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return Path(self.file), None, f"proto-probe {self.name}"
