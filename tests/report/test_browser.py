"""The HTML report in a real browser: headless Chromium (Debian's ``chromium``) driven by Playwright.

Each report kind is produced by its real command: ``check`` of a sample capture, ``certify`` and
``replay`` against a sim with a defect, so that every page has findings.  In the browser: no
console error and no network request, both sides' verdicts as the command printed them, one
article per finding, the timeline draws the evidence frames a finding links to, the command
filter keeps only that command's exchanges, print media hides the interactive parts.  A
100,000-frame session loads and filters within a generous bound.  The run takes a screenshot of
each kind, beside the report (a temporary directory); with ``PROTO_PROBE_UPDATE_IMAGES=1`` into docs/img/ (the
README shows them), so that a test run leaves the tree as it was.  One browser for the module.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from proto_probe.check.findings import Finding, Report
from proto_probe.protocol.catalog import load_profile
from proto_probe.report.html import render_html
from proto_probe.report.page import RunContext
from proto_probe.sim.server import running_sim
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import Frame
from tests.helpers.cli import REPO
from tests.helpers.replay import main
from tests.helpers.traces import T0, payload

CHROMIUM = Path(os.environ.get("PROTO_PROBE_CHROMIUM", "/usr/bin/chromium"))
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
IMG = REPO / "docs" / "img"  #: where the screenshots go with PROTO_PROBE_UPDATE_IMAGES=1 (else beside the report)
PROFILE = load_profile()
VERDICT = re.compile(r"(\d+) errors?, (\d+) warnings?.*controller: (PASS|FAIL).*client: (PASS|FAIL)")
#: generous upper bounds on a busy machine (an unresponsive page takes far longer: it never ends)
LOAD_BOUND_S = 20.0
FILTER_BOUND_S = 5.0


def _missing() -> str | None:
    if not CHROMIUM.is_file() and shutil.which("chromium") is None:
        return f"no Chromium at {CHROMIUM} (Debian package chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install -e '.[dev]')"
    return None


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """One headless Chromium (a fresh profile) for the module; CI installs it, elsewhere a skip."""
    why = _missing()
    if why is not None:
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=str(CHROMIUM if CHROMIUM.is_file() else shutil.which("chromium")),
            headless=True,
            args=FLAGS,
            viewport={"width": 1280, "height": 1000},
        )
        try:
            yield context
        finally:
            context.close()


class Opened:
    """A report page and what it logged: console errors, page errors, requests off the file."""

    def __init__(self, browser: Any, path: Path) -> None:
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: None if r.url.startswith("file:") else self.requests.append(r.url))
        started = time.perf_counter()
        self.page.goto(path.as_uri(), wait_until="load")
        self.page.wait_for_selector("#tl-spacer g.row, #timeline p.note")
        self.load_s = time.perf_counter() - started

    def close(self) -> None:
        self.page.close()


def _verdict(stdout: str) -> tuple[int, str, str]:
    """Findings, controller's and client's verdicts from the command's last line."""
    m = VERDICT.search(next(line for line in stdout.splitlines() if line.startswith("verdict:")))
    assert m, stdout
    return int(m[1]) + int(m[2]), m[3].lower(), m[4].lower()


def _run(*args: str) -> str:
    """``proto-probe ARGS`` in this process, from the checkout (paths as a user gives them): its stdout."""
    with contextlib.chdir(REPO):
        code, out, err = main(*args)
    assert code == 1 and "Traceback" not in err, (code, err)
    return out


@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, str]]:
    """Each kind's HTML report, written by its command, and the command's stdout."""
    tmp = tmp_path_factory.mktemp("reports")
    out = {
        "check": (
            tmp / "check.html",
            _run("check", "captures/sim-calc-early.pcapng", "--report", str(tmp / "check.html")),
        )
    }
    with running_sim(faults=("reply-wrong-type",)) as sim:
        stdout = _run("replay", "captures/sim-scenarios.mcap", "--target", sim.address, "--report", str(tmp / "r.html"))
        out["replay"] = (tmp / "r.html", stdout)
    with running_sim(faults=("reply-wrong-type",)) as sim:
        stdout = _run(
            *("certify", sim.address, "--seed", "1", "--examples", "1", "--steps", "4", "--idle", "0.2"),
            *("--phases", "scenarios,exploration", "--record", str(tmp / "c.mcap"), "--report", str(tmp / "c.html")),
        )
        out["certify"] = (tmp / "c.html", stdout)
    return out


def test_check_certify_and_replay_pages_in_the_browser(browser: Any, reports: dict[str, tuple[Path, str]]) -> None:
    # one test for the three (not one each): pytest-xdist would build the reports once per worker
    for kind, (path, stdout) in reports.items():
        _report_page(browser, kind, path, stdout)


