"""The report as one self-contained HTML page: inline CSS, SVG and script, no network, printable.

Sections, in page order: the header (each side's verdict, target, profile, seed, version,
duration, the command line that reproduces the run); for certify the phases, for replay what
changed; every finding with its decoded evidence frames (pretty JSON, the offending paths marked,
raw bytes on demand, a link to the frame in the timeline); the timeline (a sequence diagram of the
whole session, drawn by the page's script a window at a time from compact column data); reply
latency per command (SVG); the rules (checked / failed / not checked, severity, spec section) and
the command words (sent, answered, seen, findings), both linking to the findings.  Everything but
the timeline is static HTML (readable printed, or without script).  The page's data comes from
`page.build_page`; the script and the styles are package data in `assets/`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from functools import cache
from html import escape
from importlib.resources import files
from pathlib import PurePath
from typing import Any

from .. import __version__
from ..check.findings import SIDES, Finding, Report
from ..protocol.catalog import hexword
from ..protocol.numeric import dotted
from ..trace.records import Direction, when_text
from ..wire.frame import DecodeError, Frame
from . import RuleInfo, judged_text, plural, severity_counts
from .page import DECODED_PER_RULE, Evidence, Numbered, Page, RunContext, build_page
from .timeline import Latency

SIDE_LANES = {Direction.C2S: "client \u2192 controller", Direction.S2C: "controller \u2192 client"}


@cache
def asset(name: str) -> str:
    """The page's script or styles (package data, read once)."""
    return files(__package__).joinpath("assets", name).read_text(encoding="utf-8")


def _script_json(value: Any) -> str:
    """JSON safe inside a <script> element: no ``</script>``, no ``<!--`` can appear in it."""
    text = json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _td(text: object, numeric: bool = False) -> str:
    return f'<td class="n">{escape(str(text))}</td>' if numeric else f"<td>{escape(str(text))}</td>"


