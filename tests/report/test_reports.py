"""The report renderers: JSON exactly as INTERFACE.md, Markdown, JUnit XML parsed back, terminal."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import pytest

from proto_probe.check.findings import Report
from proto_probe.check.run import CheckResult, check_records
from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.report import render, report_format, write_junit, write_report
from proto_probe.report.page import RunContext
from proto_probe.report.terminal import render_terminal
from tests.helpers.traces import Trace, ident, payload

WORD = re.compile(r"^0x[0-9A-F]{4}$")


def session() -> Trace:
    """Two errors on two rules, one warning, and clean traffic."""
    tr = Trace()
    tr.open()
    tr.request(0x4805, ident())
    tr.reply(0x4803)  # PAIR-REPLY on 0x4805
    tr.request(0x4807, ident())
    body = payload(0x4808)
    body["conveyor"]["encoderValue"] = "72361"
    tr.reply(0x4808, body)  # REPLY-SCHEMA on 0x4808
    tr.request(0x4805, ident(1, 2))
    tr.reply(0x4803, payload(0x4803, conveyorID=2))  # PAIR-REPLY again
    tr.reply(0x4808)  # PAIR-UNSOLICITED (warning)
    tr.request(0x7266, {"time": 5})
    tr.reply(0x7267, {"time": 5})
    tr.close()
    return tr


def result(strict: bool = False, tr: Trace | None = None) -> CheckResult:
    profile = load_profile()
    tr = tr or session()
    recording, engine = check_records(tr.records, profile, recording="session.mcap")
    report = Report("check", "session.mcap", profile.name, strict=strict)
    report.add(recording.findings)
    report.coverage.merge(recording.coverage)
    return CheckResult(report, [recording], engine.rules)


def test_json_is_exactly_interface_md_shape() -> None:
    doc = json.loads(render(result().report, "json"))
    assert list(doc) == [
        "tool",
        "version",
        "command",
        "target",
        "profile",
        "seed",
        "verdict",
        "sides",
        "judge",
        "findings",
        "coverage",
    ]
    assert doc["sides"] == {"controller": "fail", "client": "pass"} and doc["judge"] == "both"
    assert doc["tool"] == "proto-probe" and doc["command"] == "check" and doc["seed"] is None
    assert doc["target"] == "session.mcap" and doc["profile"] == "rtl-22.07" and doc["verdict"] == "fail"
    assert [(f["rule"], f["command"]) for f in doc["findings"]] == [
        ("PAIR-REPLY", "0x4805"),
        ("REPLY-SCHEMA", "0x4808"),
        ("PAIR-REPLY", "0x4805"),
        ("PAIR-UNSOLICITED", "0x4808"),
    ]
    for f in doc["findings"]:
        assert [k for k in f if k != "details"] == ["rule", "severity", "side", "command", "message", "evidence"]
        assert f["side"] == "controller"
        assert f["severity"] in ("error", "warning") and WORD.match(f["command"])
        assert list(f["evidence"]) == ["recording", "frames"]
        assert f["evidence"]["recording"] == "session.mcap" and all(isinstance(n, int) for n in f["evidence"]["frames"])
    assert doc["findings"][1]["message"].endswith("conveyor.encoderValue: '72361' is not of type 'integer'")
    assert list(doc["coverage"]) == ["commands", "rules"]
    commands = doc["coverage"]["commands"]
    assert all(WORD.match(c) for c in commands)
    assert commands["0x4805"] == {"sent": 2, "answered": 0}
    assert commands["0x4807"] == {"sent": 1, "answered": 1}
    assert commands["0x4808"] == {"seen": 2} and commands["0x7266"] == {"sent": 1, "answered": 1}
    rules = doc["coverage"]["rules"]
    assert rules["PAIR-REPLY"] == {"checked": 3, "failed": 2, "not_checked": 0}
    assert rules["REPLY-SCHEMA"]["failed"] == 1 and rules["HEARTBEAT-ECHO"] == {
        "checked": 1,
        "failed": 0,
        "not_checked": 0,
    }
    assert set(rules) == {r.id for r in result().rules}


def test_json_verdict_and_strict() -> None:
    tr = Trace()
    tr.reply(0x4808)  # a warning only
    assert json.loads(render(result(tr=tr).report, "json"))["verdict"] == "pass"
    doc = json.loads(render(result(strict=True, tr=tr).report, "json"))
    assert doc["verdict"] == "fail" and doc["strict"] is True


def test_terminal_groups_by_rule_and_ends_with_the_verdict() -> None:
    r = result()
    lines = render_terminal(r.report, r.rules, records=len(session().records)).splitlines()
    assert lines[0] == "PAIR-REPLY (error, 2 findings): behavior.md/Request -> reply"
    assert lines[1].startswith("  0x4805  controller  0x4805 answered by 0x4803, expected 0x4806  [session.mcap #")
    assert lines[3].startswith("REPLY-SCHEMA (error, 1 finding)")
    assert lines[5].startswith("PAIR-UNSOLICITED (warning, 1 finding)")  # errors' rules first
    assert lines[-2].startswith("coverage: 11 records, 9 frames of 6 command words;")
    assert lines[-1] == (
        "verdict: FAIL: 3 errors, 1 warning (session.mcap, profile rtl-22.07); "
        "controller: FAIL, 3 errors, 1 warning; client: PASS"
    )


def test_terminal_limits_findings_per_rule() -> None:
    tr = Trace()
    for _ in range(30):
        tr.reply(0x4808)
    r = result(tr=tr)
    text = render_terminal(r.report, r.rules)
    assert "  ... and 10 more (see --report)" in text
    assert text.splitlines()[-1] == (
        "verdict: PASS: 0 errors, 30 warnings (session.mcap, profile rtl-22.07); "
        "controller: PASS, 30 warnings; client: PASS"
    )


def test_markdown() -> None:
    r = result()
    text = render(r.report, "md", r.rules)
    assert text.startswith("# proto-probe check: FAIL\n")
    assert "- findings: 3 errors, 1 warning" in text
    assert "### PAIR-REPLY (error, 2 findings)" in text
    assert "- sides: controller: FAIL, 3 errors, 1 warning; client: PASS" in text
    assert "| controller | 0x4805 | 0x4805 answered by 0x4803, expected 0x4806 | session.mcap #1, #2 |" in text
    assert "| 0x4805 | 2 | 0 |  |" in text
    assert "| PAIR-REPLY | error | 3 | 2 | 0 |" in text
    clean = Trace()
    clean.request(0x4807, ident())
    clean.reply(0x4808)
    assert "No findings." in render(result(tr=clean).report, "md")


def test_junit_one_testcase_per_rule_one_failure_per_finding() -> None:
    r = result()
    root = ET.fromstring(render(r.report, "junit", r.rules))
    (suite,) = root.findall("testsuite")
    cases = suite.findall("testcase")
    ids = [r.id for r in r.rules]
    assert sorted(c.attrib["name"] for c in cases) == sorted(ids)
    assert suite.get("tests") == str(len(ids)) and root.get("tests") == str(len(ids))
    assert suite.get("failures") == "4" and root.get("failures") == "4" and suite.get("errors") == "0"
    by_name = {c.get("name"): c for c in cases}
    failures = by_name["PAIR-REPLY"].findall("failure")
    assert len(failures) == 2 and all(f.get("type") == "error" for f in failures)
    assert failures[0].get("message") == "0x4805: 0x4805 answered by 0x4803, expected 0x4806"
    assert "evidence: session.mcap #1, #2" in (failures[0].text or "")
    assert [f.get("type") for f in by_name["PAIR-UNSOLICITED"].findall("failure")] == ["warning"]
    assert by_name["HEARTBEAT-ECHO"].find("failure") is None and by_name["HEARTBEAT-ECHO"].find("skipped") is None
    skipped = by_name["STATE-COPY"].find("skipped")
    assert skipped is not None and skipped.get("message") == "not exercised by the session"
    assert suite.get("skipped") == str(sum(1 for c in cases if c.find("skipped") is not None))
    props = {p.get("name"): p.get("value") for p in suite.iter("property")}
    assert props["verdict"] == "fail" and props["profile"] == "rtl-22.07"


def test_junit_marks_undecided_rules() -> None:
    tr = Trace()
    tr.request(0x483B, ident())
    tr.reply(0x483C)
    r = result(tr=tr)
    root = ET.fromstring(render(r.report, "junit", r.rules))
    case = next(c for c in root.iter("testcase") if c.get("name") == "STATE-SET-INQUIRE")
    skipped = case.find("skipped")
    assert skipped is not None and skipped.get("message") == "not checked: 1 case(s) could not be decided"


def test_report_format_by_extension(tmp_path: Path) -> None:
    assert report_format("r.json") == "json" and report_format("R.MD") == "md"
    assert report_format("r.html") == "html"
    with pytest.raises(UsageError, match=r"unknown report format '\.txt'"):
        report_format("r.txt")
    r = result()
    write_report(r.report, tmp_path / "r.json", r.rules)
    assert json.loads((tmp_path / "r.json").read_text())["verdict"] == "fail"
    write_junit(r.report, tmp_path / "j.xml", r.rules)
    ET.parse(tmp_path / "j.xml")
    with pytest.raises(UsageError, match="cannot write"):
        write_report(r.report, tmp_path / "missing" / "r.json")


class _Html(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.text: list[str] = []
        self.external: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag not in ("meta", "br", "input"):
            self.stack.append(tag)
        self.external += [v or "" for k, v in attrs if k in ("src", "href")]

    def handle_endtag(self, tag: str) -> None:
        assert self.stack and self.stack.pop() == tag, (tag, self.stack)

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def test_html_is_self_contained_and_escaped() -> None:
    tr = Trace()
    tr.request(0x4807, ident())
    body = payload(0x4808)
    body["conveyor"]["encoderValue"] = "<script>alert(1)</script>"
    tr.reply(0x4808, body)
    r = result(tr=tr)
    page = render(r.report, "html", r.rules, RunContext(load_profile(), {"session.mcap": tr.records}))
    # the page's own two scripts (its data, its code) and no other: the payload's is escaped everywhere
    assert page.startswith("<!DOCTYPE html>") and page.count("<script") == 2 and page.count("</script>") == 2
    assert "alert(1)" in page and "<script>alert" not in page
    parser = _Html()
    parser.feed(page)
    assert parser.stack == [] and parser.external and all(link.startswith("#") for link in parser.external)
    text = " ".join(parser.text)
    assert "REPLY-SCHEMA" in text and "'<script>alert(1)</script>' is not of type 'integer'" in text
    assert "FAIL" in text
