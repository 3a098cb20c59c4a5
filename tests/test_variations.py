"""The sim's variations (sim/variation.py): legitimate readings of the spec other than the sim's
own.  Each one's effect on the wire is tested here; the matrix (certify and check against every
variation and a few combinations, every fault still caught under each) follows below."""

from __future__ import annotations

import time

import pytest

from conftest import CliRunner
from proto_probe.errors import UsageError
from proto_probe.sim.server import running_sim
from proto_probe.sim.variation import VARIATIONS, Variation, parse_variations
from simclient import HEARTBEAT, HEARTBEAT_REPLY, SimClient, ids

# -- the registry and its spelling ------------------------------------------------------------------


def test_parse_variations_spells_every_switch() -> None:
    assert parse_variations([]) == Variation()
    assert parse_variations(["latency=0.3", "pretty"]) == Variation(latency=0.3, pretty=True)
    assert parse_variations(["partial-sets"]).partial_sets == "reject"
    assert parse_variations(["degrees=ratio"]).names == ("degrees=ratio",)
    for bad in (["nope"], ["latency=x"], ["latency=-1"], ["pretty=yes"], ["degrees=grad"], ["latency"]):
        if bad == ["latency"]:
            assert parse_variations(bad).latency == 0.3  # a bare name means the switched value
            continue
        with pytest.raises(UsageError):
            parse_variations(bad)


def test_the_cli_lists_and_refuses_variations(cli: CliRunner) -> None:
    listed = cli("sim", "--list-variations")
    assert listed.returncode == 0
    assert [line.split()[0].split("=")[0] for line in listed.stdout.splitlines()] == [v.name for v in VARIATIONS]
    bad = cli("sim", "--vary", "nope", "--port", "0")
    assert bad.returncode == 2 and "unknown variation 'nope'" in bad.stderr and "Traceback" not in bad.stderr


# -- each variation on the wire ---------------------------------------------------------------------

def test_latency_delays_every_reply_and_keeps_their_order() -> None:
    latency = 0.2
    with running_sim(variation=Variation(latency=latency)) as sim, SimClient(sim.address) as client:
        start = time.monotonic()
        client.send(0x4802, ids())
        client.send(HEARTBEAT, {"time": 7})
        client.send(0x4805, ids())
        got = [client.read() for _ in range(3)]
        elapsed = time.monotonic() - start
    assert [g.command for g in got] == [0x4803, HEARTBEAT_REPLY, 0x4806]
    assert elapsed >= latency
