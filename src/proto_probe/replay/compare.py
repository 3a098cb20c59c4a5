"""Recorded reply against new reply: a structural JSON diff with paths (pure).

The policy (docs/replay.md):

- numbers compare by the one numeric policy (`protocol.numeric`): ``8`` is ``8.0``, a bool is
  never a number; two integral numbers (ids, times in ms, counts) compare exactly, any other
  pair within the profile's tolerance of stored numbers (so the two standard degree formulas
  agree); key order and spelling never matter (payloads are compared parsed);
- a masked path (live fields, ``--ignore``) is not compared by value, but it must still be there
  with the same JSON type (an encoder value sent as a string is a difference);
- a field the recorded reply had and the new one lacks, another JSON type, another value, a
  list of another length: differences (errors);
- a field the new reply has and the recorded one lacked is an *addition*: firmware adds fields
  between releases and the spec is silent on them, so it is an observation (a warning), never
  an error;
- no reply where one was recorded, a reply where none was, another command word, a reply with
  a bad CRC where a valid one was: differences.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ..check.findings import Finding
from ..protocol.catalog import hexword
from ..protocol.numeric import EXACT, FieldPath, Tolerance, as_int, format_path, json_type, render, same
from .plan import Seen, Step

ChangeKind = Literal["changed", "missing", "type", "added"]


@dataclass(frozen=True, slots=True)
class Change:
    path: FieldPath
    kind: ChangeKind
    recorded: Any = None
    now: Any = None

    def __str__(self) -> str:
        where = format_path(self.path) or "(payload)"
        if self.kind == "missing":
            return f"{where}: recorded {render(self.recorded)}, now missing"
        if self.kind == "added":
            return f"{where}: not recorded, now {render(self.now)}"
        return f"{where}: recorded {render(self.recorded)}, now {render(self.now)}"


def _masked(path: FieldPath, masks: Sequence[FieldPath]) -> bool:
    return any(path[: len(m)] == m for m in masks)


def diff(
    recorded: Any,
    now: Any,
    tol: Tolerance,
    masks: Sequence[FieldPath] = (),
    ignored: Sequence[FieldPath] = (),
    path: FieldPath = (),
) -> list[Change]:
    """Every place where ``now`` differs from ``recorded`` (see the module docstring): ``masks``
    are compared by presence and JSON type only, ``ignored`` not at all."""
    if recorded is now:  # one parse of the same bytes (the reader's cache): equal, nothing to compare
        return []
    if ignored and _masked(path, ignored):
        return []
    tr, tn = json_type(recorded), json_type(now)
    if tr != tn:
        return [Change(path, "type", recorded, now)]
    if _masked(path, masks):
        return []
    if tr == "object":
        out: list[Change] = []
        for key, value in recorded.items():
            if key not in now:
                if not (ignored and _masked((*path, key), ignored)):
                    out.append(Change((*path, key), "missing", value))
            else:
                out += diff(value, now[key], tol, masks, ignored, (*path, key))
        out += [
            Change((*path, k), "added", None, v)
            for k, v in now.items()
            if k not in recorded and not (ignored and _masked((*path, k), ignored))
        ]
        return out
    if tr == "array":
        if len(recorded) != len(now):
            return [Change(path, "changed", recorded, now)]
        out = []
        for i, (a, b) in enumerate(zip(recorded, now, strict=True)):
            out += diff(a, b, tol, masks, ignored, (*path, i))
        return out
    if tr == "number" and as_int(recorded) is not None and as_int(now) is not None:
        tol = EXACT  # integral on both sides (ids, times, counts): exact, though 8 is still 8.0
    return [] if same(recorded, now, tol) else [Change(path, "changed", recorded, now)]


@dataclass(frozen=True, slots=True)
class Difference:
    """One exchange that went otherwise than recorded (becomes a REPLAY-DIFF finding)."""

    step: Step
    command: int | None  #: the reply's word for a content difference, else the request's
    message: str
    changes: tuple[Change, ...] = ()
    now: Seen | None = None
    severity: Literal["error", "warning"] = "error"


def _word(command: int | None) -> str:
    return "(no frame)" if command is None else hexword(command)


def compare_step(step: Step, now: Seen, extra: Iterable[Seen], tol: Tolerance) -> list[Difference]:
    """The differences of one re-sent frame: its reply, and replies that answered nothing."""
    out: list[Difference] = []
    rec = step.recorded
    asked = _word(step.command)
    if rec.kind == "unknown" or now.kind == "unknown":
        pass  # the recording (or the replay) ended before the reply was due: nothing to compare
    elif rec.kind == "reply" and now.kind == "reply":
        if rec.command != now.command:
            out.append(
                Difference(
                    step,
                    step.command,
                    f"{asked} answered by {_word(now.command)}, recorded {_word(rec.command)}",
                    now=now,
                )
            )
        else:
            changes = diff(rec.payload, now.payload, tol, step.masked, step.ignored)
            errors = tuple(c for c in changes if c.kind != "added")
            if errors:
                text = "; ".join(str(c) for c in errors[:4])
                if len(errors) > 4:
                    text += f"; and {len(errors) - 4} more"
                out.append(Difference(step, rec.command, f"{_word(rec.command)} to {asked}: {text}", errors, now))
            added = tuple(c for c in changes if c.kind == "added")
            if added:
                out.append(
                    Difference(
                        step,
                        rec.command,
                        f"{_word(rec.command)} to {asked} carries field(s) not recorded: "
                        + ", ".join(format_path(c.path) for c in added),
                        added,
                        now,
                        "warning",
                    )
                )
    elif rec.kind != now.kind or (rec.kind == "corrupt" and rec.command != now.command):
        out.append(Difference(step, step.command, f"{asked}: {_told(rec)} recorded, now {_told(now)}", now=now))
    if not step.extra and not extra:
        return out
    recorded_extra = Counter(s.command for s in step.extra)
    now_extra = Counter(s.command for s in extra)
    if recorded_extra != now_extra:
        more = now_extra - recorded_extra
        fewer = recorded_extra - now_extra
        parts = [f"{n} unsolicited {_word(c)} not recorded" for c, n in sorted(more.items(), key=_key)]
        parts += [f"{n} unsolicited {_word(c)} recorded, not sent now" for c, n in sorted(fewer.items(), key=_key)]
        first = next(iter(extra), None)
        out.append(Difference(step, step.command, f"after {asked}: " + "; ".join(parts), now=first))
    return out


def _key(item: tuple[int | None, int]) -> int:
    return -1 if item[0] is None else item[0]


def _told(seen: Seen) -> str:
    if seen.kind == "reply":
        return f"reply {_word(seen.command)}"
    if seen.kind == "corrupt":
        return f"reply {_word(seen.command)} with a bad CRC"
    return "no reply"


# -- fixed / still failing / new -------------------------------------------------------------------

FindingKey = tuple[str, str | None]


def key_of(f: Finding) -> FindingKey:
    return (f.rule, f.command)


@dataclass(frozen=True, slots=True)
class Changes:
    """The recording's findings against the replayed session's, by (rule, command word)."""

    fixed: tuple[Finding, ...]  #: the recording showed it, the target no longer does
    still: tuple[Finding, ...]  #: both show it (the new session's findings)
    new: tuple[Finding, ...]  #: only the target shows it

    def to_json(self) -> dict[str, list[dict[str, Any]]]:
        return {
            name: [{"rule": f.rule, "command": f.command, "severity": f.severity, "message": f.message} for f in group]
            for name, group in (("fixed", self.fixed), ("still_failing", self.still), ("new", self.new))
        }


def classify(old: Sequence[Finding], new: Sequence[Finding]) -> Changes:
    old_keys = {key_of(f) for f in old}
    new_keys = {key_of(f) for f in new}
    fixed: dict[FindingKey, Finding] = {}
    for f in old:
        if key_of(f) not in new_keys:
            fixed.setdefault(key_of(f), f)
    return Changes(
        tuple(fixed.values()),
        tuple(f for f in new if key_of(f) in old_keys),
        tuple(f for f in new if key_of(f) not in old_keys),
    )
