"""The report as Markdown: verdict, findings by rule, coverage of commands and rules."""

from __future__ import annotations

from collections.abc import Iterable

from .. import __version__
from ..check.findings import Report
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


def cell(text: object) -> str:
    """Table-cell safe text: pipes escaped, one line."""
    return " ".join(str(text).split()).replace("|", "\\|")


def render_markdown(report: Report, rules: Iterable[RuleInfo] | None = None) -> str:
    info = rule_index(rules)
    counts = severity_counts(report.findings)
    out = [
        f"# proto-probe {report.command}: {report.verdict.upper()}{judged_text(report)}",
        "",
        f"- sides: {sides_text(report)}",
        f"- target: {cell(report.target)}",
        f"- profile: {report.profile}",
        f"- tool: proto-probe {__version__}",
        f"- findings: {plural(counts['error'], 'error')}, {plural(counts['warning'], 'warning')}"
        + (" (strict: warnings fail too)" if report.strict else ""),
        "",
    ]
    out += ["## Findings", ""]
    groups = by_rule(report)
    if not groups:
        out += ["No findings.", ""]
    for rule, findings in groups.items():
        meta = info.get(rule)
        out.append(f"### {rule} ({findings[0].severity}, {plural(len(findings), 'finding')})")
        out.append("")
        if meta is not None:
            out += [f"{meta.description}", "", f"Source: {meta.section}", ""]
        out += ["| side | command | message | evidence |", "|---|---|---|---|"]
        out += [
            f"| {f.side} | {f.command or '-'} | {cell(' '.join(filter(None, (f.message, details_hint(f)))))} | "
            f"{cell(evidence_text(f))} |"
            for f in findings
        ]
        out.append("")
    out += ["## Coverage", "", "### Commands", "", "| command | sent | answered | seen |", "|---|---:|---:|---:|"]
    for command, c in report.coverage.to_json()["commands"].items():
        out.append(f"| {command} | {c.get('sent', '')} | {c.get('answered', '')} | {c.get('seen', '')} |")
    out += ["", "### Rules", "", "| rule | severity | checked | failed | not checked |", "|---|---|---:|---:|---:|"]
    for rule, c in report.coverage.to_json()["rules"].items():
        severity = info[rule].severity if rule in info else ""
        out.append(
            f"| {rule} | {severity} | {c.get('checked', 0)} | {c.get('failed', 0)} | {c.get('not_checked', 0)} |"
        )
    return "\n".join(out) + "\n"
