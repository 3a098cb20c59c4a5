"""A process checking many files compiles the profile's validators once (the second check compiles none).

Compiling a schema costs about a millisecond, most of a small check's time: ``pytest
--proto-probe-check`` and the fuzz campaign check thousands of files in one process."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import fastjsonschema
import pytest

from proto_probe.check.files import check_files
from proto_probe.protocol.catalog import load_profile

CAPTURES = Path(__file__).resolve().parents[2] / "captures"


def test_a_second_check_compiles_no_validator(monkeypatch: pytest.MonkeyPatch) -> None:
    profile = load_profile()
    files = [CAPTURES / "sim-scenarios.mcap", CAPTURES / "sim-calc-early.pcapng"]
    first = check_files(files, profile)
    compiled: list[Any] = []
    real = fastjsonschema.compile

    def counting(schema: Any, *args: Any, **kwargs: Any) -> Any:
        compiled.append(schema)
        return real(schema, *args, **kwargs)

    monkeypatch.setattr(fastjsonschema, "compile", counting)
    again = check_files(files, profile)
    assert compiled == []
    assert again.report.exit_code == first.report.exit_code
    assert [f.rule for f in again.report.findings] == [f.rule for f in first.report.findings]
