"""Checking: the rule engine, the registry of rule kinds, the parameter-group state model and the
findings and report they produce.
"""

from __future__ import annotations

from .deliberate import judge
from .engine import RuleEngine
from .findings import Coverage, Finding, Report
from .registry import Rule, rule_kind
from .run import check_records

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