def _report_page(browser: Any, kind: str, path: Path, stdout: str) -> None:
    findings, controller, client = _verdict(stdout)
    opened = Opened(browser, path)
    page = opened.page
    try:
        assert opened.errors == [] and opened.requests == [], (kind, opened.errors, opened.requests)
        verdicts = {
            side: page.inner_text(f'.side-verdict[data-side="{side}"] .v').strip() for side in ("controller", "client")
        }
        assert verdicts == {"controller": controller.upper(), "client": client.upper()}, kind
        assert findings > 0 and page.locator("article.finding").count() == findings, kind
        assert [page.get_attribute(f"article.finding >> nth={i}", "id") for i in range(findings)] == [
            f"f{n}" for n in range(1, findings + 1)
        ]
        assert page.locator("text=run again").count() == 1 and f"proto-probe {kind}" in page.inner_text(".cmdline")

        # every evidence frame a finding links to is drawn in the timeline when followed
        links = page.eval_on_selector_all("a.tl-link", "els => els.map(e => e.getAttribute('href'))")
        assert links
        for href in links[:8]:
            page.click(f'a.tl-link[href="{href}"] >> nth=0')
            session, seq = re.fullmatch(r"#tl-(\d+)-(\d+)", href).groups()  # type: ignore[union-attr]
            page.wait_for_selector(f'#tl-spacer g.row[data-seq="{seq}"]', timeout=5000)
            assert page.input_value("#tl-session") == session
        assert page.locator("#tl-detail").is_visible()

        # the command filter: only the word's frames and the replies it may get
        heads = page.eval_on_selector_all("article.finding h4", "els => els.map(e => e.textContent)")
        word = next(m[0] for h in heads if (m := re.search(r"0x[0-9A-F]{4}", h)))
        allowed = {word, *_exchanged_with(int(word, 16))}
        total = int(page.inner_text("#tl-count").split(" of ")[1].split()[0].replace(",", ""))
        page.select_option("#tl-filter", word)
        shown = int(page.inner_text("#tl-count").split()[0].replace(",", ""))
        assert 0 < shown < total, (kind, word, shown, total)
        labels = page.eval_on_selector_all(
            "#tl-spacer g.row text.lbl", "els => els.map(e => e.textContent.split(' ')[0])"
        )
        assert labels and set(labels) <= allowed, (kind, word, set(labels))
        # filtered while scrolled far down: drawn at once, not blank until the browser clamps the offset
        page.select_option("#tl-filter", "")
        drawn = page.evaluate(
            """word => {
                const view = document.getElementById("tl-view"), filter = document.getElementById("tl-filter");
                view.scrollTop = 1e7;
                filter.value = word;
                filter.dispatchEvent(new Event("change"));
                return document.querySelectorAll("#tl-spacer g.row text.lbl").length;
            }""",
            word,
        )
        assert drawn > 0, (kind, word)

        # the command-word matrix opens the timeline filtered to its word
        other = next(w for w in page.eval_on_selector_all("a.filter-link", "els => els.map(e => e.textContent)"))
        page.click(f'a.filter-link[href="#cmd-{other}"]')
        assert page.input_value("#tl-filter") == other, kind

        page.select_option("#tl-filter", "")
        if kind == "certify":  # each phase's first record is marked where the timeline draws it
            phases = json.loads(page.text_content("#tl-data") or "{}")["sessions"][0]["phases"]
            assert sorted(phases.values()) == ["exploration", "scenarios"], phases
            for row, name in phases.items():
                page.evaluate(f"document.getElementById('tl-view').scrollTop = {int(row)} * 26")
                page.wait_for_selector(f'#tl-spacer text.phase-t:text("phase: {name}")', timeout=5000)
        page.evaluate("window.scrollTo(0, 0)")
        page.wait_for_function("window.scrollY === 0")
        shots = IMG if os.environ.get("PROTO_PROBE_UPDATE_IMAGES") == "1" else path.parent
        shots.mkdir(parents=True, exist_ok=True)
        page.screenshot(
            path=str(shots / f"report-{kind}.png"), full_page=True, clip={"x": 0, "y": 0, "width": 1280, "height": 1500}
        )

        page.emulate_media(media="print")
        assert not page.locator("#tl-view").is_visible() and page.locator("article.finding").first.is_visible()
        assert opened.errors == []
    finally:
        opened.close()


def _exchanged_with(word: int) -> set[str]:
    """The command words a frame of ``word`` may be paired with: its replies, or the requests it answers."""
    out = set()
    for spec in PROFILE:
        if spec.command == word:
            out |= {f"0x{w:04X}" for w in spec.all_replies}
        elif word in spec.all_replies:
            out.add(spec.hex)
    return out


