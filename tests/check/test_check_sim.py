"""End to end: a commissioning session against the real sim, with each of its faults, recorded to
MCAP and to a pcap of the same session, then checked: exactly the fault's rule fires, on the
fault's command word, from both files alike; a clean sim session gives no finding at all."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from proto_probe.check.files import check_files
from proto_probe.check.findings import Finding
from proto_probe.protocol.catalog import load_profile
from proto_probe.sim.faults import FAULTS
from proto_probe.sim.server import running_sim
from proto_probe.sim.variation import PartialSets, Variation
from proto_probe.trace.records import Record
from tests.helpers.captures import write_mcap, write_pcap
from tests.helpers.cli import CliRunner
from tests.helpers.sim_session import (
    CHECK_TIMEOUT,
    CLIENT_MALFORMED,
    EXPECTED,
    MALFORMED,
    RecordingClient,
    commissioning,
    ident,
    run_session,
)

pytestmark = pytest.mark.slow


def session(faults: tuple[str, ...], malformed: bool = False) -> list[Record]:
    with running_sim(faults=faults, reply_delay=1.5) as sim:
        return run_session((sim.host, sim.port), lambda c: commissioning(c, malformed=malformed))


def check(path: Path) -> list[Finding]:
    return check_files([path], load_profile(), reply_timeout=CHECK_TIMEOUT).report.findings


def found(findings: list[Finding]) -> set[tuple[str, str | None]]:
    return {(f.rule, f.command) for f in findings}


_SECONDS = re.compile(r"\d+\.\d+ s\b")


def comparable(findings: list[Finding]) -> list[tuple[str, str | None, str]]:
    # frame numbers differ between a recording and a capture's own numbering; measured seconds are
    # compared by `seconds` (a pcap holds microseconds, an MCAP nanoseconds: 1.2015 s shows as 1.201 or 1.202)
    return [(f.rule, f.command, _SECONDS.sub("T s", re.sub(r"frame \d+", "frame N", f.message))) for f in findings]


def seconds(findings: list[Finding]) -> list[float]:
    """The measured seconds the findings' messages state, in order."""
    return [float(m.group()[:-2]) for f in findings for m in _SECONDS.finditer(f.message)]


