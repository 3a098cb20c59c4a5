"""Replay's options and edges on real sockets: re-addressing, --ignore, --timing recorded, motion
skipped or allowed, malformed frames re-sent byte for byte, a target that goes away mid-replay,
and bad input as one-line usage errors."""

from __future__ import annotations

import json
import socket
import threading
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import pytest

from proto_probe.replay.driver import Driver, _Conn
from proto_probe.sim.server import running_sim
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import Frame, FrameDecoder, PayloadError, encode, parse_payload
from tests.helpers.captures import write_mcap
from tests.helpers.replay import diffs, main, record_session, records_of, replay_cli
from tests.helpers.sim_session import RecordingClient, commissioning

TIMEOUT: tuple[str, ...] = ()  #: the profile's 2 s: no test here waits for a missing reply


def with_malformed(c: RecordingClient) -> None:
    commissioning(c, malformed=True)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    yield record_session(tmp_path_factory.mktemp("rec") / "clean.mcap", script=with_malformed)


def c2s(records: Sequence[Record]) -> list[Record]:
    return [r for r in records if r.dir == Direction.C2S and not isinstance(r.item, ConnEvent)]


def payloads(records: Sequence[Record]) -> list[Any]:
    return [parse_payload(r.item)[0] for r in c2s(records) if type(r.item) is Frame]


# -- re-addressing and masks -------------------------------------------------------------------------


def test_map_conveyor_readdresses_requests_and_expected_replies(recording: Path, tmp_path: Path) -> None:
    new = tmp_path / "new.mcap"
    code, doc, out = replay_cli(
        tmp_path, [recording], *TIMEOUT, "--map-conveyor", "1=5", "--map-conveyor", "2=6", "--record", str(new)
    )
    assert code == 0 and doc["findings"] == [], out
    ids = ("conveyorID", "srcConveyorID", "dstConveyorID")
    mapping = {1: 5, 2: 6}

    def requests(path: Path, motion: bool) -> list[Any]:
        frames = [r.item for r in c2s(records_of(path)) if type(r.item) is Frame and r.command != 0x7266]
        return [parse_payload(f)[0] for f in frames if motion or f.command not in (0x4837, 0x483F)]

    sent = requests(new, True)
    assert {p[k] for p in sent for k in ids if k in p} == {5, 6}
    # nothing else changed: the recorded requests, field for field, but for the conveyor ids
    expected = [{k: mapping[v] if k in ids else v for k, v in p.items()} for p in requests(recording, False)]
    assert sent == expected


def test_ignore_takes_a_field_out_of_the_comparison_not_out_of_the_rules(recording: Path, tmp_path: Path) -> None:
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, faults=["reply-missing-field"])
    assert code == 1 and any(f["command"] == "0x4803" for f in diffs(doc)), out
    code, doc, out = replay_cli(
        tmp_path, [recording], *TIMEOUT, "--ignore", "conveyor.userCoord", faults=["reply-missing-field"]
    )
    assert diffs(doc) == [], out
    # the new session still breaks the schema: the rule engine says so (ignoring is the comparison's business)
    assert {(f["rule"], f["command"]) for f in doc["findings"] if f["severity"] == "error"} == {
        ("REPLY-SCHEMA", "0x4803")
    }
    assert code == 1


# -- motion and malformed frames ------------------------------------------------------------------------


def test_motion_is_skipped_and_listed_unless_allowed(recording: Path, tmp_path: Path) -> None:
    new = tmp_path / "new.mcap"
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, "--record", str(new))
    assert code == 0, out
    assert {(s["command"], s["why"]) for s in doc["skipped"]} == {
        ("0x4837", "moves the robot (give --allow-motion)"),
        ("0x483F", "moves the robot (give --allow-motion)"),
    }
    assert "skipped frame #" in out
    assert not {0x4837, 0x483F} & {r.command for r in c2s(records_of(new))}
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, "--allow-motion", "--record", str(new))
    assert code == 0 and doc["skipped"] == [], out
    assert {0x4837, 0x483F} <= {r.command for r in c2s(records_of(new))}


def test_malformed_recorded_frames_are_re_sent_byte_for_byte(recording: Path, tmp_path: Path) -> None:
    broken = [r.item.raw for r in c2s(records_of(recording)) if isinstance(r.item, PayloadError)]
    assert broken  # the session's deliberately malformed 0x4802
    new = tmp_path / "new.mcap"
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, "--record", str(new))
    assert code == 0, out
    assert [r.item.raw for r in c2s(records_of(new)) if isinstance(r.item, PayloadError)] == broken
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, "--skip-malformed", "--record", str(new))
    assert code == 0, out
    assert not [r for r in c2s(records_of(new)) if isinstance(r.item, PayloadError)]
    assert "--skip-malformed" in {s["why"] for s in doc["skipped"]}


