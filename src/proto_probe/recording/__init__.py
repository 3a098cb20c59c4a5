"""MCAP recordings: the layout, the writer (a chunked file with a fast path), and the reader."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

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


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "McapFile",
    "McapWriter",
    "mcap_metadata",
    "read_deliberate",
    "read_mcap",
]
