"""The sample captures shipped in captures/ decode and check as their README says."""

from __future__ import annotations

import json
from pathlib import Path

from tests.helpers.cli import CliRunner

CAPTURES = Path(__file__).resolve().parents[2] / "captures"


def test_the_clean_recording_passes(cli: CliRunner, tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    proc = cli("check", str(CAPTURES / "sim-scenarios.mcap"), "--report", str(report))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    doc = json.loads(report.read_text())
    assert doc["verdict"] == "pass" and doc["findings"] == []
    assert doc["coverage"]["commands"]["0x4810"]["sent"] >= 1


def test_the_faulty_capture_fails_on_the_defect_only(cli: CliRunner, tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    proc = cli("check", str(CAPTURES / "sim-calc-early.pcapng"), "--report", str(report))
    assert proc.returncode == 1
    findings = json.loads(report.read_text())["findings"]
    assert findings and {(f["rule"], f["command"]) for f in findings} == {("WF-CALC-3POINTS", "0x4810")}


def test_both_decode_cleanly(cli: CliRunner) -> None:
    for name in ("sim-scenarios.mcap", "sim-calc-early.pcapng"):
        proc = cli("decode", str(CAPTURES / name), "--format", "jsonl")
        assert proc.returncode == 0, proc.stderr
        rows = [json.loads(line) for line in proc.stdout.splitlines()]
        frames = [r for r in rows if r["command"] is not None]
        assert len(frames) > 100 and all(r["error"] is None for r in frames)
        assert {r["dir"] for r in frames} == {"c2s", "s2c"}