# -- crafted recordings: pacing, a target that goes away ------------------------------------------------


def crafted(path: Path, conns: Sequence[Sequence[float]], t0: float = 1_800_000_000.0) -> Path:
    """A recording of heartbeats: per connection, one 0x7266 (and its 0x7267) at each offset."""
    records: list[Record] = []

    def add(conn: int, t: float, d: Direction | None, item: Any) -> None:
        records.append(Record(len(records), t, conn, d, item))

    for n, offsets in enumerate(conns, 1):
        add(n, t0, None, ConnEvent("open", "10.0.0.1"))
        for i, dt in enumerate(offsets):
            body = json.dumps({"time": 1000 * n + i}).encode()
            add(n, t0 + dt, Direction.C2S, FrameDecoder().feed(encode(0x7266, body))[0])
            add(n, t0 + dt + 0.001, Direction.S2C, FrameDecoder().feed(encode(0x7267, body))[0])
        end = t0 + (offsets[-1] if offsets else 0) + 0.01
        add(n, end, Direction.C2S, ConnEvent("half_close", "FIN"))
        add(n, end, None, ConnEvent("close", ""))
        t0 = end + 1
    return write_mcap(records, path)


def test_timing_recorded_keeps_the_recorded_pace(tmp_path: Path) -> None:
    rec = crafted(tmp_path / "paced.mcap", [[0.0, 0.4]])
    for timing, paced in (("fast", False), ("recorded", True)):
        new = tmp_path / f"{timing}.mcap"
        code, doc, out = replay_cli(tmp_path, [rec], "--timing", timing, "--record", str(new))
        assert code == 0 and doc["findings"] == [], out
        first, second = [r.t for r in c2s(records_of(new)) if r.command == 0x7266]
        assert (second - first >= 0.4) is paced


class VanishingTarget:
    """Answers ``answers`` heartbeats on its first connection, then closes it and stops listening."""

    def __init__(self, answers: int) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.answers = answers
        self.thread = threading.Thread(target=self.serve, daemon=True)

    def serve(self) -> None:
        conn, _ = self.listener.accept()
        self.listener.close()  # no second connection
        decoder = FrameDecoder()
        left = self.answers
        with conn:
            while left > 0:
                data = conn.recv(65536)
                if not data:
                    return
                for item in decoder.feed(data):
                    if isinstance(item, Frame) and item.command == 0x7266 and left > 0:
                        conn.sendall(encode(0x7267, item.payload))
                        left -= 1


@contextmanager
def vanishing(answers: int) -> Iterator[VanishingTarget]:
    target = VanishingTarget(answers)
    target.thread.start()
    try:
        yield target
    finally:
        target.thread.join(10)


def test_a_target_that_goes_away_mid_replay_gets_a_report_and_exit_2(tmp_path: Path) -> None:
    rec = crafted(tmp_path / "two.mcap", [[0.0, 0.01, 0.02], [0.0]])
    report, junit = tmp_path / "r.json", tmp_path / "r.xml"
    with vanishing(2) as target:
        code, out, err = main(
            "replay", str(rec), "--target", f"127.0.0.1:{target.port}", "--report", str(report), "--junit", str(junit)
        )
    assert code == 2, out + err
    assert "Traceback" not in err and err.count("\n") == 1 and "cannot connect" in err
    doc = json.loads(report.read_text())
    assert "cannot connect" in doc["aborted"] and doc["verdict"] == "fail"
    conn = [f for f in doc["findings"] if f["rule"] == "REPLAY-CONN"]
    assert len(conn) == 2 and "not sent" in conn[0]["message"] and "cannot connect" in conn[1]["message"]
    assert [c["replayed"] for c in doc["connections"]] == [True, False]
    assert 'name="two.mcap#2"' in junit.read_text() and "not replayed" in junit.read_text()


