"""``check``: recorded sessions against the profile's rules.

Each file is one capture, hence one controller state: a fresh `RuleEngine` reads it from start
to end, and its findings point into it (``evidence.recording``, ``evidence.frames``).  The
findings of all files go into one `Report`, their coverage is summed.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .catalog import Profile
from .findings import Coverage, Finding, Report
from .rules import RuleEngine, RulesArg
from .rules.registry import Rule
from .trace import Record


@dataclass
class Recording:
    """What checking one file found."""

    path: str
    records: int = 0
    findings: list[Finding] = field(default_factory=list)
    coverage: Coverage = field(default_factory=Coverage)


@dataclass
class CheckResult:
    report: Report
    recordings: list[Recording]
    rules: Sequence[Rule]  #: the rules applied (for the renderers: sections, descriptions)

    @property
    def records(self) -> int:
        return sum(r.records for r in self.recordings)


def check_records(records: Iterable[Record], profile: Profile, *, recording: str | None = None,
                  reply_timeout: float | None = None, rules: RulesArg = None) -> tuple[Recording, RuleEngine]:
    """Check one capture's records (in time order) and return what was found."""
    engine = RuleEngine(profile, recording=recording, reply_timeout=reply_timeout, rules=rules)
    result = Recording(recording or "")
    feed = engine.feed
    findings = result.findings
    for record in records:
        result.records += 1
        found = feed(record)
        if found:
            findings.extend(found)
    findings.extend(engine.finish())
    result.coverage = engine.coverage
    return result, engine


def check_files(paths: Sequence[str | Path], profile: Profile, *, reply_timeout: float | None = None,
                rules: RulesArg = None, strict: bool = False) -> CheckResult:
    """Check every file (UsageError when one cannot be read) and roll the findings into a report."""
    from .sources import file_kind, read_records

    for path in paths:  # every file readable before any is checked: a bad name fails fast
        file_kind(path)
    report = Report("check", ", ".join(str(p) for p in paths), profile.name, strict=strict)
    recordings: list[Recording] = []
    applied: Sequence[Rule] = ()
    for path in paths:
        recording, engine = check_records(read_records(path, profile), profile, recording=str(path),
                                          reply_timeout=reply_timeout, rules=rules)
        recordings.append(recording)
        report.add(recording.findings)
        report.coverage.merge(recording.coverage)
        applied = engine.rules
    return CheckResult(report, recordings, applied)
