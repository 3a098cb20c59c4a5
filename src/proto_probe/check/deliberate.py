"""Frames a certifier broke on purpose, and how a check of its recording judges them (pure).

certify's robustness phase sends malformed frames and requests breaking their schema, to see
how the controller reacts.  It marks them in its recording (`recording.layout.DELIBERATE_TOPIC`, one
`trace.marks.Deliberate` per case: the case, its command word and the seq numbers of the records that belong
to it: the broken bytes, a probe the controller did not answer after them, what the controller
sent before answering the probe).  ``check`` of that recording reads the marks back and judges as
certify did:

- a client-side finding about a marked record is the certifier's own doing, not a client
  deviation: it is set aside (listed in the report's ``deliberate`` entry, not a finding, and not
  counted as a failure in the coverage);
- a controller-side finding about a marked record is the controller's reaction to broken input,
  which the spec does not document: at most a warning (certify's ROBUST-* checks are warnings too).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from ..trace.marks import Deliberate
from .findings import Coverage, Finding

#: appended to a controller finding about a deliberately broken frame
REACTION_NOTE = "reaction to a frame certify broke on purpose ({case}): not documented, hence at most a warning"


@dataclass
class Judged:
    """The findings of one recording after its deliberate frames were taken into account."""

    findings: list[Finding]
    aside: list[Finding] = field(default_factory=list)  #: client findings about our own broken bytes
    softened: int = 0  #: controller findings lowered to warnings

    def summary(self, recording: str, marks: Sequence[Deliberate]) -> dict[str, Any]:
        """The report's ``deliberate`` entry for this recording."""
        by_rule: dict[str, int] = {}
        for f in self.aside:
            by_rule[f.rule] = by_rule.get(f.rule, 0) + 1
        return {
            "recording": recording,
            "cases": len(marks),
            "frames": len({n for m in marks for n in m.frames}),
            "set_aside": dict(sorted(by_rule.items())),
            "softened": self.softened,
        }


def judge(findings: Iterable[Finding], marks: Sequence[Deliberate], coverage: Coverage | None = None) -> Judged:
    """Set aside the client findings about marked records, soften the controller ones (see above).

    ``coverage`` (the recording's) stops counting the set-aside findings as failures.
    """
    case_of: dict[int, str] = {}
    for m in marks:
        for n in m.frames:
            case_of.setdefault(n, m.case)
    out = Judged([])
    for f in findings:
        cases = [case_of[n] for n in f.frames if n in case_of]
        if not cases:
            out.findings.append(f)
        elif f.side == "client":
            out.aside.append(f)
            counts = None if coverage is None else coverage.rules.get(f.rule)
            if counts is not None and counts.get("failed", 0) > 0:
                counts["failed"] -= 1
        else:
            if f.severity == "error":
                out.softened += 1
            note = REACTION_NOTE.format(case=cases[0])
            out.findings.append(replace(f, severity="warning", message=f"{f.message} ({note})"))
    return out