# -- usage errors --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--map-conveyor", "x"], "expected A=B"),
        (["--map-robot", "1=2", "--map-robot", "1=3"], "given twice"),
        (["--ignore", "pos[x]"], "expected a field path"),
        (["--timeout", "0"], "positive number"),
        (["--report", "r.txt"], "unknown report format"),
    ],
)
def test_bad_options_are_one_line_usage_errors(recording: Path, args: list[str], says: str) -> None:
    with running_sim() as sim:
        code, _, err = main("replay", str(recording), "--target", sim.address, *args)
    assert code == 2 and says in err and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_an_unreadable_file_or_unreachable_target_is_exit_2(recording: Path, tmp_path: Path) -> None:
    (tmp_path / "junk.mcap").write_bytes(b"not a recording")
    with running_sim() as sim:
        code, _, err = main("replay", str(tmp_path / "junk.mcap"), "--target", sim.address)
    assert code == 2 and "cannot read" in err and err.count("\n") == 1
    closed = socket.create_server(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    code, _, err = main("replay", str(recording), "--target", f"127.0.0.1:{port}")
    assert code == 2 and "cannot connect" in err and err.count("\n") == 1


def test_reports_junit_markdown_and_html(recording: Path, tmp_path: Path) -> None:
    junit, md, html = tmp_path / "r.xml", tmp_path / "r.md", tmp_path / "r.html"
    with running_sim(faults=["deg-mismatch"]) as sim:
        code, out, err = main(
            "replay", str(recording), "--target", sim.address, *TIMEOUT, "--junit", str(junit), "--report", str(md)
        )
        assert code == 1, out + err
        assert main("replay", str(recording), "--target", sim.address, *TIMEOUT, "--report", str(html))[0] == 1
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    assert cases["clean.mcap#1"].find("failure") is not None  # a case per recorded connection
    assert cases["0x480F"].find("failure") is not None and cases["0x4803"].find("failure") is None  # per command
    assert "REPLAY-DIFF" in md.read_text() and "userFrameDeg" in html.read_text()
    assert "verdict: FAIL" in out and "new: STATE-DEG-RAD 0x480F" in out


def test_mask_poses_for_a_robot_standing_elsewhere(recording: Path, tmp_path: Path) -> None:
    from proto_probe.sim.poses import DEFAULT_JOG, JogScript

    elsewhere = JogScript.of([(p[0] + 10.0, p[1] - 5.0, *p[2:]) for p in DEFAULT_JOG.poses], repeat=True)
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, poses=elsewhere)
    assert code == 1 and {"0x4813", "0x4834"} <= {f["command"] for f in diffs(doc)}, out
    assert doc["changes"]["new"] == []  # the same firmware: no rule breaks, only other poses
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, "--mask-poses", poses=elsewhere)
    assert code == 0 and doc["findings"] == [], out


def test_replay_is_a_command_of_the_cli() -> None:
    from proto_probe.cli import COMMANDS

    assert "replay" in COMMANDS  # a restructuring that drops it from the list must put it back
    code, out, _ = main("replay", "--help")
    assert code == 0 and "--map-conveyor" in out and "--mask-poses" in out


def test_a_write_into_a_full_window_waits_for_the_target_and_times_out_only_when_it_takes_nothing() -> None:
    """The driver's socket is non-blocking: a send into a full window (a target reading slower
    than replay writes) waits for room, bounded by the write timeout; it is no lost target."""
    data = bytes(range(256)) * 8192  # 2 MiB: far beyond both sockets' buffers

    def pair(write_timeout: float) -> tuple[Any, socket.socket]:
        ours, theirs = socket.socketpair()
        ours.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        theirs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        ours.setblocking(False)
        conn = _Conn.__new__(_Conn)  # only its socket and the driver's write timeout take part in a send
        conn.sock, conn.d = ours, cast(Driver, SimpleNamespace(write_timeout=write_timeout))
        return conn, theirs

    conn, theirs = pair(0.3)
    with pytest.raises(TimeoutError, match=r"did not take the data within 0.3 s"):
        conn.send(data)  # nobody reads
    conn.sock.close()
    theirs.close()

    conn, theirs = pair(60.0)
    got = bytearray()
    reader = threading.Thread(target=lambda: got.extend(_read(theirs, len(data))))
    reader.start()
    conn.send(data)  # a reader that takes it all as it can: the send waits for room, does not raise
    reader.join(60)
    assert bytes(got) == data
    conn.sock.close()
    theirs.close()


def _read(sock: socket.socket, n: int) -> bytes:
    out = bytearray()
    while len(out) < n:
        chunk = sock.recv(min(65536, n - len(out)))
        if not chunk:
            break
        out.extend(chunk)
    return bytes(out)