def _table(head: Iterable[str], rows: Iterable[Iterable[str]], cls: str = "") -> str:
    attr = f' class="{cls}"' if cls else ""
    th = "".join(f"<th>{escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(row) + "</tr>" for row in rows)
    return f"<table{attr}><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _finding_links(numbers: list[int], limit: int = 12) -> str:
    links = " ".join(f'<a href="#f{n}">#{n}</a>' for n in numbers[:limit])
    more = f" +{len(numbers) - limit}" if len(numbers) > limit else ""
    return f"<td>{links}{more}</td>" if numbers else "<td></td>"


def _seconds(s: float) -> str:
    if s >= 60:
        return f"{int(s // 60)} min {s % 60:.0f} s"
    return f"{s:.3g} s" if s >= 1 else f"{s * 1000:.3g} ms"


# -- pretty JSON with the finding's paths marked ------------------------------------------------------


def json_html(value: Any, marked: frozenset[str], path: tuple[str | int, ...] = (), indent: int = 0) -> str:
    """``value`` as indented JSON in HTML, each member whose dotted path is in ``marked`` in a <mark>."""
    pad = "  " * (indent + 1)
    if isinstance(value, dict) and value:
        items = []
        for k, v in value.items():
            p = (*path, str(k))
            item = f"{pad}<span class=k>{escape(json.dumps(str(k), ensure_ascii=False))}</span>: " + json_html(
                v, marked, p, indent + 1
            )
            items.append(f"<mark>{item}</mark>" if dotted(p) in marked else item)
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(value, list) and value:
        items = []
        for i, v in enumerate(value):
            p = (*path, i)
            item = pad + json_html(v, marked, p, indent + 1)
            items.append(f"<mark>{item}</mark>" if dotted(p) in marked else item)
        if (
            all(not isinstance(v, dict | list) for v in value)
            and len(value) <= 12
            and not any(dotted((*path, i)) in marked for i in range(len(value)))
        ):
            return "[" + ", ".join(json_html(v, marked, path, indent) for v in value) + "]"
        return "[\n" + ",\n".join(items) + "\n" + "  " * indent + "]"
    text = json.dumps(value, ensure_ascii=False)
    cls = "s" if isinstance(value, str) else "v"
    return f"<span class={cls}>{escape(text)}</span>"


def hex_dump(raw: bytes) -> str:
    """16 bytes a line, offset first."""
    return "\n".join(f"{i:04x}  {raw[i : i + 16].hex(' ')}" for i in range(0, len(raw), 16))


def _evidence(e: Evidence, page: Page) -> str:
    if e.record is None:
        return f'<div class="ev missing">frame #{e.seq}: not in the session data of this report</div>'
    r = e.record
    session = page.sessions[e.session]
    lane = SIDE_LANES.get(r.dir, "connection") if r.dir is not None else "connection"
    item = r.item
    word = r.command
    name = page.names.get(hexword(word), "") if word is not None else ""
    head = (
        f'<span class="dir d{0 if r.dir == Direction.C2S else 1}">{escape(lane)}</span> '
        f'<span class="when">{escape(when_text(r.t))} (+{r.t - session.t0:.3f} s)</span> '
        f"<b>{escape(hexword(word)) if word is not None else ''}</b> {escape(name)} "
        f'<span class="seq">frame #{r.seq}, connection {r.conn}</span> '
        f'<a class="tl-link" href="#tl-{e.session}-{r.seq}">in the timeline</a>'
    )
    body = ""
    if e.message is not None and e.message.payload is not None:
        body = f'<pre class="json">{json_html(e.message.payload, e.highlight)}</pre>'
    elif isinstance(item, Frame) and not item.payload:
        body = '<p class="note">empty payload</p>'
    if isinstance(item, DecodeError):
        body += f'<p class="note">{escape(item.title)}: {escape(item.message)}</p>'
    elif e.message is not None and e.message.error is not None:
        body += f'<p class="note">{escape(e.message.error.message)}</p>'
    raw = item.raw if isinstance(item, Frame | DecodeError) else b""
    if raw:
        body += (
            f"<details><summary>raw bytes ({plural(len(raw), 'byte')})</summary>"
            f'<pre class="hex">{escape(hex_dump(raw))}</pre></details>'
        )
    return f'<div class="ev">{head}{body}</div>'


def _message(f: Finding) -> str:
    cell = f"<p class=msg>{escape(f.message)}</p>"
    if f.details:
        items = "".join(f"<li><code>{escape(d)}</code></li>" for d in f.details)
        cell += f"<details><summary>all {plural(len(f.details), 'issue')}</summary><ul>{items}</ul></details>"
    return cell


def _finding(n: Numbered, page: Page) -> str:
    f = n.finding
    failing = page.report.fails(f)
    if n.decoded:
        evidence = "".join(_evidence(e, page) for e in n.evidence)
    else:
        links = ", ".join(
            f'<a href="#tl-{e.session}-{e.seq}">#{e.seq}</a>' if e.session >= 0 else f"#{e.seq}" for e in n.evidence
        )
        evidence = f'<p class="ev-short">frames {links}</p>' if links else ""
    return (
        f'<article class="finding {f.severity}{" failing" if failing else ""}" id="f{n.number}">'
        f'<h4><span class="num">#{n.number}</span> <span class="sev {f.severity}">{f.severity}</span> '
        f'<span class="side">{f.side}</span> {escape(f.command or "")}</h4>'
        f"{_message(f)}{evidence}</article>"
    )


# -- the header --------------------------------------------------------------------------------------


def _header(page: Page) -> str:
    report = page.report
    counts = severity_counts(report.findings)
    sides = []
    for side in SIDES:
        verdict = report.sides[side]
        side_counts = severity_counts(f for f in report.findings if f.side == side)
        shown = ", ".join(plural(side_counts[k], k) for k in ("error", "warning") if side_counts[k]) or "no findings"
        judged = "judged" if report.judged(side) else "not judged"
        sides.append(
            f'<div class="side-verdict {verdict}" data-side="{side}"><span class="who">{side}</span>'
            f'<span class="v">{verdict.upper()}</span><span class="c">{escape(shown)}; {judged}</span></div>'
        )
    durations = ", ".join(
        f"{_seconds(s.duration)}" + (f" ({escape(s.name)})" if len(page.sessions) > 1 else "") for s in page.sessions
    )
    meta: list[tuple[str, str]] = [
        ("target", f"<code>{escape(report.target)}</code>"),
        ("profile", escape(report.profile)),
        ("seed", escape(str(report.seed)) if report.seed is not None else "none"),
        ("tool", f"proto-probe {escape(__version__)}"),
    ]
    if durations:
        meta.append(("duration", durations))
    meta.append(
        (
            "findings",
            f"{plural(counts['error'], 'error')}, {plural(counts['warning'], 'warning')}"
            + (" (strict: warnings fail too)" if report.strict else ""),
        )
    )
    if page.command_line:
        meta.append(("run again", f'<code class="cmdline">{escape(page.command_line)}</code>'))
    dl = "".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in meta)
    return (
        f'<header><h1>proto-probe {escape(report.command)}: <span class="{report.verdict}">'
        f"{report.verdict.upper()}</span>{escape(judged_text(report))}</h1>"
        f'<div class="sides">{"".join(sides)}</div><dl class="meta">{dl}</dl></header>'
    )


