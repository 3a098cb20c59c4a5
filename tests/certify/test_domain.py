"""certify and the domain of valid input, against the built-in sim: exploration sends only input
inside the domain; the robustness tier sends values outside it and judges them at most as warnings."""

from __future__ import annotations

import json
from pathlib import Path

from proto_probe.protocol.domain import load_domain
from tests.helpers.processes import PROFILE, c2s_payloads, certify_proc

DOMAIN = load_domain(PROFILE)


def test_exploration_sends_only_input_inside_the_domain(tmp_path: Path) -> None:
    report, record = tmp_path / "r.json", tmp_path / "r.mcap"
    proc = certify_proc(
        "--seed",
        "5",
        "--examples",
        "8",
        "--phases",
        "scenarios,exploration",
        "--idle",
        "0.2",
        "--record",
        str(record),
        "--report",
        str(report),
    )
    doc = json.loads(report.read_text())
    assert proc.returncode == 0 and [f for f in doc["findings"] if f["severity"] == "error"] == [], doc["findings"]
    sent = c2s_payloads(record)
    assert {c for c, _ in sent} >= set(DOMAIN.commands) - {0x7266}
    outside = [(hex(c), p, DOMAIN.outside(c, p)) for c, p in sent if DOMAIN.outside(c, p)]
    assert outside == []


def test_out_of_domain_cases_are_sent_and_judged_at_most_as_warnings(tmp_path: Path) -> None:
    report, record = tmp_path / "r.json", tmp_path / "r.mcap"
    proc = certify_proc("--seed", "3", "--phases", "robustness", "--record", str(record), "--report", str(report))
    doc = json.loads(report.read_text())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [f for f in doc["findings"] if f["severity"] == "error"] == []
    # the sim stores what it is sent: the model forgot the group, so nothing is reported on it
    assert [f for f in doc["findings"] if f["rule"] in ("ROBUST-STATE", "STATE-SET-INQUIRE")] == []
    cases = [c for c in doc["robustness"] if "outside the domain" in c["case"]]
    assert {c["command"] for c in cases} == {f"0x{c:04X}" for c in DOMAIN.commands if c != 0x7266}
    sent = c2s_payloads(record)
    assert any(DOMAIN.outside(c, p) and PROFILE.messages[c].validate(p) == [] for c, p in sent)
