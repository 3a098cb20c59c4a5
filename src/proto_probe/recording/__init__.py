"""MCAP recordings: the layout, the writer (a chunked file with a fast path), and the reader."""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .chunked import McapFile
    from .reader import mcap_metadata, read_deliberate, read_mcap
    from .writer import McapWriter

#: where each export lives: imported on first use, so that `layout` alone (a capture's reader) loads no mcap
_HOMES = {
    "McapFile": "chunked",
    "mcap_metadata": "reader",
    "read_deliberate": "reader",
    "read_mcap": "reader",
    "McapWriter": "writer",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f".{home}", __name__), name)


__all__ = [
    "McapFile",
    "McapWriter",
    "mcap_metadata",
    "read_deliberate",
    "read_mcap",
]
