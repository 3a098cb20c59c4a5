"""The HTML report's data model without a browser: evidence, marked paths, timeline rows, latency, command line."""

from __future__ import annotations

import argparse
import json

import pytest

from proto_probe.check.findings import Report
from proto_probe.check.run import check_records
from proto_probe.commands import check as check_command
from proto_probe.commands._report import command_line
from proto_probe.protocol.catalog import load_profile
from proto_probe.report.html import json_html, render_html
from proto_probe.report.page import DECODED_PER_RULE, RunContext, build_page
from proto_probe.report.timeline import KIND, Tables, quantile, session_rows
from tests.helpers.traces import Trace, ident, payload

PROFILE = load_profile()


def _checked(tr: Trace) -> tuple[Report, RunContext]:
    recording, _ = check_records(tr.records, PROFILE, recording="s.mcap")
    report = Report("check", "s.mcap", PROFILE.name)
    report.add(recording.findings)
    report.coverage.merge(recording.coverage)
    return report, RunContext(PROFILE, {"s.mcap": tr.records}, "proto-probe check s.mcap")


def test_a_schema_finding_shows_its_frame_with_the_offending_field_marked() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    body = payload(0x4808)
    body["conveyor"]["encoderValue"] = "72361"
    reply = tr.reply(0x4808, body)
    report, context = _checked(tr)
    page = build_page(report, None, context)
    [numbered] = [n for n in page.findings if n.finding.rule == "REPLY-SCHEMA"]
    [evidence] = numbered.evidence
    assert evidence.seq == reply and evidence.record is not None and evidence.session == 0
    assert evidence.highlight == {"conveyor.encoderValue"}  # not robot, conveyorID: the text names them not
    pretty = json_html(body, evidence.highlight)
    [marked] = [line for line in pretty.splitlines() if "<mark>" in line]
    assert "encoderValue" in marked and "&quot;72361&quot;" in marked
    html = render_html(report, None, context)
    assert f'href="#tl-0-{reply}"' in html and "raw bytes" in html


def test_timeline_rows_join_requests_and_replies_and_flag_the_failing_exchange() -> None:
    tr = Trace()
    tr.open()
    asked = tr.request(0x4805, ident())
    wrong = tr.reply(0x4803, dt=0.02)  # PAIR-REPLY: the wrong reply is still this request's
    ok_ask = tr.request(0x7266, {"time": 5})
    ok = tr.reply(0x7267, {"time": 5}, dt=0.004)
    tr.wait(3.0)
    tr.close()
    report, context = _checked(tr)
    page = build_page(report, None, context)
    [rows] = page.sessions
    cols, at = rows.columns, rows.index
    assert cols["peer"][at[asked]] == at[wrong] and cols["peer"][at[wrong]] == at[asked]
    assert cols["peer"][at[ok_ask]] == at[ok]
    assert cols["flag"][at[asked]] & 1 and cols["flag"][at[wrong]] & 1 and cols["flag"][at[ok]] == 0
    assert [cols["kind"][i] for i in (0, len(cols["seq"]) - 1)] == [KIND["event"], KIND["event"]]
    assert cols["t"][at[ok]] - cols["t"][at[ok_ask]] == 40  # tenths of a millisecond
    assert (
        page.latency["0x7266"].stats()["max"] == pytest.approx(0.004, abs=1e-6) and "0x4805" not in page.latency
    )  # a wrong reply is no delay
    data = json.loads(json.dumps(page.timeline_json()))
    assert data["commands"][cols["cmd"][at[asked]]] == "0x4805"
    assert data["sessions"][0]["findings"][str(at[wrong])]


def test_certify_phases_are_marked_at_their_first_record_in_the_recording_only() -> None:
    tr = Trace()
    tr.open()
    first = [tr.request(0x4807, ident()), tr.reply(0x4808)]
    second = [tr.request(0x4805, ident()), tr.reply(0x4806)]
    report, context = _checked(tr)
    certify = Report("certify", "127.0.0.1:6001", PROFILE.name)
    certify.extra = {
        "recording": "s.mcap",
        "phases": {
            "scenarios": {"status": "done", "first_record": first[0]},
            "exploration": {"status": "done", "first_record": second[0]},
            "robustness": {"status": "cut"},  # recorded nothing: no mark
        },
    }
    [rows] = build_page(certify, None, context).sessions
    assert rows.phases == {rows.index[first[0]]: "scenarios", rows.index[second[0]]: "exploration"}
    assert json.loads(json.dumps(rows.to_json()))["phases"] == {
        str(rows.index[first[0]]): "scenarios",
        str(rows.index[second[0]]): "exploration",
    }
    # a phase whose first record is past the session's end (a recording cut short): no mark
    late = session_rows("s", tr.records[: second[0]], PROFILE, Tables(), phases={first[0]: "a", second[0]: "b"})
    assert late.phases == {late.index[first[0]]: "a"}
    # check's pages have no phases, and their data no key for them (the goldens stay as they were)
    [plain] = build_page(report, None, context).sessions
    assert plain.phases == {} and "phases" not in plain.to_json()


def test_latency_quantiles_are_delays_that_occurred() -> None:
    d = sorted([0.001 * i for i in range(1, 101)])
    assert (quantile(d, 0.5), quantile(d, 0.95), quantile(d, 1.0)) == (d[49], d[94], d[99])
    assert quantile([0.3], 0.95) == 0.3


def test_payload_budget_and_many_findings_stay_bounded() -> None:
    tr = Trace()
    for _ in range(DECODED_PER_RULE + 5):
        tr.request(0x4805, ident())
        tr.reply(0x4803)
    tables = Tables(budget=10)
    rows = session_rows("s", tr.records, PROFILE, tables)
    # every payload past the budget: not embedded (-2), the row still there
    assert -2 in rows.columns["pl"] and max(rows.columns["pl"]) < 0 and not tables.payloads
    report, context = _checked(tr)
    page = build_page(report, None, context)
    pair = page.groups["PAIR-REPLY"]
    assert len(pair) == DECODED_PER_RULE + 5
    assert all(n.decoded for n in pair[:DECODED_PER_RULE]) and not any(n.decoded for n in pair[DECODED_PER_RULE:])
    html = render_html(report, None, context)
    assert html.count('<article class="finding') == len(report.findings)


def test_the_command_line_to_run_again_leaves_outputs_out() -> None:
    parser = argparse.ArgumentParser()
    check_command.configure(parser)
    args = parser.parse_args(["a b.mcap", "c.pcap", "--strict", "--judge", "client", "--report", "r.html"])
    assert command_line("check", check_command.configure, args) == (
        "proto-probe check 'a b.mcap' c.pcap --strict --judge client"
    )
    args = parser.parse_args(["a.mcap", "--timeout", "0.5", "--quiet"])
    assert command_line("check", check_command.configure, args) == "proto-probe check a.mcap --timeout 0.5"
