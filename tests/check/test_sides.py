"""Two sides, two verdicts: every finding says whose it is, every report format shows it, ``check
--judge`` picks the side the exit code follows, certify judges the controller, and a check of a
certify recording agrees with certify (the frames it broke on purpose are marked in it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from proto_probe.certify.plan import load_plan
from proto_probe.check.files import check_files
from proto_probe.check.findings import Finding, Report
from proto_probe.check.registry import load_rules_file, rules_path
from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.reader import read_deliberate
from proto_probe.recording.writer import McapWriter
from proto_probe.report import render
from proto_probe.report.terminal import render_terminal
from proto_probe.sim.server import running_sim
from proto_probe.trace.marks import Deliberate
from proto_probe.wire.frame import encode
from tests.helpers.captures import write_mcap
from tests.helpers.cli import REPO, SRC, CliRunner
from tests.helpers.traces import (
    C2S,
    S2C,
    Trace,
    clean_session,
    client_fault_session,
    controller_fault_session,
    ident,
    payload,
)

PROFILE = load_profile()


def report_of(tr: Trace, **kw: Any) -> Report:
    report = Report("check", "session.mcap", PROFILE.name, **kw)
    report.add(tr.check())
    return report


# -- whose finding it is -----------------------------------------------------------------------


def test_every_rule_states_its_side_as_data() -> None:
    specs = load_rules_file(rules_path(PROFILE))[0]
    sides = {s.id: s.side for s in specs}
    assert all(side in ("controller", "client", "sender") for side in sides.values())
    assert {r for r, s in sides.items() if s == "sender"} == {r for r in sides if r.startswith("FRAME-")}
    for rule in ("REQUEST-SCHEMA", "WF-MOVE-AFTER-INQUIRE", "WF-SENSOR-IDENT"):
        assert sides[rule] == "client"
    for rule in (
        "REPLY-SCHEMA",
        "PAIR-REPLY",
        "HEARTBEAT-ECHO",
        "STATE-SET-INQUIRE",
        "WF-CALC-3POINTS",
        "WF-POSITION-PERSIST",
        "CONN-CLOSED-ON-MALFORMED",
    ):
        assert sides[rule] == "controller"
    assert {r.side for r in load_plan(PROFILE).rules.values()} == {"controller"}


def test_a_client_rule_and_a_controller_rule_say_whose_fault() -> None:
    assert {(f.rule, f.side) for f in client_fault_session().check()} == {("REQUEST-SCHEMA", "client")}
    assert {(f.rule, f.side) for f in controller_fault_session().check()} == {("PAIR-REPLY", "controller")}


def test_a_frame_rule_takes_the_side_of_the_broken_bytes() -> None:
    tr = Trace()
    tr.open()
    bad = encode(0x4812, json.dumps(ident(posNum=1)).encode())
    tr.raw(bad[:-1] + bytes([bad[-1] ^ 0xFF]), C2S)
    tr.request(0x4807, ident())
    good = encode(0x4808, json.dumps(payload(0x4808)).encode())
    tr.raw(good[:-1] + bytes([good[-1] ^ 0xFF]), S2C)
    tr.close()
    crc = [f for f in tr.check() if f.rule == "FRAME-CRC"]
    assert [(f.command, f.side) for f in crc] == [("0x4812", "client"), ("0x4808", "controller")]


def test_each_side_has_its_verdict_and_judge_picks_which_one_counts() -> None:
    report = report_of(client_fault_session())
    assert report.sides == {"controller": "pass", "client": "fail"}
    assert (report.verdict, report.exit_code) == ("fail", 1)
    assert report_of(client_fault_session(), judge="controller").verdict == "pass"
    assert report_of(client_fault_session(), judge="client").verdict == "fail"
    assert report_of(controller_fault_session(), judge="client").exit_code == 0
    doc = report_of(client_fault_session(), judge="controller").to_json()
    assert doc["sides"] == {"controller": "pass", "client": "fail"} and doc["verdict"] == "pass"
    assert doc["judge"] == "controller" and [f["side"] for f in doc["findings"]] == ["client"]


# -- check --judge, through the CLI ------------------------------------------------------------


@pytest.mark.parametrize(
    ("trace", "expected"),
    [
        (client_fault_session, {"both": 1, "client": 1, "controller": 0}),
        (controller_fault_session, {"both": 1, "client": 0, "controller": 1}),
        (clean_session, {"both": 0, "client": 0, "controller": 0}),
    ],
    ids=["client-fault", "controller-fault", "clean"],
)
def test_judge_sets_the_exit_code(trace: Any, expected: dict[str, int], cli: CliRunner, tmp_path: Path) -> None:
    path = write_mcap(trace().records, tmp_path / "s.mcap")
    for judge, code in expected.items():
        report = tmp_path / f"{judge}.json"
        args = () if judge == "both" else ("--judge", judge)  # both is the default
        proc = cli("check", str(path), *args, "--report", str(report))
        assert proc.returncode == code, (judge, proc.stdout, proc.stderr)
        doc = json.loads(report.read_text())
        assert doc["judge"] == judge and doc["verdict"] == ("fail" if code else "pass")
    last = proc.stdout.splitlines()[-1]
    sides = json.loads(report.read_text())["sides"]
    assert last.endswith(
        f"controller: {sides['controller'].upper()}"
        + (", 1 error" if trace is controller_fault_session else "")
        + f"; client: {sides['client'].upper()}"
        + (", 1 error" if trace is client_fault_session else "")
    )


def test_judge_takes_only_the_two_sides_or_both(cli: CliRunner, tmp_path: Path) -> None:
    path = write_mcap(clean_session().records, tmp_path / "s.mcap")
    proc = cli("check", str(path), "--judge", "robot")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "--judge" in proc.stderr


# -- every report format shows the side --------------------------------------------------------


def test_every_report_format_shows_the_side() -> None:
    tr = controller_fault_session()
    tr.request(0x4802, {"robot": "one", "conveyorID": 1})
    findings = tr.check()
    assert {f.side for f in findings} == {"controller", "client"}
    report = Report("check", "session.mcap", PROFILE.name, findings)
    rules = tr.engine().rules
    terminal = render_terminal(report, rules)
    assert "  0x4802  client      client sent 0x4802" in terminal
    assert "  0x4805  controller  0x4805 answered by 0x4803" in terminal
    assert terminal.splitlines()[-1].endswith("; controller: FAIL, 1 error; client: FAIL, 1 error")
    md = render(report, "md", rules)
    assert "- sides: controller: FAIL, 1 error; client: FAIL, 1 error" in md
    assert "| side | command | message | evidence |" in md and "| client | 0x4802 |" in md
    assert "| controller | 0x4805 |" in md
    html = render(report, "html", rules)
    assert '<span class="side">client</span> 0x4802' in html and '<span class="side">controller</span> 0x4805' in html
    assert all(f'<div class="side-verdict fail" data-side="{side}">' in html for side in ("controller", "client"))
    root = ET.fromstring(render(report, "junit", rules))
    props = {p.get("name"): p.get("value") for p in root.find("testsuite/properties") or ()}
    assert props["sides.controller"] == "fail" and props["sides.client"] == "fail" and props["judge"] == "both"
    cases = {c.get("name"): c for c in root.iter("testcase")}
    side = {name: {p.get("value") for p in c.iter("property")} for name, c in cases.items()}
    assert side["REQUEST-SCHEMA"] == {"client"} and side["PAIR-REPLY"] == {"controller"}
    assert side["FRAME-CRC"] == {"sender"}  # no finding: the rule's own side
    failure = cases["REQUEST-SCHEMA"].find("failure")
    assert failure is not None and "error client 0x4802" in (failure.text or "")
    doc = json.loads(render(report, "json"))
    assert {(f["rule"], f["side"]) for f in doc["findings"]} == {
        ("PAIR-REPLY", "controller"),
        ("REQUEST-SCHEMA", "client"),
    }


# -- every schema issue (item 8) ---------------------------------------------------------------

EIGHT = (
    "compensation.encoderVal",
    "compensation.time",
    "conveyor.encoderResolution",
    "conveyor.encoderValue",
    "conveyor.maxEncoderVal",
    "conveyor.minEncoderVal",
    "conveyor.speed",
    "conveyor.userCoord",
)


def eight_issues() -> Trace:
    body = payload(0x4803, conveyorID=1)
    for where in EIGHT:
        group, name = where.split(".")
        body[group][name] = "x" * 400 if name == "time" else "bad"  # one longer than a message shows
    tr = Trace()
    tr.open()
    tr.request(0x4802, ident())
    tr.reply(0x4803, body)
    tr.close()
    return tr


def test_a_finding_lists_every_schema_issue_in_the_json_report() -> None:
    tr = eight_issues()
    (finding,) = tr.check()
    assert finding.rule == "REPLY-SCHEMA" and len(finding.details) == 8
    assert "and 3 more" in finding.message and len(finding.message) < 1000  # still readable
    doc = json.loads(render(Report("check", "s", PROFILE.name, [finding]), "json"))
    details = doc["findings"][0]["details"]
    assert [d.split(":")[0] for d in details] == list(EIGHT)
    assert any("x" * 400 in d for d in details)  # whole, not cut at 300 characters
    report = Report("check", "s", PROFILE.name, [finding])
    terminal = render_terminal(report, tr.engine().rules)
    assert "(4 of 8 issues not shown in full: see --report F.json)" in terminal  # 3 left out, 1 cut
    html = render(report, "html")
    assert "<summary>all 8 issues</summary>" in html and all(html.count(where) >= 1 for where in EIGHT)


def test_a_finding_without_details_has_none_in_json() -> None:
    f = Finding("PAIR-REPLY", "error", "0x4805", "m", (1,), side="controller")
    assert "details" not in f.to_json() and f.to_json()["side"] == "controller"


# -- marks of deliberately broken frames ---------------------------------------------------------


def test_marks_round_trip_and_check_sets_aside_the_clients_findings(tmp_path: Path) -> None:
    tr = Trace()
    tr.open()
    bad = tr.request(0x4802, {"robot": "one", "conveyorID": 1})  # broken on purpose
    probe = tr.request(0x4812, ident(posNum=1))  # never answered: the controller's reaction
    tr.wait(5)
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    tr.close()
    path = tmp_path / "c.mcap"
    mark = Deliberate("0x4802 with robot a string", "0x4802", (bad, probe))
    with McapWriter(path, PROFILE, {"command": "certify"}) as writer:
        for record in tr.records:
            writer.add(record)
        writer.add_deliberate(tr.t, mark)
    assert read_deliberate(path) == [mark]
    result = check_files([path], PROFILE)
    report = result.report
    assert [(f.rule, f.side, f.severity) for f in report.findings] == [("PAIR-REPLY", "controller", "warning")]
    assert "certify broke on purpose (0x4802 with robot a string)" in report.findings[0].message
    assert report.sides == {"controller": "pass", "client": "pass"} and report.exit_code == 0
    assert report.extra["deliberate"] == [
        {"recording": str(path), "cases": 1, "frames": 2, "set_aside": {"REQUEST-SCHEMA": 1}, "softened": 1}
    ]
    assert report.coverage.rules["REQUEST-SCHEMA"]["failed"] == 0
    # the same records, not written by certify: nothing is deliberate
    plain = write_mcap(tr.records, tmp_path / "p.mcap")
    assert read_deliberate(plain) == []
    assert check_files([plain], PROFILE).report.sides == {"controller": "fail", "client": "fail"}


# -- check of a certify recording agrees with certify --------------------------------------------


def certify_then_check(
    tmp: Path, fault: str | None
) -> tuple[subprocess.CompletedProcess[str], dict[str, Any], subprocess.CompletedProcess[str], dict[str, Any]]:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    env.pop("PROTO_PROBE_DEBUG", None)
    name = fault or "clean"
    recording, creport, kreport = tmp / f"{name}.mcap", tmp / f"{name}.json", tmp / f"{name}-check.json"

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "proto_probe", *args], capture_output=True, text=True, timeout=240, env=env, cwd=REPO
        )

    with running_sim(faults=(fault,) if fault else ()) as sim:
        cert = run(
            "certify",
            sim.address,
            "--seed",
            "1",
            "--examples",
            "3",
            "--idle",
            "0.2",
            "--record",
            str(recording),
            "--report",
            str(creport),
            "--quiet",
        )
    check = run("check", str(recording), "--judge", "controller", "--report", str(kreport), "--quiet")
    assert "Traceback" not in cert.stderr + check.stderr
    return cert, json.loads(creport.read_text()), check, json.loads(kreport.read_text())


def errors(doc: dict[str, Any]) -> set[tuple[str, str]]:
    return {(f["rule"], f["command"]) for f in doc["findings"] if f["severity"] == "error"}


@pytest.mark.parametrize("fault", [None, "reply-wrong-type", "bad-reply-crc"], ids=str)
def test_check_of_a_certify_recording_agrees_with_certify(fault: str | None, tmp_path: Path) -> None:
    cert, cdoc, check, kdoc = certify_then_check(tmp_path, fault)
    assert cdoc["judge"] == "controller" and kdoc["judge"] == "controller"
    assert check.returncode == cert.returncode == (1 if fault else 0), (cert.stdout, check.stdout)
    assert kdoc["sides"]["controller"] == cdoc["verdict"] == kdoc["verdict"]
    # the frames certify broke on purpose: no client error, listed as deliberate instead
    assert [f for f in kdoc["findings"] if f["side"] == "client" and f["severity"] == "error"] == []
    assert kdoc["sides"]["client"] == "pass"
    (summary,) = kdoc["deliberate"]
    assert summary["cases"] >= 20 and summary["set_aside"].get("REQUEST-SCHEMA", 0) > 5
    assert summary["set_aside"].get("FRAME-CRC", 0) >= 1
    assert errors(kdoc) == errors(cdoc)  # both fail on the same rule and command
