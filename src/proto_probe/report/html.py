"""The report as one self-contained HTML page: no script, no external resource, styles inline."""

from __future__ import annotations

from collections.abc import Iterable
from html import escape

from .. import __version__
from ..check.findings import Finding, Report
from . import RuleInfo, by_rule, evidence_text, judged_text, plural, rule_index, severity_counts, sides_text

STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:72em;padding:0 1em;color:#222}
h1 .pass{color:#176f2c}h1 .fail{color:#b3261e}
table{border-collapse:collapse;margin:.5em 0 1.5em;width:100%}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.n{text-align:right;font-variant-numeric:tabular-nums}
.error{color:#b3261e;font-weight:600}.warning{color:#8a5300;font-weight:600}
code{font-family:ui-monospace,monospace}p.meta{color:#555}
"""


def _rows(cells: Iterable[Iterable[str]]) -> str:
    return "".join("<tr>" + "".join(cell for cell in row) + "</tr>" for row in cells)


def _td(text: object, numeric: bool = False) -> str:
    return f'<td class="n">{escape(str(text))}</td>' if numeric else f"<td>{escape(str(text))}</td>"


def _message(f: Finding) -> str:
    """The message, and every issue behind it in a closed <details> (no script needed)."""
    cell = escape(f.message)
    if f.details:
        items = "".join(f"<li><code>{escape(d)}</code></li>" for d in f.details)
        cell += f"<details><summary>all {plural(len(f.details), 'issue')}</summary><ul>{items}</ul></details>"
    return f"<td>{cell}</td>"


def render_html(report: Report, rules: Iterable[RuleInfo] | None = None) -> str:
    info = rule_index(rules)
    counts = severity_counts(report.findings)
    verdict = report.verdict
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>proto-probe {escape(report.command)}: {verdict}</title><style>{STYLE}</style></head><body>",
        f'<h1>proto-probe {escape(report.command)}: <span class="{verdict}">{verdict.upper()}</span>'
        f"{escape(judged_text(report))}</h1>",
        f"<p>{escape(sides_text(report))}</p>",
        f'<p class="meta">target <code>{escape(report.target)}</code> &middot; profile {escape(report.profile)} '
        f"&middot; proto-probe {escape(__version__)} &middot; {plural(counts['error'], 'error')}, "
        f"{plural(counts['warning'], 'warning')}{' (strict)' if report.strict else ''}</p>",
        "<h2>Findings</h2>",
    ]
    groups = by_rule(report)
    if not groups:
        parts.append("<p>No findings.</p>")
    for rule, findings in groups.items():
        severity = findings[0].severity
        parts.append(
            f'<h3 id="{escape(rule)}">{escape(rule)} <span class="{severity}">{severity}</span>, '
            f"{plural(len(findings), 'finding')}</h3>"
        )
        meta = info.get(rule)
        if meta is not None:
            parts.append(f"<p>{escape(meta.description)}<br><small>Source: {escape(meta.section)}</small></p>")
        parts.append(
            "<table><tr><th>side</th><th>command</th><th>message</th><th>evidence</th></tr>"
            + _rows((_td(f.side), _td(f.command or "-"), _message(f), _td(evidence_text(f))) for f in findings)
            + "</table>"
        )
    cov = report.coverage.to_json()
    parts.append(
        "<h2>Coverage</h2><h3>Commands</h3>"
        "<table><tr><th>command</th><th>sent</th><th>answered</th><th>seen</th></tr>"
        + _rows(
            (_td(cmd), _td(c.get("sent", ""), True), _td(c.get("answered", ""), True), _td(c.get("seen", ""), True))
            for cmd, c in cov["commands"].items()
        )
        + "</table>"
    )
    parts.append(
        "<h3>Rules</h3><table><tr><th>rule</th><th>severity</th><th>checked</th><th>failed</th>"
        "<th>not checked</th></tr>"
        + _rows(
            (
                _td(rule),
                _td(info[rule].severity if rule in info else ""),
                _td(c.get("checked", 0), True),
                _td(c.get("failed", 0), True),
                _td(c.get("not_checked", 0), True),
            )
            for rule, c in cov["rules"].items()
        )
        + "</table></body></html>"
    )
    return "\n".join(parts) + "\n"
