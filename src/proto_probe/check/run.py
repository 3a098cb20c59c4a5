"""``check``: recorded sessions against the profile's rules.

Each file is one capture, hence one controller state: a fresh `RuleEngine` reads it from start
to end, and its findings point into it (``evidence.recording``, ``evidence.frames``).  The
findings of all files go into one `Report`, their coverage is summed.

A certify recording marks the frames certify broke on purpose: their client-side findings are
set aside and the controller's reaction to them is at most a warning (`deliberate`), so that
its check agrees with certify.  ``judge`` picks the side(s) the verdict follows (``--judge``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..protocol.catalog import Profile
from ..trace.marks import Deliberate
from ..trace.records import Record
from .deliberate import judge as judge_deliberate
from .engine import RuleEngine, RulesArg, batches
from .findings import Coverage, Finding, Report
from .registry import Rule


@dataclass
class Recording:
    """What checking one file found."""

    path: str
    records: int = 0
    findings: list[Finding] = field(default_factory=list)
    coverage: Coverage = field(default_factory=Coverage)
    deliberate: list[Deliberate] = field(default_factory=list)  #: certify's marks of its broken frames
    summary: dict[str, Any] = field(default_factory=dict)  #: what the marks set aside and softened


@dataclass
class CheckResult:
    report: Report
    recordings: list[Recording]
    rules: Sequence[Rule]  #: the rules applied (for the renderers: sections, descriptions)

    @property
    def records(self) -> int:
        return sum(r.records for r in self.recordings)


def check_records(
    records: Iterable[Record],
    profile: Profile,
    *,
    recording: str | None = None,
    reply_timeout: float | None = None,
    rules: RulesArg = None,
    deliberate: Sequence[Deliberate] = (),
) -> tuple[Recording, RuleEngine]:
    """Check one capture's records (in time order) and return what was found.

    ``deliberate``: the marks of a certify recording (`recording.reader.read_deliberate`); the summary of
    what they changed is `Recording.summary`.
    """
    engine = RuleEngine(profile, recording=recording, reply_timeout=reply_timeout, rules=rules)
    result = Recording(recording or "")
    findings = result.findings
    for batch in batches(records):
        result.records += len(batch)
        findings.extend(engine.feed_many(batch))
    findings.extend(engine.finish())
    result.coverage = engine.coverage
    if deliberate:
        coverage = Coverage()
        coverage.merge(engine.coverage)  # a copy: the engine's counts stay what its rules counted
        judged = judge_deliberate(findings, deliberate, coverage)
        result.findings, result.coverage, result.deliberate = judged.findings, coverage, list(deliberate)
        result.summary = judged.summary(result.path, deliberate)
    return result, engine
