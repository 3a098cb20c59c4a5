"""The replay's own lines of the terminal output: what was replayed, fixed / still failing / new."""

from __future__ import annotations

from collections.abc import Sequence

from ..check.findings import Finding
from ..report import plural
from .run import ReplayResult


def _keys(findings: Sequence[Finding]) -> str:
    seen = dict.fromkeys(f"{f.rule} {f.command or '-'}" for f in findings)
    return ", ".join(seen) or "none"


def summary_text(result: ReplayResult) -> str:
    conns = [o for o in result.connections if o.result is not None]
    sent = sum(o.result.sent for o in conns if o.result is not None)
    skipped = [s for o in result.connections for s in o.skipped]
    lines = [
        f"replayed {plural(len(conns), 'connection')} of {plural(len(result.connections), 'recorded connection')}, "
        f"{plural(sent, 'frame')} sent, {len(skipped)} skipped"
    ]
    for s in skipped:
        word = "(no frame)" if s.command is None else f"0x{s.command:04X}"
        lines.append(f"  skipped frame #{s.seq} {word}: {s.skipped}")
    c = result.changes
    lines.append(f"fixed: {_keys(c.fixed)}")
    lines.append(f"still failing: {_keys(c.still)}")
    lines.append(f"new: {_keys(c.new)}")
    if result.aborted is not None:
        lines.append(f"aborted: {result.aborted}")
    return "\n".join(lines) + "\n"
