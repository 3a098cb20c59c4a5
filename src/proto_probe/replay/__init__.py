"""Replay: re-send a recorded session's client frames to another controller and compare.

A pure core (`data`: the profile's masks and replay rules; `plan`: per recorded connection the
frames to send and the replies recorded for them; `compare`: structural differences with paths
through the numeric policy, and fixed / still failing / new findings) inside a thin IO shell
(`driver`: one TCP connection per recorded one, the heartbeat, pacing; `run`: the whole replay
into a `findings.Report`).  `junit` renders a replay report with a test case per recorded
connection and per command word.  See docs/replay.md.
"""

from __future__ import annotations

from .plan import build_plan
from .run import ReplayOptions, ReplayResult, run_replay

__all__ = [
    "ReplayOptions",
    "ReplayResult",
    "build_plan",
    "run_replay",
]
