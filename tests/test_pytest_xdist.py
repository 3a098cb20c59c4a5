"""The pytest plugin under pytest-xdist: several controllers certified at once, each on exactly one
worker and never by two connections at a time (the sims' own logs say so), one JUnit for all of
them; every capture and recording of a folder checked as an item of its own, in parallel, with one
JSON summary written by the controller process, the same with and without ``-n``."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest

from proto_probe.check.files import check_files
from proto_probe.protocol.catalog import load_profile
from tests.helpers.captures import write_pcap
from tests.helpers.cli import REPO
from tests.helpers.processes import start_sim
from tests.helpers.replay import record_session, records_of
from tests.test_pytest_plugin import PLUGIN, QUICK

pytest_plugins = ["pytester"]

#: upper bounds only (a busy machine): the runs themselves take seconds
RUN_TIMEOUT = 240
NO_CACHE = ["-p", "no:cacheprovider"]


@contextmanager
def sims(tmp: Path, *faults: str) -> Iterator[list[tuple[str, Path]]]:
    """One sim process per entry of ``faults`` ("" for a clean one): (HOST:PORT, its log with every connection)."""
    with ExitStack() as stack:
        out = []
        for n, fault in enumerate(faults):
            log = tmp / f"sim{n}.log"
            stream = stack.enter_context(log.open("w"))
            proc, address = start_sim("--verbose", *(["--fault", fault] if fault else []), stderr=stream)
            stack.callback(_stop, proc)
            out.append((address, log))
        yield out


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    proc.wait(30)


def most_at_once(log: Path) -> tuple[int, int]:
    """(connections, most open at once) from a sim's log, which one event loop writes in order: a
    connection is open from its "open from" line to its last line (why it closed)."""
    lines = log.read_text().splitlines()
    spans: dict[str, list[int]] = {}
    for i, line in enumerate(lines):
        _, sep, rest = line.partition(" sim conn ")
        if sep:
            conn = rest.split(":", 1)[0]
            spans.setdefault(conn, [i, i])[1] = i
    at_once = max((sum(1 for a, b in spans.values() if a <= i <= b) for i, _ in spans.values()), default=0)
    return len(spans), at_once


def closed_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{s.getsockname()[1]}"


def cases(junit: Path) -> list[tuple[ET.Element, dict[str, str]]]:
    out = []
    for case in ET.parse(junit).getroot().iter("testcase"):
        props = {p.get("name", ""): p.get("value", "") for p in case.iter("property")}
        out.append((case, props))
    return out


def test_each_controller_is_certified_on_one_worker(pytester: pytest.Pytester, tmp_path: Path) -> None:
    junit = tmp_path / "certify.xml"
    unreachable = closed_port()
    with sims(tmp_path, "", "set-not-persisted") as running:
        (clean, clean_log), (faulty, faulty_log) = running
        targets = [clean, faulty, unreachable]
        result = pytester.runpytest_subprocess(
            *PLUGIN,
            *NO_CACHE,
            "-n",
            "2",
            *QUICK,
            *(a for t in targets for a in ("--proto-probe-target", t)),
            "--proto-probe-record",
            str(tmp_path / "run.mcap"),
            f"--junitxml={junit}",
            timeout=RUN_TIMEOUT,
        )
    assert result.ret == 1, result.stdout.str()
    result.stdout.fnmatch_lines([f"*proto-probe: certifying {clean}, {faulty}, {unreachable} (each on one worker*"])
    by_target: dict[str, list[tuple[ET.Element, dict[str, str]]]] = {}
    for case, props in cases(junit):
        by_target.setdefault(props["proto-probe-target"], []).append((case, props))
    assert set(by_target) == set(targets)
    for target, mine in by_target.items():
        assert len(mine) == 10 + 2 + 11  # scenarios, exploration and robustness, rule groups
        assert {c.get("classname") for c, _ in mine} == {f"proto-probe-{target}"}
        assert len({p["proto-probe-worker"] for _, p in mine}) == 1, target  # one worker per controller
    workers = {by_target[t][0][1]["proto-probe-worker"] for t in (clean, faulty)}
    assert workers == {"gw0", "gw1"}  # two controllers at once

    def failed(target: str) -> set[str]:
        return {str(c.get("name")) for c, _ in by_target[target] if c.find("failure") is not None}

    assert failed(clean) == set()
    names = {str(c.get("name")) for c, _ in by_target[faulty]}
    assert {"rules[STATE]", "scenario[wait-point]"} <= failed(faulty) < names  # its own defect, not all of it
    assert len(failed(unreachable)) == 23  # an unreachable one fails its own items, not the session
    failure = next(c for c, _ in by_target[unreachable]).find("failure")
    assert failure is not None
    assert f"cannot connect to {unreachable}" in failure.get("message", "") + (failure.text or "")
    for log in (clean_log, faulty_log):
        connections, at_once = most_at_once(log)
        assert connections >= 1 and at_once == 1, (log.name, connections, at_once)
    for target in (clean, faulty):  # a recording per controller
        assert (tmp_path / f"run-{target.replace(':', '-')}.mcap").stat().st_size > 1000


def test_under_xdist_one_unreachable_controller_fails_its_items(pytester: pytest.Pytester) -> None:
    """A worker cannot stop the run (xdist would call it a crash): the items fail with the reason."""
    target = closed_port()
    result = pytester.runpytest_subprocess(*PLUGIN, *NO_CACHE, "-n", "2", "--proto-probe-target", target)
    result.assert_outcomes(failed=23)
    result.stdout.fnmatch_lines([f"*proto-probe: cannot connect to {target}*"])
    assert "crashed" not in result.stdout.str()


@pytest.fixture(scope="module")
def field(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of field files: recordings made here (one from a faulty controller), a pcap of one of
    them, the sample captures, and a file that is neither."""
    root = tmp_path_factory.mktemp("field")
    (root / "site-a").mkdir()
    (root / "site-b").mkdir()
    clean = record_session(root / "site-a" / "commissioning.mcap")
    record_session(root / "site-b" / "wrong-id.mcap", faults=["wrong-conveyor-id"])
    write_pcap(records_of(clean), root / "site-b" / "commissioning.pcap")
    shutil.copy(REPO / "captures" / "sim-calc-early.pcapng", root / "site-a")
    shutil.copy(REPO / "captures" / "sim-scenarios.mcap", root / "site-b")
    (root / "site-b" / "notes.txt").write_text("not a capture\n")
    return root