# -- rules and command words -------------------------------------------------------------------------


def _rules(page: Page) -> str:
    cov = page.report.coverage.to_json()["rules"]
    numbers = {rule: [n.number for n in group] for rule, group in page.groups.items()}
    ids = sorted(set(cov) | set(numbers))
    rows = []
    for rule in ids:
        c = cov.get(rule, {})
        meta = page.rules.get(rule)
        severity = (
            meta.severity
            if meta is not None
            else (page.groups[rule][0].finding.severity if rule in page.groups else "")
        )
        state = "failed" if c.get("failed") or rule in numbers else ("checked" if c.get("checked") else "unchecked")
        rows.append(
            [
                f'<td class="{state}"><a href="#rule-{escape(rule)}">{escape(rule)}</a></td>'
                if rule in numbers
                else f'<td class="{state}">{escape(rule)}</td>',
                f'<td><span class="sev {severity}">{escape(severity)}</span></td>',
                _td(c.get("checked", 0), True),
                _td(c.get("failed", 0), True),
                _td(c.get("not_checked", 0), True),
                _td(meta.section if meta is not None else ""),
                _finding_links(numbers.get(rule, [])),
            ]
        )
    table = _table(("rule", "severity", "checked", "failed", "not checked", "spec section", "findings"), rows)
    return f'<section id="rules"><h2>Rules</h2>{table}</section>'


def _commands(page: Page) -> str:
    cov = page.report.coverage.to_json()["commands"]
    by_command = page.by_command()
    words = sorted(set(cov) | set(by_command))
    rows = []
    for word in words:
        c = cov.get(word, {})
        name = page.names.get(word) or ""
        rows.append(
            [
                f'<td><a class="filter-link" href="#cmd-{escape(word)}">{escape(word)}</a></td>',
                _td(name),
                _td(c.get("sent", ""), True),
                _td(c.get("answered", ""), True),
                _td(c.get("seen", ""), True),
                _finding_links(by_command.get(word, [])),
            ]
        )
    table = _table(("command", "spec name", "sent", "answered", "seen", "findings"), rows, "matrix")
    return (
        f'<section id="commands"><h2>Command words</h2><p class="hint">A command word opens the timeline '
        f"filtered to it.</p>{table}</section>"
    )


def _findings(page: Page) -> str:
    if not page.groups:
        return '<section id="findings"><h2>Findings</h2><p>No findings.</p></section>'
    parts = ['<section id="findings"><h2>Findings</h2>']
    for rule, group in page.groups.items():
        severity = group[0].finding.severity
        parts.append(
            f'<h3 id="rule-{escape(rule)}">{escape(rule)} <span class="sev {severity}">{severity}</span>, '
            f"{plural(len(group), 'finding')}</h3>"
        )
        meta = page.rules.get(rule)
        if meta is not None:
            parts.append(
                f'<p class="rule-doc">{escape(meta.description)}<br><small>Source: {escape(meta.section)}</small></p>'
            )
        parts += [_finding(n, page) for n in group]
        if not group[-1].decoded:
            parts.append(
                f'<p class="note">The first {DECODED_PER_RULE} findings of {escape(rule)} show their frames decoded; '
                "the others link to them in the timeline.</p>"
            )
    parts.append("</section>")
    return "".join(parts)


# -- timeline, latency, phases -----------------------------------------------------------------------


