"""The report as INTERFACE.md's JSON document."""

from __future__ import annotations

import json

from ..check.findings import Report


def render_json(report: Report) -> str:
    return json.dumps(report.to_json(), indent=2, ensure_ascii=False) + "\n"