def summary_of(pytester: pytest.Pytester, field: Path, out: Path, *args: str) -> tuple[Any, dict[str, Any]]:
    junk = field.parent / "junk.mcap"  # named outright: an item, failing with its one line
    junk.write_bytes(b"not a recording\n")
    result = pytester.runpytest_subprocess(
        *PLUGIN,
        *NO_CACHE,
        *args,
        "--proto-probe-check",
        str(field),
        "--proto-probe-check",
        str(field / "site-*" / "*.mcap"),  # the same files again: each is one item
        "--proto-probe-check",
        str(junk),
        "--proto-probe-summary",
        str(out / "summary.json"),
        f"--junitxml={out / 'check.xml'}",
        timeout=RUN_TIMEOUT,
    )
    return result, json.loads((out / "summary.json").read_text())


def test_every_file_is_an_item_checked_in_parallel_with_one_summary(
    pytester: pytest.Pytester, field: Path, tmp_path: Path
) -> None:
    result, summary = summary_of(pytester, field, tmp_path, "-n", "2")
    result.assert_outcomes(passed=3, failed=3)
    # the failing items are reported in the order the workers finish them: each in its own order only
    for failing in (
        ["*WF-CALC-3POINTS (error) 0x4810:*", f"*evidence: {field / 'site-a' / 'sim-calc-early.pcapng'} #*"],
        ["*proto-probe: cannot read *junk.mcap*"],
    ):
        result.stdout.fnmatch_lines([f"proto-probe: checking 6 file(s) of {field}, *", *failing])
        result.stdout.fnmatch_lines(
            [*failing, "proto-probe check: 6 file(s): 3 pass, 2 fail, 1 error; summary in *summary.json"]
        )
    files = {Path(e["file"]).name: e for e in summary["files"]}
    assert set(files) == {
        "commissioning.mcap",
        "commissioning.pcap",
        "wrong-id.mcap",
        "sim-calc-early.pcapng",
        "sim-scenarios.mcap",
        "junk.mcap",
    }
    profile = load_profile()
    for name, entry in files.items():
        if name == "junk.mcap":
            assert entry["verdict"] == "error" and "cannot read" in entry["error"]
            continue
        report = check_files([entry["file"]], profile).report  # what `proto-probe check FILE` says
        assert (entry["verdict"], entry["controller"], entry["client"]) == (report.verdict, *report.sides.values())
        assert entry["errors"] == sum(f.severity == "error" for f in report.findings)
    assert files["wrong-id.mcap"]["verdict"] == files["sim-calc-early.pcapng"]["verdict"] == "fail"
    assert files["commissioning.pcap"]["kind"] == "pcap" and files["commissioning.pcap"]["verdict"] == "pass"
    total = summary["total"]
    assert (total["files"], total["pass"], total["fail"], total["error"], total["verdict"]) == (6, 3, 2, 1, "fail")
    assert total["records"] == sum(e.get("records", 0) for e in files.values()) > 1000
    assert total["workers"] == ["gw0", "gw1"]  # checked in parallel
    junit = {str(c.get("name")): props for c, props in cases(tmp_path / "check.xml")}
    assert junit[f"check[{field / 'site-b' / 'wrong-id.mcap'}]"]["proto-probe-verdict"] == "fail"

    serial = tmp_path / "serial"
    serial.mkdir()
    result, alone = summary_of(pytester, field, serial, "-p", "no:xdist")
    result.assert_outcomes(passed=3, failed=3)
    assert alone["total"]["workers"] == ["main"]
    kept = ("file", "kind", "verdict", "records", "errors", "warnings", "controller", "client")

    def verdicts(doc: dict[str, Any]) -> list[dict[str, Any]]:
        return [{k: e.get(k) for k in kept} for e in doc["files"]]

    assert verdicts(alone) == verdicts(summary) and alone["total"]["verdict"] == summary["total"]["verdict"]