def _timeline(page: Page) -> str:
    if not page.sessions:
        return (
            '<section id="timeline"><h2>Timeline</h2><p class="note">No session frames were given to this '
            "report.</p></section>"
        )
    options = "".join(
        f'<option value="{i}" title="{escape(s.name)}">{escape(PurePath(s.name).name)} '
        f"({plural(len(s.index), 'record')})</option>"
        for i, s in enumerate(page.sessions)
    )
    return (
        '<section id="timeline"><h2>Timeline</h2>'
        '<p class="hint">One arrow per frame; a request and its reply are joined on the right, with the delay. '
        "Frames behind a finding are marked; click a frame for its payload.</p>"
        '<div class="tl-controls">'
        f'<label>session <select id="tl-session">{options}</select></label> '
        '<label>command <select id="tl-filter"><option value="">all</option></select></label> '
        '<label><input type="checkbox" id="tl-failing"> findings only</label> '
        '<span id="tl-count"></span></div>'
        '<div class="tl-head"><span class="lane-c">client</span><span class="lane-s">controller</span></div>'
        '<div id="tl-view" class="tl-view" tabindex="0"><div id="tl-spacer"></div></div>'
        '<pre id="tl-detail" class="tl-detail" hidden></pre>'
        '<noscript><p class="note">The timeline is drawn by the page\'s script; the findings above show '
        "every evidence frame without it.</p></noscript>"
        '<p class="print-only note">The timeline is interactive: open the file in a browser to see it.</p>'
        "</section>"
    )


def latency_svg(latency: dict[str, Latency], names: dict[str, str]) -> str:
    """Per request command: a bar from the median to the p95, a line on to the max; log time axis."""
    rows = [(w, lat, lat.stats()) for w, lat in latency.items() if lat.delays]
    if not rows:
        return '<p class="note">No answered requests.</p>'
    lo = min(s["min"] for _, _, s in rows)
    hi = max(s["max"] for _, _, s in rows)
    lo_exp = math.floor(math.log10(max(lo, 1e-6)))
    hi_exp = max(math.ceil(math.log10(max(hi, 1e-6))), lo_exp + 1)
    left, width, row_h, top = 300, 500, 22, 44
    height = top + row_h * len(rows) + 10

    def x(v: float) -> float:
        return left + width * (math.log10(max(v, 10.0**lo_exp)) - lo_exp) / (hi_exp - lo_exp)

    out = [
        f'<svg class="latency" viewBox="0 0 {left + width + 240} {height}" width="{left + width + 240}" '
        f'height="{height}" role="img" aria-label="reply latency per command">'
    ]
    for e in range(lo_exp, hi_exp + 1):
        tx = x(10.0**e)
        out.append(
            f'<line x1="{tx:.1f}" y1="{top - 6}" x2="{tx:.1f}" y2="{height - 6}" class="grid"/>'
            f'<text x="{tx:.1f}" y="{top - 10}" class="tick">{escape(_seconds(10.0**e))}</text>'
        )
    out.append(
        f'<text x="{left + width + 12}" y="{top - 28}" class="tick" text-anchor="start">median / p95 / max (n)</text>'
    )
    for i, (word, lat, s) in enumerate(rows):
        y = top + i * row_h + row_h / 2
        name = names.get(word, "")
        label = f"{word} {name}".strip()
        short = f"{word} {name[:26]}{'…' if len(name) > 26 else ''}".strip()
        tip = (
            f"{label}: median {_seconds(s['median'])}, p95 {_seconds(s['p95'])}, max {_seconds(s['max'])}, "
            f"{len(lat.delays)} replies" + (f", {lat.late} late" if lat.late else "")
        )
        out.append(
            f'<g><title>{escape(tip)}</title><text x="{left - 8}" y="{y + 4}" class="label">{escape(short)}</text>'
            f'<line x1="{x(s["min"]):.1f}" y1="{y}" x2="{x(s["max"]):.1f}" y2="{y}" class="range"/>'
            f'<rect x="{x(s["median"]):.1f}" y="{y - 5}" width="{max(x(s["p95"]) - x(s["median"]), 2):.1f}" '
            f'height="10" class="p95"/>'
            f'<circle cx="{x(s["median"]):.1f}" cy="{y}" r="4" class="median"/>'
            f'<line x1="{x(s["max"]):.1f}" y1="{y - 6}" x2="{x(s["max"]):.1f}" y2="{y + 6}" class="max"/>'
            f'<text x="{left + width + 12}" y="{y + 4}" class="value">{escape(_seconds(s["median"]))} / '
            f"{escape(_seconds(s['p95']))} / {escape(_seconds(s['max']))} ({len(lat.delays)})</text></g>"
        )
    out.append("</svg>")
    return "".join(out)


def _latency(page: Page) -> str:
    if not page.sessions:
        return ""
    return (
        '<section id="latency"><h2>Reply latency</h2><p class="hint">Per request command word: the dot is '
        "the median, the bar reaches the 95th percentile, the line spans the fastest to the slowest reply "
        f"(log scale).</p>{latency_svg(page.latency, page.names)}</section>"
    )


