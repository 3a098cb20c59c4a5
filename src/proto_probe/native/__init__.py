"""The optional native fast path (`_native`, C, built at install time by hatch_build.py).

``NATIVE`` is the module, or None when it was not built (no C compiler at install time) or
``PROTO_PROBE_NATIVE=0`` is set (to compare, or to rule it out).  Everything that uses it has a
Python path that gives the same result; the native one is only faster.
"""

from __future__ import annotations

import os
from types import ModuleType


def _load() -> ModuleType | None:
    if os.environ.get("PROTO_PROBE_NATIVE", "1") == "0":
        return None
    try:
        from . import _native
    except ImportError:
        return None
    return _native


NATIVE = _load()
