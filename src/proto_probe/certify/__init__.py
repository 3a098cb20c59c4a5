"""Certification: a run of scenarios, Hypothesis exploration and robustness cases against a
controller, with its options, plan, expected state, safety gate, strategies and client.
"""

from __future__ import annotations

from .run import Certification

__all__ = [
    "Certification",
]