def test_bad_options_stop_the_run_with_one_line(pytester: pytest.Pytester, tmp_path: Path) -> None:
    def error(*args: str) -> str:
        result = pytester.runpytest(*PLUGIN, *NO_CACHE, *args)
        assert result.ret == pytest.ExitCode.USAGE_ERROR, args
        return result.stderr.str()

    # paths outside this checkout: pytest takes a path argument's folder's pyproject.toml as its own
    recording = tmp_path / "scenarios.mcap"
    shutil.copy(REPO / "captures" / "sim-scenarios.mcap", recording)
    assert "no file matches it" in error("--proto-probe-check", str(tmp_path / "none" / "*.pcap"))
    assert "no such directory" in error("--proto-probe-check", str(tmp_path), "--proto-probe-summary", "/no/dir/s.json")
    assert "summary of --proto-probe-check" in error("--proto-probe-summary", str(tmp_path / "s.json"))
    assert "given twice" in error("--proto-probe-target", "127.0.0.1:1", "--proto-probe-target", "127.0.0.1:1")
    assert "expected HOST:PORT" in error("--proto-probe-target", "127.0.0.1:1", "--proto-probe-target", "nohost")
    assert "every worker at once" in error("-n", "2", "--dist", "each", "--proto-probe-target", "127.0.0.1:1")
    replay = ("--proto-probe-replay", str(recording))
    assert "takes one" in error(*replay, "--proto-probe-target", "127.0.0.1:1", "--proto-probe-target", "127.0.0.1:2")
