"""The certifier's TCP client against the real sim on 127.0.0.1: replies, timeouts, wrong and
corrupt replies, the heartbeat keeping an idle connection open, records in order."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest

from proto_probe.certify.client import Client, NotConnected, TargetUnreachable, TraceSink
from proto_probe.certify.gate import Gate, UnsafeRequest
from proto_probe.protocol.catalog import load_profile
from proto_probe.sim.server import running_sim
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import CrcMismatch, Frame, GarbageSkipped

PROFILE = load_profile()
IDS = {"robot": 1, "conveyorID": 8}


class Recorder:
    def __init__(self) -> None:
        self.records: list[Record] = []

    def __call__(self, record: Record) -> None:
        self.records.append(record)

    def commands(self, direction: Direction) -> list[int]:
        return [r.item.command for r in self.records if r.dir == direction and isinstance(r.item, Frame)]


@pytest.fixture
def seen() -> Recorder:
    return Recorder()


def client_for(address: tuple[str, int], seen: Recorder, **kw: Any) -> Client:
    sink = TraceSink()
    sink.attach([seen])
    client = Client(address[0], address[1], PROFILE, sink, **kw)
    client.connect()
    return client


@pytest.fixture
def sim() -> Iterator[tuple[str, int]]:
    with running_sim() as s:
        yield s.host, s.port


def test_request_gets_its_reply_and_every_record_is_observed_in_order(sim: tuple[str, int], seen: Recorder) -> None:
    client = client_for(sim, seen)
    answer = client.request(0x4802, IDS)
    assert answer.outcome == "answered" and answer.reply is not None
    assert answer.reply.command == 0x4803 and answer.payload["conveyorID"] == 8
    assert client.request(0x4801, {"robot": 1}).outcome == "sent"  # no reply documented: not waited for
    client.close()
    kinds = [(r.dir, type(r.item).__name__, r.command) for r in seen.records]
    assert kinds[:3] == [(None, "ConnEvent", None), (Direction.C2S, "Frame", 0x4802), (Direction.S2C, "Frame", 0x4803)]
    assert isinstance(seen.records[-1].item, ConnEvent) and seen.records[-1].item.kind == "close"
    assert [r.seq for r in seen.records] == list(range(len(seen.records)))
    assert answer.frames == (1, 2)


@pytest.mark.parametrize(
    ("fault", "command", "outcome", "reply"),
    [
        ("no-reply", 0x4807, "timeout", None),
        ("reply-wrong-command", 0x4805, "wrong", 0x4803),
        # a bad frame is known once the next frame's sync shows where it ends: here the heartbeat's answer
        ("bad-reply-crc", 0x4831, "corrupt", None),
        ("split-replies", 0x4802, "answered", 0x4803),
    ],
)
def test_outcomes(fault: str, command: int, outcome: str, reply: int | None, seen: Recorder) -> None:
    with running_sim(faults=[fault]) as s:
        client = client_for(
            (s.host, s.port), seen, timeout=0.3 if outcome == "timeout" else 2.0, heartbeat_interval=0.1
        )
        t0 = time.monotonic()
        answer = client.request(command, IDS)
        assert answer.outcome == outcome
        if reply is not None:
            assert answer.reply is not None and answer.reply.command == reply
        if outcome == "timeout":
            assert 0.3 <= time.monotonic() - t0 < 2.0
        if outcome == "corrupt":
            assert answer.reply is not None and isinstance(answer.reply.item, CrcMismatch)
        client.close()


def test_a_late_reply_is_not_taken_for_the_answer_to_the_next_request(seen: Recorder) -> None:
    with running_sim(faults=["slow-reply", "no-reply"], reply_delay=0.4) as s:
        client = client_for((s.host, s.port), seen)
        assert client.request(0x4831, IDS, timeout=0.1).outcome == "timeout"
        answer = client.request(0x4807, IDS, timeout=1.0)  # the 0x4832 arrives meanwhile
        assert answer.outcome == "timeout"
        assert 0x4832 in [r.command for r in answer.seen]
        assert client.request(0x4802, IDS).outcome == "answered"
        client.close()


def test_heartbeat_keeps_an_idle_connection_open(seen: Recorder) -> None:
    with running_sim(idle_timeout=0.6) as s:
        client = client_for((s.host, s.port), seen, heartbeat_interval=0.2)
        client.idle(1.5)
        assert client.connected
        assert client.request(0x4802, IDS).outcome == "answered"
        assert len(client.heartbeats) >= 4
        assert all(hb.answer is not None for hb in client.heartbeats[:-1])
        assert client.unanswered_heartbeats() == []
        client.close()
        # the same idle period without heartbeats: the sim drops the connection
        quiet = client_for((s.host, s.port), seen, heartbeat_interval=60.0)
        quiet.idle(1.2)
        assert not quiet.connected
        with pytest.raises(NotConnected):
            quiet.request(0x4802, IDS)
        last = seen.records[-1].item
        assert isinstance(last, ConnEvent) and last.kind == "close" and "controller" in last.detail


def test_unanswered_heartbeats_are_listed(seen: Recorder) -> None:
    with running_sim(faults=["no-heartbeat"]) as s:
        client = client_for((s.host, s.port), seen, heartbeat_interval=0.1, timeout=0.1)
        client.idle(0.5)
        assert client.connected
        assert client.heartbeats and len(client.unanswered_heartbeats()) >= 2
        client.close()


def test_broken_bytes_are_recorded_as_what_they_are(seen: Recorder) -> None:
    with running_sim(faults=["close-on-malformed"]) as s:
        client = client_for((s.host, s.port), seen)
        client.send_bytes(b"\x01\x02\x03garbage")
        client.send(0x4802, IDS)
        deadline = time.monotonic() + 5
        while client.connected and time.monotonic() < deadline:
            client.idle(0.05)
        assert not client.connected
        c2s = [r.item for r in seen.records if r.dir == Direction.C2S]
        assert isinstance(c2s[0], GarbageSkipped) and c2s[0].raw == b"\x01\x02\x03garbage"
        last = seen.records[-1].item
        assert isinstance(last, ConnEvent) and last.kind == "close" and "controller" in last.detail


def test_the_guard_refuses_before_anything_is_sent(sim: tuple[str, int], seen: Recorder) -> None:
    gate = Gate.for_profile(PROFILE, 1, [8, 9], allow_motion=False)
    client = client_for(sim, seen, guard=gate.check)
    with pytest.raises(UnsafeRequest, match="conveyorID 3"):
        client.request(0x4836, {"robot": 1, "conveyorID": 3})
    with pytest.raises(UnsafeRequest, match="moves the robot"):
        client.request(0x4837, {"robot": 1, "conveyorID": 8, "type": 1})
    assert seen.commands(Direction.C2S) == []
    client.close()


def test_unreachable_target() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    client = Client("127.0.0.1", port, PROFILE, TraceSink())
    with pytest.raises(TargetUnreachable, match=f"cannot connect to 127.0.0.1:{port}"):
        client.connect()


def test_rate_limit_spaces_requests(sim: tuple[str, int], seen: Recorder) -> None:
    client = client_for(sim, seen, rate=25.0)
    t0 = time.monotonic()
    for _ in range(6):
        assert client.request(0x4802, IDS).outcome == "answered"
    assert time.monotonic() - t0 >= 5 / 25.0
    client.close()
