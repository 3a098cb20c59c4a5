"""Checking: the rule engine, the registry of rule kinds, the parameter-group state model and the
findings and report they produce.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .deliberate import judge
    from .engine import RuleEngine
    from .findings import Coverage, Finding, Report
    from .registry import Rule, rule_kind
    from .run import check_records

#: where each export lives: imported on first use, so that a submodule (``check.findings``) loads alone
_HOMES = {
    "judge": "deliberate",
    "RuleEngine": "engine",
    "Coverage": "findings",
    "Finding": "findings",
    "Report": "findings",
    "Rule": "registry",
    "rule_kind": "registry",
    "check_records": "run",
}


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "Coverage",
    "Finding",
    "Report",
    "Rule",
    "RuleEngine",
    "check_records",
    "judge",
    "rule_kind",
]
