"""``check`` of files: each recording or capture read from disk and checked (the IO shell of `check.run`).

Every file is opened before any is checked, so that a bad name fails fast (`UsageError`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..capture.sources import file_kind, read_records
from ..protocol.catalog import Profile
from ..trace.marks import Deliberate
from .engine import RulesArg
from .findings import Judge, Report
from .registry import Rule
from .run import CheckResult, Recording, check_records


def check_files(
    paths: Sequence[str | Path],
    profile: Profile,
    *,
    reply_timeout: float | None = None,
    rules: RulesArg = None,
    strict: bool = False,
    judge: Judge = "both",
) -> CheckResult:
    """Check every file (UsageError when one cannot be read) and roll the findings into a report."""
    kinds = [file_kind(path) for path in paths]  # every file readable before any is checked: a bad name fails fast
    report = Report("check", ", ".join(str(p) for p in paths), profile.name, strict=strict, judge=judge)
    recordings: list[Recording] = []
    applied: Sequence[Rule] = ()
    for path, kind in zip(paths, kinds, strict=True):
        marks = _deliberate(path) if kind == "mcap" else []
        recording, engine = check_records(
            read_records(path, profile),
            profile,
            recording=str(path),
            reply_timeout=reply_timeout,
            rules=rules,
            deliberate=marks,
        )
        recordings.append(recording)
        report.add(recording.findings)
        report.coverage.merge(recording.coverage)
        applied = engine.rules
    summaries = [r.summary for r in recordings if r.summary]
    if summaries:
        report.extra["deliberate"] = summaries
    return CheckResult(report, recordings, applied)


def _deliberate(path: str | Path) -> list[Deliberate]:
    """Certify's marks in a recording (the MCAP reader loaded only for recordings: a capture's
    check does without it)."""
    from ..recording.reader import read_deliberate

    return read_deliberate(path)
