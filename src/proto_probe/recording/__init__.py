"""MCAP recordings: the layout, the writer (a chunked file with a fast path), and the reader."""

from __future__ import annotations

from .chunked import McapFile
from .reader import mcap_metadata, read_deliberate, read_mcap
from .writer import McapWriter

__all__ = [
    "McapFile",
    "McapWriter",
    "mcap_metadata",
    "read_deliberate",
    "read_mcap",
]
