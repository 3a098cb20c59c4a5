"""The terminal summary: one line per finding (its side, command, message), grouped by rule, and a
verdict line at the end that ends with both sides' verdicts."""

from __future__ import annotations

from collections.abc import Iterable

from ..check.findings import Finding, Report
from . import (
    RuleInfo,
    by_rule,
    details_hint,
    evidence_text,
    judged_text,
    plural,
    rule_index,
    severity_counts,
    sides_text,
)

#: findings shown per rule before "... and N more" (the JSON report has them all)
PER_RULE = 20


def render_terminal(
    report: Report, rules: Iterable[RuleInfo] | None = None, *, per_rule: int = PER_RULE, records: int | None = None
) -> str:
    info = rule_index(rules)
    lines: list[str] = []
    for rule, findings in by_rule(report).items():
        severity = findings[0].severity
        section = info[rule].section if rule in info else ""
        head = f"{rule} ({severity}, {plural(len(findings), 'finding')})"
        lines.append(f"{head}: {section}" if section else head)
        for f in findings[:per_rule]:
            hint = details_hint(f)
            lines.append(
                f"  {f.command or '-':6}  {f.side:10}  {f.message}{' ' + hint if hint else ''}  [{evidence_text(f)}]"
            )
        if len(findings) > per_rule:
            lines.append(f"  ... and {len(findings) - per_rule} more (see --report)")
    rules_cov = report.coverage.rules
    checked = sum(1 for c in rules_cov.values() if c.get("checked", 0))
    undecided = sum(c.get("not_checked", 0) for c in rules_cov.values())
    seen = sum(c.get("sent", 0) + c.get("seen", 0) for c in report.coverage.commands.values())
    what = f"{records:,} records, " if records is not None else ""
    lines.append(
        f"coverage: {what}{seen:,} frames of {len(report.coverage.commands)} command words; "
        f"{checked} of {len(rules_cov)} rules checked, {undecided:,} cases not checked"
    )
    counts = severity_counts(report.findings)
    strict = " (strict)" if report.strict else ""
    lines.append(
        f"verdict: {report.verdict.upper()}{strict}{judged_text(report)}: {plural(counts['error'], 'error')}, "
        f"{plural(counts['warning'], 'warning')} ({report.target}, profile {report.profile}); "
        f"{sides_text(report)}"
    )
    return "\n".join(lines) + "\n"


def render_findings(findings: Iterable[Finding]) -> str:
    """Findings as a test runner's failure text: a line each, its evidence below it."""
    lines = []
    for f in findings:
        frames = ", ".join(f"#{n}" for n in f.frames)
        lines.append(f"{f.rule} ({f.severity}) {f.command or '-'}: {f.message}")
        lines.append(f"    evidence: {f.recording or ''} {frames}".rstrip())
    return "\n".join(lines)
