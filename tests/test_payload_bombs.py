"""JSON nesting bombs and huge numbers in payloads are findings, never crashes: in decode, in check, through
the sim and through the recording proxy.  A frame holds at most 65,535 payload bytes, so the deepest bomb
one carries is 32,767 levels closed (or 65,535 open): 100,000 levels do not fit in a frame, and are tried
where they do fit (a reproduction file, tests/test_security.py)."""

from __future__ import annotations

import json
import tempfile
from functools import cache
from pathlib import Path

import pytest

from proto_probe.proxy.thread import running_proxy
from proto_probe.recording.reader import read_mcap
from proto_probe.sim.server import running_sim
from proto_probe.wire.frame import Frame, PayloadError, encode
from tests.helpers.cli import CliRunner
from tests.helpers.hostile import HUGE_FLOAT, HUGE_INTEGER, NESTING_BOMB, OPEN_NESTING, write_seeds
from tests.helpers.simclient import SimClient, ids

BOMBS = (NESTING_BOMB, HUGE_INTEGER, HUGE_FLOAT, OPEN_NESTING)


@cache
def seed(name: str) -> Path:
    return write_seeds(Path(tempfile.mkdtemp(prefix="bombs-")))[name]


@pytest.mark.parametrize("name", ["payloads", "payloads.pcap"])
def test_decode_reports_each_bomb_as_a_frame_and_exits_1(name: str, cli: CliRunner) -> None:
    proc = cli("decode", str(seed(name)), "--format", "jsonl")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    requests = [r for r in rows if r["command"] == "0x4802"]
    assert len(requests) == 4
    assert "nesting too deep" in requests[0]["error"] and "nesting too deep" in requests[3]["error"]
    assert "digits" in requests[1]["error"]  # Python's limit on integer digits: the payload is not read
    assert requests[2]["error"] is None and requests[2]["payload"]["conveyor"] == float("inf")


@pytest.mark.parametrize("name", ["payloads", "payloads.pcap"])
def test_check_judges_the_bombs_as_the_clients_findings(name: str, cli: CliRunner) -> None:
    proc = cli("check", str(seed(name)), "--quiet")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "controller: PASS" in proc.stdout and "client: FAIL" in proc.stdout


def test_the_sim_and_the_proxy_take_the_bombs_and_go_on(tmp_path: Path) -> None:
    rec = tmp_path / "bombs.mcap"
    with running_sim() as sim, running_proxy((sim.host, sim.port), rec) as proxy:
        with SimClient((proxy.host, proxy.port)) as client:
            for body in BOMBS:
                client.send_raw(encode(0x4802, body))
            reply = client.request(0x4802, ids(), 0x4803)  # still answering, on the same connection
            assert reply["robot"] == 1
        with SimClient((proxy.host, proxy.port)) as again:  # and to the next connection
            assert again.request(0x4802, ids(), 0x4803)["robot"] == 1
    c2s = [r.item for r in read_mcap(rec) if r.dir is not None and r.dir.value == "c2s"]
    payloads = [item.payload for item in c2s if isinstance(item, Frame)]
    broken = [item for item in c2s if isinstance(item, PayloadError)]
    assert len(broken) == 3 and HUGE_FLOAT in payloads  # each bomb recorded as sent