def _phases(report: Report) -> str:
    phases = report.extra.get("phases")
    if not isinstance(phases, dict) or not phases:
        return ""
    total = sum(float(p.get("seconds", 0)) for p in phases.values()) or 1.0
    rows = []
    bars, at = [], 0.0
    for name, p in phases.items():
        seconds = float(p.get("seconds", 0))
        rows.append(
            [_td(name), _td(p.get("status", "")), _td(p.get("requests", ""), True), _td(f"{seconds:.3f}", True)]
        )
        w = 700 * seconds / total
        bars.append(
            f"<g><title>{escape(name)}: {seconds:.3f} s, {p.get('requests', 0)} requests</title>"
            f'<rect x="{at:.1f}" y="0" width="{max(w, 1):.1f}" height="22" class="ph ph-{escape(name)}"/>'
            + (f'<text x="{at + 4:.1f}" y="15" class="ph-label">{escape(name)}</text>' if w > 60 else "")
            + "</g>"
        )
        at += w
    svg = f'<svg class="phases" viewBox="0 0 700 22" width="700" height="22">{"".join(bars)}</svg>'
    table = _table(("phase", "status", "requests", "seconds"), rows)
    units = report.extra.get("units") or []
    unit_table = ""
    if units:
        tally: dict[str, int] = {}
        for u in units:
            tally[str(u.get("status", ""))] = tally.get(str(u.get("status", "")), 0) + 1
        said = ", ".join(f"{n} {status}" for status, n in sorted(tally.items()))
        unit_table = (
            f"<details><summary>{plural(len(units), 'scenario')}: {escape(said)}</summary>"
            + _table(
                ("scenario", "title", "status", "findings"),
                (
                    [
                        _td(u.get("id", "")),
                        _td(u.get("title", "")),
                        _td(u.get("status", "")),
                        _td(", ".join(u.get("findings", []))),
                    ]
                    for u in units
                ),
            )
            + "</details>"
        )
    return f'<section id="phases"><h2>Phases</h2>{svg}{table}{unit_table}</section>'


def _changes(report: Report) -> str:
    changes = report.extra.get("changes")
    if not isinstance(changes, dict):
        return ""
    rows = []
    for kind, items in changes.items():
        listed = items if isinstance(items, list) else []
        text = ", ".join(
            f"{i.get('rule', '')} {i.get('command') or ''}".strip() if isinstance(i, dict) else str(i) for i in listed
        )
        rows.append([_td(kind.replace("_", " ")), _td(len(listed), True), _td(text)])
    conns = report.extra.get("connections") or []
    conn_table = ""
    if conns:
        keys = [k for k in conns[0] if not isinstance(conns[0][k], dict | list)]
        conn_table = "<h3>Connections</h3>" + _table(keys, ([_td(c.get(k, "")) for k in keys] for c in conns))
    return (
        '<section id="changes"><h2>What changed since the recording</h2>'
        f"{_table(('', 'findings', 'which'), rows)}{conn_table}</section>"
    )


def render_html(report: Report, rules: Iterable[RuleInfo] | None = None, context: RunContext | None = None) -> str:
    """The whole page (``context``: the session's records and how to run again; without it, no timeline)."""
    page = build_page(report, rules, context)
    nav = [("phases", "Phases")] if report.extra.get("phases") else []
    nav += [("changes", "Changes")] if report.extra.get("changes") is not None else []
    nav += [("findings", f"Findings ({len(report.findings)})"), ("timeline", "Timeline")]
    nav += [("latency", "Latency")] if page.sessions else []
    nav += [("rules", "Rules"), ("commands", "Command words")]
    data = _script_json(page.timeline_json()) if page.sessions else "null"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>proto-probe {escape(report.command)}: {report.verdict.upper()}</title>",
        f"<style>{asset('report.css')}</style></head><body>",
        _header(page),
        "<nav>" + " ".join(f'<a href="#{a}">{escape(t)}</a>' for a, t in nav) + "</nav>",
        "<main>",
        _phases(report),
        _changes(report),
        _findings(page),
        _timeline(page),
        _latency(page),
        _rules(page),
        _commands(page),
        "</main>",
        f"<footer>proto-probe {escape(__version__)}, profile {escape(report.profile)}</footer>",
        f'<script type="application/json" id="tl-data">{data}</script>',
        f"<script>{asset('report.js')}</script>",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"