GAP_AT = 30_000  #: the exchange of the 100,000-frame session whose reply the capture lost


def _big_session(frames: int) -> tuple[list[Record], list[Finding]]:
    """``frames`` records of 0x4807/0x4808 exchanges, a silence now and then, a wrong reply every 5,000."""
    profile = PROFILE
    ask = json.dumps({"robot": 1, "conveyorID": 1}).encode()
    good = json.dumps(payload(0x4808)).encode()
    bad_body = payload(0x4808)
    bad_body["conveyor"]["encoderValue"] = "72361"
    bad = json.dumps(bad_body).encode()
    records = [Record(0, T0, 1, None, ConnEvent("open", "127.0.0.1"))]
    findings: list[Finding] = []
    t = T0
    i = 0
    while len(records) < frames - 1:
        seq = len(records)
        wrong = i % 5000 == 4999
        records.append(Record(seq, t, 1, Direction.C2S, Frame(0x4807, ask)))
        if i == GAP_AT:  # the capture lost this reply: a gap in the controller's stream
            records.append(Record(seq + 1, t + 0.0004, 1, Direction.S2C, ConnEvent("gap", missing=len(good) + 10)))
        else:
            records.append(Record(seq + 1, t + 0.0004, 1, Direction.S2C, Frame(0x4808, bad if wrong else good)))
        if wrong:
            findings.append(
                Finding(
                    "REPLY-SCHEMA",
                    "error",
                    "0x4808",
                    f"{profile.name_of(0x4808)} breaking its schema: conveyor.encoderValue: '72361' is not of type "
                    "'integer'",
                    (seq + 1,),
                    "big.mcap",
                    side="controller",
                )
            )
        t += 3.0 if i % 10000 == 9999 else 0.01
        i += 1
    records.append(Record(len(records), t, 1, None, ConnEvent("close")))
    return records, findings


def test_a_100000_frame_session_stays_responsive(browser: Any, tmp_path: Path) -> None:
    records, findings = _big_session(100_000)
    report = Report("check", "big.mcap", PROFILE.name, findings)
    page_path = tmp_path / "big.html"
    page_path.write_text(render_html(report, None, RunContext(PROFILE, {"big.mcap": records})), encoding="utf-8")
    opened = Opened(browser, page_path)
    page = opened.page
    try:
        assert opened.errors == [] and opened.load_s < LOAD_BOUND_S, opened.load_s
        assert page.inner_text("#tl-count") == "100,000 of 100,000 records"
        assert page.locator("#tl-spacer g.row").count() < 200  # a window, not the session
        flagged = f"{2 * len(findings)} of"  # each wrong reply and its request
        started = time.perf_counter()
        page.check("#tl-failing")
        page.wait_for_function(f"document.getElementById('tl-count').textContent.startsWith('{flagged}')")
        page.select_option("#tl-filter", "0x4807")
        page.wait_for_function(f"document.getElementById('tl-count').textContent.startsWith('{flagged}')")
        page.uncheck("#tl-failing")
        page.wait_for_function(
            "document.getElementById('tl-count').textContent.startsWith('99,997 of')"
        )  # all frames: the lost reply is a gap, not a 0x4808
        assert time.perf_counter() - started < FILTER_BOUND_S
        # the last exchange, 100,000 rows down: scrolled to and drawn
        page.evaluate("location.hash = '#tl-0-99997'")
        page.wait_for_selector('#tl-spacer g.row[data-seq="99997"]', timeout=5000)
        assert page.evaluate("document.getElementById('tl-view').scrollTop") > 1_000_000
        # the first silence (3 s after the 10,000th exchange) is marked on the row after it
        page.evaluate("location.hash = '#tl-0-20001'")
        page.wait_for_selector('#tl-spacer g.row[data-seq="20001"] text.idle-t', timeout=5000)
        assert "3.00 s idle" in (page.text_content('#tl-spacer g.row[data-seq="20001"] text.idle-t') or "")
        # the lost reply's gap is drawn across the lanes, as what it is
        gap = 1 + 2 * GAP_AT + 1
        page.evaluate(f"location.hash = '#tl-0-{gap}'")
        page.wait_for_selector(f'#tl-spacer g.row[data-seq="{gap}"] line.gap-line', state="attached", timeout=5000)
        # connection events are drawn across the lanes
        page.evaluate("location.hash = '#tl-0-0'")
        page.wait_for_selector('#tl-spacer g.row[data-seq="0"] line.ev-line', state="attached", timeout=5000)
        assert opened.errors == []
    finally:
        opened.close()
