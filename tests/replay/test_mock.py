"""``proto-probe sim --from FILE``: a mock controller answering as the recordings did, run as the
real process; the replay of its own recording against it shows no difference, a request it never
saw gets the closest recorded reply with its own ids, an unknown one is counted at exit, and
certify's scenarios pass against the mock of a certify recording."""

from __future__ import annotations

import json
import signal
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from proto_probe.sim.server import running_sim
from proto_probe.wire.frame import Frame, FrameDecoder, encode, parse_payload
from tests.helpers.processes import certify_proc, start_sim
from tests.helpers.replay import main, record_session
from tests.helpers.sim_session import commissioning

QUICK = ("--seed", "1", "--examples", "3", "--idle", "0.2")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    yield record_session(tmp_path_factory.mktemp("rec") / "clean.mcap", script=commissioning)


@contextmanager
def mock(*files: Path) -> Iterator[tuple[str, list[str]]]:
    """The mock as a process; yields its address and, once stopped (SIGINT), its stderr lines."""
    proc, address = start_sim("--from", *map(str, files))
    lines: list[str] = []
    try:
        yield address, lines
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        lines.extend(err.splitlines())
    assert proc.returncode == 0, err


def ask(address: str, command: int, payload: object) -> list[Frame]:
    host, port = address.rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=5) as sock:
        sock.sendall(encode(command, json.dumps(payload).encode()))
        sock.shutdown(socket.SHUT_WR)  # the mock answers, then sees our end and closes
        decoder, frames = FrameDecoder(), []
        while data := sock.recv(65536):
            frames += [f for f in decoder.feed(data) if isinstance(f, Frame)]
    return frames


def test_the_mock_answers_as_recorded(recording: Path, tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    with mock(recording) as (address, stderr):
        code, out, err = main("replay", str(recording), "--target", address, "--report", str(report))
        assert code == 0, out + err
        assert json.loads(report.read_text())["findings"] == []
        # a point never inquired in the recording: the closest recorded request's reply, our ids
        [reply] = ask(address, 0x4812, {"robot": 1, "conveyorID": 1, "posNum": 3})
        assert reply.command == 0x4813 and parse_payload(reply)[0]["posNum"] == 3
        # a heartbeat with a time never recorded: echoed, as the spec says
        [beat] = ask(address, 0x7266, {"time": 42})
        assert (beat.command, parse_payload(beat)[0]) == (0x7267, {"time": 42})
        assert ask(address, 0x4899, {"robot": 1}) == []  # a command never recorded: no reply
    [summary] = [line for line in stderr if line.startswith("sim --from:")]
    assert "closest" in summary and "not answered: 0x4899 x1" in summary


def test_bad_input_to_the_mock_is_a_one_line_usage_error(tmp_path: Path) -> None:
    (tmp_path / "junk").write_bytes(b"junk")
    code, _, err = main("sim", "--port", "0", "--from", str(tmp_path / "junk"))
    assert code == 2 and "cannot read" in err and err.count("\n") == 1
    code, _, err = main("sim", "--port", "0", "--from", str(tmp_path / "junk"), "--fault", "no-reply")
    assert code == 2 and "--fault cannot be combined with --from" in err


def test_certify_scenarios_pass_against_the_mock_of_a_certify_recording(tmp_path: Path) -> None:
    recorded = tmp_path / "certify.mcap"
    with running_sim() as sim:
        proc = certify_proc(sim.address, "--phases", "scenarios", *QUICK, "--record", str(recorded), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = tmp_path / "r.json"
    with mock(recorded) as (address, _):
        proc = certify_proc(
            address, "--phases", "scenarios", *QUICK, "--record", str(tmp_path / "again.mcap"), "--report", str(report)
        )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    doc = json.loads(report.read_text())
    assert doc["verdict"] == "pass" and [f for f in doc["findings"] if f["severity"] == "error"] == []
