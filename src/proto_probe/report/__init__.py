"""Renderers of a `findings.Report`: terminal summary, JSON (INTERFACE.md), Markdown, HTML, JUnit XML.

Every renderer is a pure function ``Report -> str``; `write_report` picks one by the file's
extension and writes it.  Rule metadata (section, description) comes from the rules that were
applied, when the caller has them: a finding names only its rule id.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from ..check.findings import SIDES, Finding, Report, Severity, Side
from ..errors import UsageError

if TYPE_CHECKING:
    from .page import RunContext


class RuleInfo(Protocol):
    """What a renderer may show of a rule (`rules.registry.Rule` is one)."""

    @property
    def id(self) -> str: ...

    @property
    def severity(self) -> Severity: ...

    @property
    def section(self) -> str: ...

    @property
    def description(self) -> str: ...


def rule_index(rules: Iterable[RuleInfo] | None) -> dict[str, RuleInfo]:
    return {r.id: r for r in rules or ()}


def by_rule(report: Report) -> dict[str, list[Finding]]:
    """Findings grouped by rule id: errors' rules first, then in rule-id order."""
    groups: dict[str, list[Finding]] = {}
    for f in report.findings:
        groups.setdefault(f.rule, []).append(f)
    return dict(sorted(groups.items(), key=lambda kv: (not any(f.severity == "error" for f in kv[1]), kv[0])))


def evidence_text(f: Finding) -> str:
    frames = ", ".join(f"#{n}" for n in f.frames)
    where = f.recording or ""
    return f"{where} {frames}".strip()


def severity_counts(findings: Iterable[Finding]) -> Mapping[str, int]:
    counts = {"error": 0, "warning": 0}
    for f in findings:
        counts[f.severity] = counts.get(f.severity, 0) + 1
    return counts


def plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def side_text(report: Report, side: Side) -> str:
    """One side's verdict and counts: ``client: FAIL, 3 errors, 1 warning``."""
    counts = severity_counts(f for f in report.findings if f.side == side)
    shown = [plural(counts[k], k) for k in ("error", "warning") if counts[k]]
    return ", ".join([f"{side}: {report.sides[side].upper()}", *shown])


def sides_text(report: Report) -> str:
    """Both sides' verdicts: ``controller: PASS; client: FAIL, 3 errors``."""
    return "; ".join(side_text(report, side) for side in SIDES)


def judged_text(report: Report) -> str:
    """`` (judged: controller)`` when the verdict follows one side only, else ''."""
    return "" if report.judge == "both" else f" (judged: {report.judge})"


def hidden_details(f: Finding) -> int:
    """How many of a finding's details its message does not show in full."""
    return sum(1 for d in f.details if d not in f.message)


def details_hint(f: Finding, where: str = "--report F.json") -> str:
    """What an abbreviating renderer appends: where to see every issue ('' when nothing is hidden)."""
    hidden = hidden_details(f)
    if not hidden:
        return ""
    return f"({hidden} of {plural(len(f.details), 'issue')} not shown in full: see {where})"


def render(report: Report, fmt: str, rules: Iterable[RuleInfo] | None = None, context: RunContext | None = None) -> str:
    """The report in one format; ``context`` (the session's records, the command line) is for HTML only."""
    if fmt == "json":
        from .json import render_json

        return render_json(report)
    if fmt == "md":
        from .markdown import render_markdown

        return render_markdown(report, rules)
    if fmt == "html":
        from .html import render_html

        return render_html(report, rules, context)
    if fmt == "junit":
        from .junit import render_junit

        return render_junit(report, rules)
    if fmt == "text":
        from .terminal import render_terminal

        return render_terminal(report, rules)
    raise UsageError(f"unknown report format {fmt!r}")


def report_format(path: str | Path) -> str:
    """The format of ``--report F`` by its extension (INTERFACE.md)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix in (".md", ".markdown"):
        return "md"
    if suffix in (".html", ".htm"):
        return "html"
    raise UsageError(
        f"cannot write {path}: unknown report format {suffix or '(no extension)'!r}, expected .json, .md or .html"
    )


def write_text(path: str | Path, text: str) -> None:
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


def write_report(
    report: Report, path: str | Path, rules: Iterable[RuleInfo] | None = None, context: RunContext | None = None
) -> None:
    """``--report F``: JSON for .json, Markdown for .md, self-contained HTML for .html (``context``:
    what the HTML page shows beside the report, see `page.RunContext`)."""
    write_text(path, render(report, report_format(path), rules, context))


def write_junit(report: Report, path: str | Path, rules: Iterable[RuleInfo] | None = None) -> None:
    """``--junit F``: JUnit XML, one test case per rule, one failure per finding."""
    write_text(path, render(report, "junit", rules))
