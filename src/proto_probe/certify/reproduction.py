"""Reproduction files: what certify sent in each unit of work that failed, to send again exactly.

A reproduction file is JSON::

    {"tool": "proto-probe", "kind": "certify-reproduction", "version": 1,
     "profile": "rtl-22.07", "seed": 1234, "target": "127.0.0.1:6001",
     "options": {"robot": 1, "conveyors": [8, 9], "allow_motion": false, "timeout": 2.0, ...},
     "cases": [{"name": "exploration (shrunk)", "findings": [{"rule": ..., "command": ..., "message": ...}],
                "steps": [{"command": "0x4836", "payload": {...}},
                          {"command": "0x4801", "payload": {...}, "invalid": true},
                          {"raw": "4e66...", "label": "a 0x4812 frame with a bad CRC"},
                          {"idle": 3.0}]}]}

Each case starts with the reset sequence, so it needs nothing before it.  ``certify --reproduce
FILE`` re-sends every step in order (with the heartbeat, through the same safety gate, which is
built from the command line's ``--robot``/``--conveyor``/``--allow-motion``) and re-checks the
exchanges with the shared rules and the model.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..check.findings import Finding
from ..errors import UsageError
from .driver import Sent

KIND = "certify-reproduction"
VERSION = 1


@dataclass(frozen=True)
class ReproCase:
    name: str
    steps: tuple[Sent, ...]
    findings: tuple[dict[str, Any], ...] = ()


@dataclass(frozen=True)
class Reproduction:
    profile: str
    seed: int | None
    target: str
    options: dict[str, Any] = field(default_factory=dict)
    cases: tuple[ReproCase, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "tool": "proto-probe",
            "kind": KIND,
            "version": VERSION,
            "profile": self.profile,
            "seed": self.seed,
            "target": self.target,
            "options": self.options,
            "cases": [
                {"name": c.name, "findings": list(c.findings), "steps": [s.to_json() for s in c.steps]}
                for c in self.cases
            ],
        }


def case_of(name: str, steps: Sequence[Sent], findings: Sequence[Finding]) -> ReproCase:
    return ReproCase(
        name, tuple(steps), tuple({"rule": f.rule, "command": f.command, "message": f.message} for f in findings)
    )


def write_reproduction(path: Path, repro: Reproduction) -> None:
    try:
        path.write_text(json.dumps(repro.to_json(), indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot write reproduction file {path}: {exc.strerror or exc}") from None


def read_reproduction(path: str | Path) -> Reproduction:
    """A reproduction file; UsageError when it cannot be read or is not one."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"cannot read reproduction file {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise UsageError(f"reproduction file {path} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("kind") != KIND:
        raise UsageError(f'{path} is not a certify reproduction file (no "kind": "{KIND}")')
    if doc.get("version") != VERSION:
        raise UsageError(f"reproduction file {path} has version {doc.get('version')!r}, expected {VERSION}")
    try:
        cases = tuple(
            ReproCase(str(c["name"]), tuple(Sent.from_json(s) for s in c["steps"]), tuple(c.get("findings", ())))
            for c in doc["cases"]
        )
        return Reproduction(
            str(doc["profile"]), doc.get("seed"), str(doc.get("target", "")), dict(doc.get("options", {})), cases
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"reproduction file {path} is malformed: {exc}") from None
