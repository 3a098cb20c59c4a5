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

A reproduction file is input like any other: it is checked against
``schemas/certify-reproduction.schema.json`` (and read only up to `MAX_FILE` bytes) before
anything is sent; a file that does not fit is a one-line usage error (exit 2).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Final

import jsonschema

from ..check.findings import Finding
from ..errors import UsageError
from ..protocol.resources import schemas_dir
from .driver import Sent

KIND = "certify-reproduction"
VERSION = 1
SCHEMA_FILE: Final = "certify-reproduction.schema.json"  #: in schemas/
MAX_FILE: Final = 64 << 20  #: bytes of a reproduction file read at most (certify writes some KiB)


@cache
def _validator() -> jsonschema.Draft202012Validator:
    schema = json.loads((schemas_dir() / SCHEMA_FILE).read_text(encoding="utf-8"))
    return jsonschema.Draft202012Validator(schema)


def _misfit(doc: Any) -> str | None:
    """Where and how ``doc`` does not fit the reproduction file's schema (None when it does)."""
    error = jsonschema.exceptions.best_match(_validator().iter_errors(doc))
    if error is None:
        return None
    where = "/".join(str(p) for p in error.absolute_path) or "the top level"
    message = error.message if len(error.message) <= 160 else error.message[:157] + "..."
    return f"at {where}: {message}"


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
        with Path(path).open("rb") as f:
            data = f.read(MAX_FILE + 1)
    except OSError as exc:
        raise UsageError(f"cannot read reproduction file {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE:
        raise UsageError(f"reproduction file {path} is over {MAX_FILE} bytes: not one certify wrote")
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise UsageError(f"reproduction file {path} is not JSON: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict) or doc.get("kind") != KIND:
        raise UsageError(f'{path} is not a certify reproduction file (no "kind": "{KIND}")')
    if doc.get("version") != VERSION:
        raise UsageError(f"reproduction file {path} has version {doc.get('version')!r}, expected {VERSION}")
    try:
        misfit = _misfit(doc)
    except RecursionError:  # a payload nested too deep to validate: certify never writes one
        misfit = "nested too deep"
    if misfit is not None:
        raise UsageError(f"reproduction file {path} does not fit its schema ({SCHEMA_FILE}): {misfit}")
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
