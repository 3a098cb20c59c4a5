"""Certification: a run of scenarios, Hypothesis exploration and robustness cases against a
controller, with its options, plan, expected state, safety gate, strategies and client.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .run import Certification


#: imported on first use: importing a submodule (the CLI's options) loads no Hypothesis
__getattr__, __dir__ = lazy_exports(__name__, {"Certification": "run"}, globals())

__all__ = [
    "Certification",
]
