"""The reference controller simulator: `state` (pure behaviour), `faults` (injected defects),
`server` (the asyncio TCP shell and `running_sim`)."""

from __future__ import annotations

from .faults import FAULTS
from .state import Controller
from .variation import Variation

__all__ = [
    "FAULTS",
    "Controller",
    "Variation",
]
