"""The report as JUnit XML: each rule a test case, each finding a failure, so that CI systems
show conformance natively.

The suite's properties carry the verdict, the judged side(s) and each side's verdict
(``sides.controller``, ``sides.client``); a test case's ``side`` property says whose behaviour
its rule judges (``sender`` for a frame rule without findings); a failure's text names its
finding's side and lists every issue behind it.

A rule that found nothing passes; one never exercised by the session (nothing checked) is
skipped, with the number of cases it could not decide.  A failure's ``type`` is the finding's
severity; with a non-strict report, warnings are failures of the test case but not of the verdict
(the suite's ``verdict`` property says which).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable

from ..check.findings import Report
from . import RuleInfo, by_rule, evidence_text, rule_index


def render_junit(report: Report, rules: Iterable[RuleInfo] | None = None) -> str:
    info = rule_index(rules)
    groups = by_rule(report)
    ids = sorted(set(report.coverage.rules) | set(groups) | set(info))
    name = f"proto-probe {report.command} {report.profile}"
    suites = ET.Element("testsuites", name=name)
    suite = ET.SubElement(suites, "testsuite", name=name)
    props = ET.SubElement(suite, "properties")
    for key, value in (
        ("target", report.target),
        ("profile", report.profile),
        ("verdict", report.verdict),
        ("strict", str(report.strict).lower()),
        ("judge", report.judge),
        *((f"sides.{side}", verdict) for side, verdict in report.sides.items()),
    ):
        ET.SubElement(props, "property", name=key, value=value)
    failures = skipped = 0
    for rule in ids:
        counts = report.coverage.rules.get(rule, {})
        case = ET.SubElement(suite, "testcase", classname=f"proto-probe.{report.profile}", name=rule)
        findings = groups.get(rule, [])
        meta = info.get(rule)
        sides: list[str] = sorted({f.side for f in findings}) or [str(getattr(meta, "side", "") or "")]
        if any(sides):
            case_props = ET.SubElement(case, "properties")
            ET.SubElement(case_props, "property", name="side", value="+".join(sides))
        for f in findings:
            failure = ET.SubElement(case, "failure", type=f.severity, message=f"{f.command or '-'}: {f.message}")
            failure.text = (
                f"{f.severity} {f.side} {f.command or '-'}: {f.message}\nevidence: {evidence_text(f)}"
                + "".join(f"\n  {d}" for d in f.details)
            )
        failures += len(findings)
        if not findings and not counts.get("checked", 0):
            skipped += 1
            undecided = counts.get("not_checked", 0)
            ET.SubElement(
                case,
                "skipped",
                message=f"not checked: {undecided} case(s) could not be decided"
                if undecided
                else "not exercised by the session",
            )
        out = ET.SubElement(case, "system-out")
        out.text = (
            f"checked {counts.get('checked', 0)}, failed {counts.get('failed', 0)}, "
            f"not checked {counts.get('not_checked', 0)}"
            + (f"\n{meta.severity}: {meta.section}\n{meta.description}" if meta is not None else "")
        )
    for element in (suites, suite):
        element.set("tests", str(len(ids)))
        element.set("failures", str(failures))
        element.set("errors", "0")
    suite.set("skipped", str(skipped))
    ET.indent(suites)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(suites, encoding="unicode") + "\n"
