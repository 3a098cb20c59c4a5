"""Conformance findings and the report they roll up into (pure data, no IO).

The report's JSON shape is fixed by INTERFACE.md; `Report.to_json()` produces it and every
output (terminal, JSON, Markdown, JUnit, HTML) renders a `Report`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from .. import __version__

Severity = Literal["error", "warning"]
#: whose behaviour a finding is about: the controller's (replies, state) or the client's (requests)
Side = Literal["controller", "client"]
SIDES: tuple[Side, ...] = ("controller", "client")
#: which side(s) a report's verdict and exit code follow (`check --judge`)
Judge = Literal["controller", "client", "both"]
JUDGES: tuple[Judge, ...] = ("controller", "client", "both")


@dataclass(frozen=True, slots=True)
class Finding:
    rule: str  #: rule id from the profile, e.g. REPLY-SCHEMA
    severity: Severity
    command: str | None  #: "0x4808": the request when a reply is missing or wrong, the reply for its own content
    message: str  #: what was expected and what arrived
    frames: tuple[int, ...] = ()  #: seq numbers of the records behind the finding
    recording: str | None = None  #: the recording those seq numbers refer to
    #: whose behaviour it is about; no default: every rule states its side as data
    side: Side = field(kw_only=True)
    #: every issue behind the finding in full (the message may abbreviate them)
    details: tuple[str, ...] = field(default=(), kw_only=True)

    def to_json(self) -> dict[str, Any]:
        evidence: dict[str, Any] = {"frames": list(self.frames)}
        if self.recording is not None:
            evidence = {"recording": self.recording, **evidence}
        doc: dict[str, Any] = {
            "rule": self.rule,
            "severity": self.severity,
            "side": self.side,
            "command": self.command,
            "message": self.message,
        }
        if self.details:
            doc["details"] = list(self.details)
        doc["evidence"] = evidence
        return doc


@dataclass
class Coverage:
    """How much of the protocol and of the rules a run exercised."""

    #: command word -> {"sent": n, "answered": n} (requests) or {"seen": n} (replies/pushes)
    commands: dict[str, dict[str, int]] = field(default_factory=dict)
    #: rule id -> {"checked": n, "failed": n, "not_checked": n}; checked counts decided checks
    #: (passed or failed), not_checked the cases the rule applied to but could not decide (a
    #: capture starting mid-session); failed <= checked
    rules: dict[str, dict[str, int]] = field(default_factory=dict)

    def count_command(self, command: str, key: str, n: int = 1) -> None:
        entry = self.commands.setdefault(command, {})
        entry[key] = entry.get(key, 0) + n

    def _rule(self, rule: str) -> dict[str, int]:
        return self.rules.setdefault(rule, {"checked": 0, "failed": 0, "not_checked": 0})

    def count_rule(self, rule: str, *, failed: bool = False, n: int = 1) -> None:
        entry = self._rule(rule)
        entry["checked"] += n
        if failed:
            entry["failed"] += n

    def count_not_checked(self, rule: str, n: int = 1) -> None:
        entry = self._rule(rule)
        entry["not_checked"] = entry.get("not_checked", 0) + n

    def merge(self, other: Coverage) -> None:
        for cmd, counts in other.commands.items():
            entry = self.commands.setdefault(cmd, {})
            for key, n in counts.items():
                entry[key] = entry.get(key, 0) + n
        for rule, counts in other.rules.items():
            entry = self._rule(rule)
            for key, n in counts.items():
                entry[key] = entry.get(key, 0) + n

    def to_json(self) -> dict[str, Any]:
        return {
            "commands": {k: dict(v) for k, v in sorted(self.commands.items())},
            "rules": {k: dict(v) for k, v in sorted(self.rules.items())},
        }


@dataclass
class Report:
    command: str  #: check | certify | replay
    target: str  #: HOST:PORT, or the files checked
    profile: str
    findings: list[Finding] = field(default_factory=list)
    coverage: Coverage = field(default_factory=Coverage)
    seed: int | None = None
    strict: bool = False
    #: the side(s) whose findings make the verdict: check --judge (default both); certify: controller
    judge: Judge = "both"
    #: extra top-level keys (recording path, phases, reproduction file, ...)
    extra: dict[str, Any] = field(default_factory=dict)

    def fails(self, finding: Finding) -> bool:
        """Whether a finding fails its side (errors; with strict, warnings too)."""
        return self.strict or finding.severity == "error"

    def judged(self, side: Side) -> bool:
        return self.judge in ("both", side)

    @property
    def failing(self) -> list[Finding]:
        """Findings that make the verdict fail: those failing a judged side."""
        return [f for f in self.findings if self.fails(f) and self.judged(f.side)]

    @property
    def sides(self) -> dict[Side, Literal["pass", "fail"]]:
        """Each side's own verdict, judged or not."""
        failed = {f.side for f in self.findings if self.fails(f)}
        return {side: "fail" if side in failed else "pass" for side in SIDES}

    @property
    def verdict(self) -> Literal["pass", "fail"]:
        return "fail" if self.failing else "pass"

    @property
    def exit_code(self) -> int:
        return 1 if self.failing else 0

    def add(self, findings: Iterable[Finding]) -> None:
        self.findings.extend(findings)

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "tool": "proto-probe",
            "version": __version__,
            "command": self.command,
            "target": self.target,
            "profile": self.profile,
            "seed": self.seed,
            "verdict": self.verdict,
            "sides": dict(self.sides),
            "judge": self.judge,
            "findings": [f.to_json() for f in self.findings],
            "coverage": self.coverage.to_json(),
        }
        if self.strict:
            doc["strict"] = True
        doc.update(self.extra)
        return doc


def count_by(findings: Iterable[Finding], key: str) -> Mapping[str, int]:
    counts: dict[str, int] = {}
    for f in findings:
        value = str(getattr(f, key))
        counts[value] = counts.get(value, 0) + 1
    return counts
