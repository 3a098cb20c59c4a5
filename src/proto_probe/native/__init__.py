"""The optional native fast path (`_native`, C, built at install time by hatch_build.py).

``NATIVE`` is the module, or None when it was not built (no C compiler at install time) or
``PROTO_PROBE_NATIVE=0`` is set (to compare, or to rule it out).  Everything that uses it has a
Python path that gives the same result; the native one is only faster.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from types import ModuleType
from typing import Any

from ..wire.frame import Fill, FrameCut


def _load() -> ModuleType | None:
    if os.environ.get("PROTO_PROBE_NATIVE", "1") == "0":
        return None
    try:
        from . import _native
    except ImportError:
        return None
    return _native


NATIVE = _load()

#: the native JSON check for `wire.streams`' decoders (True only for a payload that certainly is JSON),
#: None without the module; the shells that decode hand it in (`certainly_json`)
json_valid: Callable[[bytes], bool] | None = None if NATIVE is None else NATIVE.json_valid
#: the native frame cutter (`wire.frame.FrameCut`) and slot filler (`wire.frame.Fill`), None without the
#: module; handed in the same way (`cut_frames`, `fill`)
cut_frames: FrameCut | None = None if NATIVE is None else NATIVE.cut_frames
fill: Fill | None = None if NATIVE is None else NATIVE.fill
#: the check engine's lane for contents it judged before (`check.engine.RuleEngine.feed_many`), None
#: without the module
engine_lane: Callable[[list[Any], int, tuple[Any, ...]], int] | None = None if NATIVE is None else NATIVE.engine_lane
