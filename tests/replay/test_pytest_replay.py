"""``pytest --proto-probe-replay FILE --proto-probe-target HOST:PORT`` through pytester: one item per
recorded connection, passing against a clean sim, failing with the difference against a faulty
one, and pytest's own JUnit listing the items."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest

from proto_probe.sim.server import running_sim
from tests.helpers.replay import record_session
from tests.helpers.sim_session import commissioning
from tests.test_pytest_plugin import PLUGIN

pytest_plugins = ["pytester"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Two connections of the commissioning session."""
    yield record_session(tmp_path_factory.mktemp("rec") / "two.mcap", script=commissioning, connections=2)


def test_one_item_per_recorded_connection(pytester: pytest.Pytester, recording: Path, tmp_path: Path) -> None:
    junit = tmp_path / "junit.xml"
    with running_sim() as sim:
        args = [*PLUGIN, "--proto-probe-replay", str(recording), "--proto-probe-target", sim.address]
        result = pytester.runpytest(*args, f"--junitxml={junit}", "-v")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(
        ["*proto-probe: replaying*", "*replay?two.mcap#1? PASSED*", "*replay?two.mcap#2? PASSED*"]
    )
    names = [c.get("name") for c in ET.parse(junit).getroot().iter("testcase")]
    assert names == ["replay[two.mcap#1]", "replay[two.mcap#2]"]


def test_a_difference_fails_its_connection_with_the_evidence(pytester: pytest.Pytester, recording: Path) -> None:
    with running_sim(faults=["wrong-conveyor-id"]) as sim:
        args = [*PLUGIN, "--proto-probe-replay", str(recording), "--proto-probe-target", sim.address]
        result = pytester.runpytest(*args)
    result.assert_outcomes(failed=2)
    result.stdout.fnmatch_lines(
        ["*REPLAY-DIFF (error) 0x4817: connection 1*conveyorID: recorded 1, now 2*", "*evidence:*two.mcap*"]
    )