@pytest.fixture(scope="module")
def clean_files(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    folder = tmp_path_factory.mktemp("clean")
    records = session(())
    yield write_mcap(records, folder / "clean.mcap"), write_pcap(records, folder / "clean.pcap")


def test_every_sim_fault_has_an_expectation() -> None:
    assert {f.name for f in FAULTS} == set(EXPECTED)


def test_clean_sim_session_gives_no_finding(clean_files: tuple[Path, Path]) -> None:
    mcap, pcap = clean_files
    findings = check(mcap)
    assert findings == [], [str(f) for f in findings]
    assert check(pcap) == []
    report = check_files([mcap], load_profile(), reply_timeout=CHECK_TIMEOUT).report
    rules = report.coverage.rules
    # the session exercises every rule of the profile except the frame-level reaction one
    unexercised = {r for r, c in rules.items() if not c["checked"]}
    # (STATE-PARTIAL-SET needs a client sending partial sets: test_an_hmi_saving_partial_sets_...)
    assert unexercised <= {"CONN-CLOSED-ON-MALFORMED", "STATE-PARTIAL-SET"}, unexercised


@pytest.mark.parametrize("fault", [f.name for f in FAULTS])
def test_each_fault_fires_exactly_its_rule_from_mcap_and_pcap(fault: str, tmp_path: Path) -> None:
    records = session((fault,), malformed=fault in MALFORMED)
    mcap = write_mcap(records, tmp_path / f"{fault}.mcap")
    pcap = write_pcap(records, tmp_path / f"{fault}.pcap")
    from_mcap = check(mcap)
    assert found(from_mcap) == EXPECTED[fault], [str(f) for f in from_mcap]
    from_pcap = check(pcap)
    assert comparable(from_pcap) == comparable(from_mcap)
    assert seconds(from_pcap) == pytest.approx(seconds(from_mcap), abs=0.0011)  # a shown ms, and a us of rounding
    for f in from_mcap:
        assert f.recording == str(mcap) and f.frames


def test_malformed_client_frame_alone_is_the_clients_finding(tmp_path: Path) -> None:
    records = session((), malformed=True)
    findings = check(write_mcap(records, tmp_path / "malformed.mcap"))
    assert found(findings) == {CLIENT_MALFORMED}
    assert findings[0].message.startswith("client sent a 0x4802 frame")


def test_check_cli_on_sim_recordings(cli: CliRunner, clean_files: tuple[Path, Path], tmp_path: Path) -> None:
    mcap, pcap = clean_files
    proc = cli("check", str(mcap), str(pcap), "--timeout", str(CHECK_TIMEOUT), "--strict")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    records = session(("copy-noop",))
    bad = write_mcap(records, tmp_path / "copy-noop.mcap")
    proc = cli("check", str(bad), "--timeout", str(CHECK_TIMEOUT), "--junit", str(tmp_path / "j.xml"))
    assert proc.returncode == 1
    assert proc.stdout.splitlines()[0].startswith("STATE-COPY (error, 5 findings)")


@pytest.mark.parametrize("fault", ["", "copy-noop", "bad-reply-crc", "close-on-malformed", "split-replies"])
def test_recorded_through_the_proxy(fault: str, tmp_path: Path) -> None:
    """The same session recorded by the recording proxy between client and sim."""
    from proto_probe.proxy.thread import running_proxy

    faults = (fault,) if fault else ()
    path = tmp_path / "proxy.mcap"
    with running_sim(faults=faults, reply_delay=1.5) as sim, running_proxy((sim.host, sim.port), path) as proxy:
        run_session((proxy.host, proxy.port), lambda c: commissioning(c, malformed=fault in MALFORMED))
    findings = check(path)
    expected = EXPECTED[fault] if fault else set()
    assert found(findings) == expected, [str(f) for f in findings]


def hmi_saves(c: RecordingClient) -> None:
    """Saves shaped like the vendor HMI's (inexbot/Robot-HMI-React, src/layout/pages/craft/
    ConveyorBeltTracking/conveyor/Basic/index.js and Setsite/index.js): partial sets, one
    undocumented field, each read back."""
    c.ask(0x4801, {**ident(), "conveyor": {"userCoord": 3, "encoderDirection": -1, "checkSpeed": 1}})
    c.ask(0x4802, ident())
    c.ask(0x4830, ident(position={"trackStartXPoint": 12.5, "trackRangeXMax": 800.0}))
    c.ask(0x4831, ident())


@pytest.mark.parametrize("partial_sets", ["store", "reject"])
def test_an_hmi_saving_partial_sets_is_judged_fairly_on_both_sides(partial_sets: PartialSets, tmp_path: Path) -> None:
    with running_sim(variation=Variation(partial_sets=partial_sets)) as sim:
        records = run_session((sim.host, sim.port), hmi_saves)
    report = check_files(
        [write_mcap(records, tmp_path / "hmi.mcap")], load_profile(), reply_timeout=CHECK_TIMEOUT
    ).report
    # the client deviates (warnings of its side); the controller, storing or not, is not wrong
    assert [f for f in report.findings if f.severity == "error"] == [], [str(f) for f in report.findings]
    assert {(f.rule, f.side) for f in report.findings if f.side == "client"} == {
        ("REQUEST-PARTIAL", "client"),
        ("REQUEST-UNDOCUMENTED-FIELD", "client"),
    }
    partial = report.coverage.rules["STATE-PARTIAL-SET"]
    assert partial["checked"] == 2
    if partial_sets == "store":  # what the sets carried reads back
        assert partial["failed"] == 0 and not [f for f in report.findings if f.side == "controller"]
    else:  # ignored: an observation of the controller's choice, never a FAIL
        assert partial["failed"] == 2
        assert {(f.rule, f.severity) for f in report.findings if f.side == "controller"} == {
            ("STATE-PARTIAL-SET", "warning")
        }
    assert report.sides == {"controller": "pass", "client": "pass"}
