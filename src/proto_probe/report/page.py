"""The HTML report's data model: a `Report` and the session it judged, arranged for the page (pure).

`RunContext` is what a command hands over beside the report: the records of every session the
findings point into (by the name a finding's ``evidence.recording`` gives), the profile, the reply
timeout and the command line that reproduces the run.  `build_page` numbers the findings, resolves
their evidence frames, builds each session's timeline rows (`timeline`) and the reply latencies;
`html.render_html` turns the result into the page.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..check.findings import Finding, Report
from ..protocol.catalog import Profile
from ..protocol.numeric import dotted, format_path
from ..trace.messages import Message, MessageReader
from ..trace.records import Record
from ..wire.frame import Frame, PayloadError
from . import RuleInfo, by_rule, rule_index
from .timeline import Latency, SessionRows, Tables, session_rows

FLAG_ERROR, FLAG_WARNING = 1, 2
#: findings per rule shown with their evidence decoded; the rest list their frames, linked to the timeline
DECODED_PER_RULE = 25


@dataclass(frozen=True)
class RunContext:
    """What the page shows beside the report (see the module docstring)."""

    profile: Profile
    sessions: Mapping[str, Sequence[Record]] = field(default_factory=dict)
    command_line: str = ""
    reply_timeout: float | None = None


@dataclass(frozen=True)
class Evidence:
    """One frame behind a finding, as the finding shows it."""

    seq: int
    session: int  #: index of its session in `Page.sessions`, -1 when the frame is not in any
    record: Record | None
    message: Message | None
    highlight: frozenset[str]  #: dotted payload paths the finding is about


@dataclass(frozen=True)
class Numbered:
    number: int  #: 1, 2, ... in the page's order (errors' rules first)
    finding: Finding
    evidence: tuple[Evidence, ...]
    decoded: bool = True  #: whether the page shows the evidence decoded (`DECODED_PER_RULE`)


@dataclass
class Page:
    report: Report
    rules: dict[str, RuleInfo]
    groups: dict[str, list[Numbered]]  #: rule id -> its findings
    sessions: list[SessionRows]
    tables: Tables
    latency: dict[str, Latency]  #: request command word -> its reply delays over every session
    command_line: str
    names: dict[str, str]  #: command word -> spec name

    @property
    def findings(self) -> list[Numbered]:
        return [n for group in self.groups.values() for n in group]

    def by_command(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for n in self.findings:
            if n.finding.command:
                out.setdefault(n.finding.command, []).append(n.number)
        return out

    def timeline_json(self) -> dict[str, Any]:
        """The data the page's script renders: the sessions' columns, command words, payloads, findings."""
        links: list[dict[str, list[int]]] = [{} for _ in self.sessions]
        for n in self.findings:
            for e in n.evidence:
                if e.session >= 0 and e.record is not None:
                    row = self.sessions[e.session].index[e.seq]
                    links[e.session].setdefault(str(row), []).append(n.number)
        return {
            "commands": self.tables.commands,
            "names": [self.names.get(c, "") for c in self.tables.commands],
            "payloads": self.tables.payloads,
            "sessions": [{**s.to_json(), "findings": link} for s, link in zip(self.sessions, links, strict=True)],
        }


def _session_of(f: Finding, names: Sequence[str]) -> int:
    if f.recording is not None and f.recording in names:
        return names.index(f.recording)
    return 0 if len(names) == 1 and f.recording is None else -1


def payload_paths(value: Any, path: tuple[str | int, ...] = ()) -> Iterable[tuple[str | int, ...]]:
    """Every path into a JSON value (objects' keys, arrays' indexes), parents before children."""
    if path:
        yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from payload_paths(v, (*path, str(k)))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from payload_paths(v, (*path, i))


def highlights(f: Finding, message: Message | None) -> frozenset[str]:
    """The payload paths a finding is about: its frame's schema issues, and the paths its text names."""
    if message is None or message.payload is None:
        return frozenset()
    text = " ".join((f.message, *f.details))
    out = {i.path for i in message.issues if i.path and i.path in text}
    for p in payload_paths(message.payload):
        # a field named alone ("robot 1") is too common a word: it counts when the text names it as
        # a field ("robot: ...", "field robot"); a path with parts ("status.O", "pos[3]") counts as named
        after = r"(?![\w\[]|\.\w)" if len(p) > 1 else r"(?=:)"
        for spelled in {format_path(p), dotted(p)}:
            if re.search(rf"(?<![\w.\[]){re.escape(spelled)}{after}", text) or (
                len(p) == 1 and re.search(rf"\bfield {re.escape(spelled)}\b", text)
            ):
                out.add(dotted(p))
    return frozenset(out)


def _phase_starts(report: Report) -> dict[int, str]:
    """certify's phases by the seq of their first record in its recording (``first_record``)."""
    phases = report.extra.get("phases")
    out: dict[int, str] = {}
    for name, entry in phases.items() if isinstance(phases, dict) else ():
        first = entry.get("first_record") if isinstance(entry, dict) else None
        if isinstance(first, int) and not isinstance(first, bool):
            out[first] = str(name)
    return out


def build_page(report: Report, rules: Iterable[RuleInfo] | None, context: RunContext | None) -> Page:
    """The page's data: see the module docstring."""
    names = list(context.sessions) if context is not None else []
    groups: dict[str, list[tuple[int, Finding]]] = {}
    number = 0
    for rule, findings in by_rule(report).items():
        for f in findings:
            number += 1
            groups.setdefault(rule, []).append((number, f))
    flags: list[dict[int, int]] = [{} for _ in names]
    for pairs in groups.values():
        for _, f in pairs:
            s = _session_of(f, names)
            if s >= 0:
                bit = FLAG_ERROR if f.severity == "error" else FLAG_WARNING
                for seq in f.frames:
                    flags[s][seq] = flags[s].get(seq, 0) | bit
    tables = Tables()
    sessions: list[SessionRows] = []
    spelled: dict[str, str] = {}
    latency: dict[str, Latency] = {}
    reader: MessageReader | None = None
    if context is not None:
        reader = MessageReader(context.profile)
        for i, name in enumerate(names):
            rows = session_rows(
                name,
                context.sessions[name],
                context.profile,
                tables,
                reply_timeout=context.reply_timeout,
                flags=flags[i],
                phases=_phase_starts(report) if name == report.extra.get("recording") else None,
            )
            sessions.append(rows)
            for word, lat in rows.latency.items():
                total = latency.setdefault(word, Latency(word))
                total.delays += lat.delays
                total.late += lat.late
        spelled = {w: context.profile.name_of(int(w, 16)) or "" for w in tables.commands}
    numbered: dict[str, list[Numbered]] = {}
    for rule, pairs in groups.items():
        for position, (n, f) in enumerate(pairs):
            decoded = position < DECODED_PER_RULE
            s = _session_of(f, names)
            evidence = []
            for seq in f.frames:
                record = message = None
                if s >= 0 and context is not None and reader is not None:
                    row = sessions[s].index.get(seq)
                    if row is not None:
                        record = context.sessions[names[s]][row]
                        item = record.item
                        if decoded and isinstance(item, Frame | PayloadError):
                            message = reader.read(record, item)
                marked = highlights(f, message) if decoded else frozenset()
                evidence.append(Evidence(seq, s if record is not None else -1, record, message, marked))
            numbered.setdefault(rule, []).append(Numbered(n, f, tuple(evidence), decoded))
    return Page(
        report,
        rule_index(rules),
        numbered,
        sessions,
        tables,
        dict(sorted(latency.items())),
        context.command_line if context is not None else "",
        spelled,
    )
