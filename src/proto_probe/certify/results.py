"""The findings of one certification run: collected live, rolled up once at the end (pure).

Two sources report: the shared rule engine (the same rules as ``check``) and certify's own
checks (MODEL-*, ROBUST-*, SCENARIO-EXPECT).  The roll-up

1. sets aside the shared rules' findings about frames certify broke on purpose in the
   robustness phase (they judge our bytes, not the controller; the robustness log lists them),
   except the rules the plan keeps (a controller closing the connection on them);
2. merges repeats: one finding per rule, command and message shape (numbers and quoted values
   aside), with the evidence frames of the first occurrences and how often it was seen;
3. folds each of certify's findings into the shared rule's finding that reports the same defect
   (the plan's ``same_as``, or the same command with overlapping evidence), unless that would
   lower its severity, so that one defect is one finding.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Literal

from ..check.findings import Finding
from .plan import CertifyRule

Source = Literal["engine", "certify"]
MAX_FRAMES = 32  #: evidence frames kept per rolled-up finding
MAX_KEPT = 64  #: occurrences kept per key (the rest are counted)
_SEVERITY_RANK = {"warning": 0, "error": 1}
_VARIABLE = re.compile(r"'[^']*'|\"[^\"]*\"|-?\b\d+(?:\.\d+)?(?:e[-+]?\d+)?\b|\b0x[0-9A-Fa-f]+\b")

Key = tuple[str, str | None, str]


def finding_key(finding: Finding) -> Key:
    """What makes two findings the same defect: rule, command and the message's shape."""
    return finding.rule, finding.command, _VARIABLE.sub("#", finding.message)


def own_key(finding: Finding) -> Key:
    """The same for certify's own findings, whose messages say what differs before the details."""
    return finding.rule, finding.command, _VARIABLE.sub("#", finding.message.split(": ", 1)[0])


@dataclass(frozen=True, slots=True)
class Occurrence:
    finding: Finding
    source: Source
    unit: str  #: the scenario, exploration or robustness case it came from


class FindingLog:
    """Every finding of a run as it happened (thread-safe: the engine reports from the reader)."""

    def __init__(self, rules: Mapping[str, CertifyRule]) -> None:
        self.rules = rules
        self._lock = threading.Lock()
        self._by_key: dict[Key, list[Occurrence]] = {}
        self._counts: dict[Key, int] = {}
        self._order: list[Key] = []
        self._all: list[Finding] = []
        self.unit = ""

    def key(self, finding: Finding) -> Key:
        return own_key(finding) if finding.rule in self.rules else finding_key(finding)

    def add(self, findings: Iterable[Finding], source: Source) -> list[Finding]:
        """Record findings; returns those whose key is new (not seen before in this run)."""
        new = []
        with self._lock:
            for f in findings:
                key = self.key(f)
                seen = self._by_key.get(key)
                if seen is None:
                    seen = self._by_key[key] = []
                    self._order.append(key)
                    new.append(f)
                self._counts[key] = self._counts.get(key, 0) + 1
                self._all.append(f)
                if len(seen) < MAX_KEPT:
                    seen.append(Occurrence(f, source, self.unit))
        return new

    def mark(self) -> int:
        """A position in the run's findings, for `since`."""
        with self._lock:
            return len(self._all)

    def since(self, mark: int) -> list[Finding]:
        with self._lock:
            return self._all[mark:]

    def keys(self) -> set[Key]:
        with self._lock:
            return set(self._by_key)

    def occurrences(self) -> list[Occurrence]:
        with self._lock:
            return [o for k in self._order for o in self._by_key[k]]

    def units_of(self, key: Key) -> list[str]:
        with self._lock:
            return list(dict.fromkeys(o.unit for o in self._by_key.get(key, ())))

    def count(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def roll_up(
        self,
        deliberate: frozenset[int] = frozenset(),
        kept_rules: frozenset[str] = frozenset(),
    ) -> tuple[list[Finding], list[Finding]]:
        """(the report's findings, the shared rules' findings set aside as about our own bytes)."""
        engine: dict[Key, list[Finding]] = {}
        ours: dict[Key, list[Finding]] = {}
        aside: list[Finding] = []
        for o in self.occurrences():
            f = o.finding
            if o.source == "engine" and f.rule not in kept_rules and deliberate.intersection(f.frames):
                aside.append(f)
                continue
            (engine if o.source == "engine" else ours).setdefault(self.key(f), []).append(f)
        shared = [_merge(fs) for fs in engine.values()]
        own = [_merge(fs) for fs in ours.values()]
        own = _fold(own, shared, self.rules)
        own = _fold_own(own)
        return shared + own, aside


def _merge(findings: list[Finding]) -> Finding:
    first = findings[0]
    frames = sorted({n for f in findings for n in f.frames})
    if len(frames) > MAX_FRAMES:
        frames = frames[:MAX_FRAMES]
    message = first.message if len(findings) == 1 else f"{first.message} (seen {len(findings)} times)"
    return replace(first, frames=tuple(frames), message=message)


def _absorb(into: Finding, other: Finding) -> Finding:
    frames = sorted(set(into.frames) | set(other.frames))[:MAX_FRAMES]
    return replace(into, frames=tuple(frames))


def _fold(own: list[Finding], shared: list[Finding], rules: Mapping[str, CertifyRule]) -> list[Finding]:
    """Merge each of our findings into the shared finding that reports the same defect."""
    left = []
    for f in own:
        rule = rules.get(f.rule)
        same_as = rule.same_as if rule is not None else None
        target = None
        for i, s in enumerate(shared):
            if s.command != f.command or _SEVERITY_RANK[s.severity] < _SEVERITY_RANK[f.severity]:
                continue
            if s.rule == same_as or set(s.frames) & set(f.frames):
                target = i
                break
        if target is None:
            left.append(f)
        else:
            shared[target] = _absorb(shared[target], f)
    return left


def _fold_own(own: list[Finding]) -> list[Finding]:
    """A scenario expectation that failed along with a model check on the same exchange is one defect."""
    out: list[Finding | None] = list(own)
    for j, f in enumerate(own):
        if f.rule != "SCENARIO-EXPECT":
            continue
        for i, m in enumerate(out):
            if m is None or m.rule == "SCENARIO-EXPECT" or m.command != f.command:
                continue
            if set(m.frames) & set(f.frames) and _SEVERITY_RANK[m.severity] >= _SEVERITY_RANK[f.severity]:
                out[i], out[j] = _absorb(m, f), None
                break
    return [f for f in out if f is not None]
