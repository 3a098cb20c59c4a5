"""The pytest plugin: inert without --proto-probe-target; with it, scenarios, phases and rule groups
are test items run against a live controller (the real sim here), failures show their evidence,
and pytest's own JUnit output lists them."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from proto_probe.sim.server import running_sim

pytest_plugins = ["pytester"]

#: the plugin comes in through its pytest11 entry point once proto-probe is installed with it;
#: a checkout not installed that way loads it by name
PLUGIN = (
    [] if any(e.name == "proto_probe" for e in entry_points(group="pytest11")) else ["-p", "proto_probe.pytest_plugin"]
)
QUICK = ["--proto-probe-examples", "3", "--proto-probe-idle", "0.2", "--proto-probe-seed", "1"]


def test_without_a_target_the_plugin_does_nothing(pytester: pytest.Pytester) -> None:
    pytester.makepyfile("def test_one():\n    assert True\n")
    result = pytester.runpytest(*PLUGIN)
    result.assert_outcomes(passed=1)
    assert "proto-probe: certifying" not in result.stdout.str()  # no session header, no items of its own
    help_text = pytester.runpytest(*PLUGIN, "--help").stdout.str()
    assert "--proto-probe-target" in help_text


def test_a_clean_controller_passes_every_item(pytester: pytest.Pytester, tmp_path: Path) -> None:
    junit = tmp_path / "junit.xml"
    with running_sim() as sim:
        result = pytester.runpytest(
            *PLUGIN,
            *QUICK,
            "--proto-probe-target",
            sim.address,
            "--proto-probe-record",
            str(tmp_path / "s.mcap"),
            f"--junitxml={junit}",
            "-v",
        )
    result.assert_outcomes(passed=10 + 2 + 11 - 1, skipped=1)  # move-to-taught needs --allow-motion
    result.stdout.fnmatch_lines(
        [
            "*proto-probe: certifying 127.0.0.1:*",
            "*scenario?sweep? PASSED*",
            "*scenario?move-to-taught? SKIPPED*",
            "*rules?PAIR? PASSED*",
        ]
    )
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    assert {"scenario[sweep]", "exploration", "robustness", "rules[STATE]", "rules[MODEL]"} <= set(cases)
    assert (tmp_path / "s.mcap").stat().st_size > 1000


def test_failures_show_the_findings_and_their_evidence(pytester: pytest.Pytester, tmp_path: Path) -> None:
    junit = tmp_path / "junit.xml"
    with running_sim(faults=["set-not-persisted"]) as sim:
        result = pytester.runpytest(
            *PLUGIN,
            *QUICK,
            "--proto-probe-target",
            sim.address,
            "--proto-probe-record",
            str(tmp_path / "f.mcap"),
            f"--junitxml={junit}",
        )
    assert result.ret == 1
    outcomes = result.parseoutcomes()
    assert outcomes["failed"] >= 2  # the wait-point scenario and the STATE rule group at least
    result.stdout.fnmatch_lines(["*STATE-SET-INQUIRE (error) 0x483A:*", f"*evidence: {tmp_path / 'f.mcap'} #*"])
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    failure = cases["rules[STATE]"].find("failure")
    assert failure is not None and "0x483A" in (failure.get("message", "") + (failure.text or ""))
    assert cases["scenario[wait-point]"].find("failure") is not None
    assert cases["scenario[sweep]"].find("failure") is not None  # the sweep sets and reads the wait point too


def test_an_unreachable_target_stops_the_run(pytester: pytest.Pytester) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = pytester.runpytest(*PLUGIN, "--proto-probe-target", f"127.0.0.1:{port}")
    assert result.ret == 2
    result.stdout.fnmatch_lines([f"*proto-probe: cannot connect to 127.0.0.1:{port}*"])
    bad = pytester.runpytest(*PLUGIN, "--proto-probe-target", "nohost")
    assert bad.ret != 0
    assert "expected HOST:PORT" in bad.stderr.str() + bad.stdout.str()
