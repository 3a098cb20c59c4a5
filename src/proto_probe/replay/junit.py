"""A replay report as JUnit XML: a test case per recorded connection and per command word.

A connection's case fails with each of its REPLAY-* findings; a command word's case fails with
each finding on it (differences and the new session's rule breaks alike); a connection never
replayed (the target was lost first, or it held nothing to send) is skipped.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ..check.findings import Finding
from ..report import evidence_text
from .run import ReplayResult


def _fail(case: ET.Element, f: Finding) -> None:
    failure = ET.SubElement(case, "failure", type=f.severity, message=f"{f.rule} {f.command or '-'}: {f.message}")
    failure.text = f"{f.severity} {f.side} {f.command or '-'}: {f.message}\nevidence: {evidence_text(f)}" + "".join(
        f"\n  {d}" for d in f.details
    )


def render_replay_junit(result: ReplayResult) -> str:
    report = result.report
    name = f"proto-probe replay {report.profile}"
    suites = ET.Element("testsuites", name=name)
    suite = ET.SubElement(suites, "testsuite", name=name)
    props = ET.SubElement(suite, "properties")
    for key, value in (("target", report.target), ("profile", report.profile), ("verdict", report.verdict)):
        ET.SubElement(props, "property", name=key, value=value)
    tests = failures = skipped = 0
    for o in result.connections:
        tests += 1
        case = ET.SubElement(suite, "testcase", classname="proto-probe.replay.connection", name=o.name)
        if o.result is None:
            skipped += 1
            ET.SubElement(case, "skipped", message="not replayed")
            continue
        for f in o.findings:
            failures += 1
            _fail(case, f)
    by_command: dict[str, list[Finding]] = {}
    for word in sorted(report.coverage.commands):
        by_command[word] = []
    for f in report.findings:
        by_command.setdefault(f.command or "-", []).append(f)
    for word, findings in sorted(by_command.items()):
        tests += 1
        case = ET.SubElement(suite, "testcase", classname="proto-probe.replay.command", name=word)
        for f in findings:
            failures += 1
            _fail(case, f)
    for element in (suites, suite):
        element.set("tests", str(tests))
        element.set("failures", str(failures))
        element.set("errors", "0")
    suite.set("skipped", str(skipped))
    ET.indent(suites)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"
