"""Certification: a run of scenarios, Hypothesis exploration and robustness cases against a
controller, with its options, plan, expected state, safety gate, strategies and client.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .run import Certification


def __getattr__(name: str) -> Any:
    """``Certification`` on first use: importing a submodule (the CLI's options) loads no Hypothesis."""
    if name == "Certification":
        from .run import Certification

        return Certification
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Certification",
]
