"""``proto-probe check`` as a user runs it: real MCAP and pcap files, exit codes 0/1/2, reports."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.helpers.captures import write_mcap, write_pcap
from tests.helpers.cli import CliRunner
from tests.helpers.traces import Trace, clean_session, controller_fault_session, ident, payload


def warning_only() -> Trace:
    tr = Trace()
    tr.open()
    tr.reply(0x4808)
    tr.close()
    return tr


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    return {
        "clean": write_mcap(clean_session(heartbeat=True).records, tmp_path / "clean.mcap"),
        "broken": write_mcap(controller_fault_session().records, tmp_path / "broken.mcap"),
        "warning": write_mcap(warning_only().records, tmp_path / "warning.mcap"),
        "broken_pcap": write_pcap(controller_fault_session().records, tmp_path / "broken.pcap"),
    }


def test_clean_recording_exits_0(cli: CliRunner, files: dict[str, Path]) -> None:
    proc = cli("check", str(files["clean"]))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1].startswith("verdict: PASS: 0 errors, 0 warnings")


def test_error_finding_exits_1(cli: CliRunner, files: dict[str, Path]) -> None:
    proc = cli("check", str(files["broken"]))
    assert proc.returncode == 1, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("PAIR-REPLY (error, 1 finding)")
    assert "0x4805 answered by 0x4803, expected 0x4806" in lines[1]
    assert lines[-1].startswith("verdict: FAIL: 1 error, 0 warnings")


def test_warnings_pass_unless_strict(cli: CliRunner, files: dict[str, Path]) -> None:
    proc = cli("check", str(files["warning"]))
    assert proc.returncode == 0 and "PAIR-UNSOLICITED (warning, 1 finding)" in proc.stdout
    proc = cli("check", str(files["warning"]), "--strict")
    assert proc.returncode == 1 and proc.stdout.splitlines()[-1].startswith("verdict: FAIL (strict)")
    assert cli("check", str(files["clean"]), "--strict").returncode == 0


def test_pcap_gives_the_same_findings(cli: CliRunner, files: dict[str, Path], tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert cli("check", str(files["broken"]), "--report", str(a)).returncode == 1
    assert cli("check", str(files["broken_pcap"]), "--report", str(b)).returncode == 1
    fa, fb = (json.loads(p.read_text())["findings"] for p in (a, b))
    assert [(f["rule"], f["command"], f["message"]) for f in fa] == [
        (f["rule"], f["command"], f["message"]) for f in fb
    ]
    assert fb[0]["evidence"]["recording"] == str(files["broken_pcap"])


def test_a_json_report_covers_every_recording_checked(cli: CliRunner, files: dict[str, Path], tmp_path: Path) -> None:
    js = tmp_path / "r.json"
    proc = cli("check", str(files["broken"]), str(files["warning"]), "--report", str(js))
    assert proc.returncode == 1, proc.stderr
    doc = json.loads(js.read_text())
    assert doc["command"] == "check" and doc["verdict"] == "fail"
    assert doc["target"] == f"{files['broken']}, {files['warning']}"
    assert {f["evidence"]["recording"] for f in doc["findings"]} == {str(files["broken"]), str(files["warning"])}
    assert doc["coverage"]["commands"]["0x4808"] == {"seen": 1}


def test_junit_counts_a_failure_per_error_finding(cli: CliRunner, files: dict[str, Path], tmp_path: Path) -> None:
    xml = tmp_path / "j.xml"
    proc = cli("check", str(files["broken"]), str(files["warning"]), "--junit", str(xml))
    assert proc.returncode == 1, proc.stderr
    assert ET.parse(xml).getroot().get("failures") == "2"


@pytest.mark.parametrize(("name", "start"), [("r.md", "# proto-probe check: FAIL"), ("r.html", "<!DOCTYPE html>")])
def test_the_report_format_is_the_files_extension(
    cli: CliRunner, files: dict[str, Path], tmp_path: Path, name: str, start: str
) -> None:
    report = tmp_path / name
    assert cli("check", str(files["broken"]), "--report", str(report)).returncode == 1
    assert report.read_text().startswith(start)


def test_quiet_prints_only_the_verdict(cli: CliRunner, files: dict[str, Path]) -> None:
    proc = cli("check", str(files["broken"]), "--quiet")
    assert proc.returncode == 1 and proc.stdout.count("\n") == 1 and proc.stdout.startswith("verdict: FAIL")


def test_timeout_option(cli: CliRunner, tmp_path: Path) -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4831, ident())
    tr.reply(0x4832, payload(0x4832), dt=0.6)
    tr.close()
    path = write_mcap(tr.records, tmp_path / "slow.mcap")
    assert cli("check", str(path)).returncode == 0
    proc = cli("check", str(path), "--timeout", "0.5")
    assert proc.returncode == 1 and "no 0x4832 reply to 0x4831 within 0.5 s" in proc.stdout


def test_a_rules_file_replaces_the_profiles_rules(cli: CliRunner, files: dict[str, Path], tmp_path: Path) -> None:
    """The broken recording breaks other rules, not the one reply-schema rule given."""
    rules = tmp_path / "rules.yaml"
    rules.write_text(
        "rules:\n  - {id: ONLY-SCHEMA, kind: reply-schema, severity: error, side: controller, "
        "section: s, messages: all, description: d}\n"
    )
    proc = cli("check", str(files["broken"]), "--rules", str(rules))
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize(
    ("rule", "needle"),
    [
        # whose fault a finding is: never guessed
        (
            "{id: NO-SIDE, kind: reply-schema, severity: error, section: s, description: d}",
            "rule NO-SIDE: side must be controller, client or sender",
        ),
        (
            "{id: X, kind: no-such-kind, severity: error, side: client, section: s, description: d}",
            "unknown kind 'no-such-kind'",
        ),
    ],
    ids=["no-side", "unknown-kind"],
)
def test_a_bad_rule_is_a_usage_error_in_one_line(
    cli: CliRunner, files: dict[str, Path], tmp_path: Path, rule: str, needle: str
) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(f"rules:\n  - {rule}\n")
    proc = cli("check", str(files["broken"]), "--rules", str(rules))
    assert proc.returncode == 2 and needle in proc.stderr
    assert proc.stderr.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("check",), "the following arguments are required: FILE"),
        (("check", "/nonexistent/x.mcap"), "cannot read /nonexistent/x.mcap"),
        (("check", "{garbage}"), "not an MCAP recording, pcap or pcapng capture"),
        (("check", "{dir}"), "it is a directory"),
        (("check", "{clean}", "--report", "out.txt"), "unknown report format '.txt'"),
        (("check", "{clean}", "--report", "/nonexistent/dir/r.json"), "cannot write /nonexistent/dir/r.json"),
        (("check", "{clean}", "--timeout", "0"), "expected a positive number of seconds, got '0'"),
        (("check", "{clean}", "--timeout", "soon"), "expected a number of seconds, got 'soon'"),
        (("check", "{clean}", "--profile", "rtl-99.99"), "unknown profile 'rtl-99.99'"),
        (("check", "{clean}", "--rules", "/nonexistent/rules.yaml"), "cannot read rules file"),
        (("check", "{clean}", "{garbage}"), "not an MCAP recording"),
    ],
)
def test_usage_errors_exit_2_with_one_line(
    cli: CliRunner, files: dict[str, Path], tmp_path: Path, args: tuple[str, ...], needle: str
) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not a recording")
    subs = {"{garbage}": str(garbage), "{dir}": str(tmp_path), "{clean}": str(files["clean"])}
    proc = cli(*(subs.get(a, a) for a in args))
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert needle in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stdout == ""
