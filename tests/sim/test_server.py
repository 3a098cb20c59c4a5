"""The sim through real sockets on 127.0.0.1: every behaviour row, every workflow, every fault
observable on the wire, bad input, many clients, idle drop, the CLI.

Every frame any test receives is validated against its catalog schema by `SimClient`."""

from __future__ import annotations

import copy
import json
import math
import re
import select
import signal
import socket
import struct
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.sim.faults import FAULTS
from proto_probe.sim.server import RunningSim, running_sim
from proto_probe.wire.frame import CrcMismatch, encode
from tests.helpers.cli import CliRunner
from tests.helpers.processes import start_sim
from tests.helpers.simclient import SimClient, ids

PROFILE = load_profile()
R1C1 = ids()


def example(command: int, **changes: Any) -> dict[str, Any]:
    payload: dict[str, Any] = copy.deepcopy(PROFILE.messages[command].schema["examples"][0])
    payload.update(changes)
    return payload


@pytest.fixture
def sim() -> Iterator[RunningSim]:
    with running_sim() as running:
        yield running


@pytest.fixture
def client(sim: RunningSim) -> Iterator[SimClient]:
    with SimClient(sim.address) as c:
        yield c


# -- behavior.md's request -> reply table, row by row --------------------------------------

#: behavior.md "Request -> reply", restated: request -> (reply, or None for no reply)
TABLE: dict[int, int | None] = {
    0x4801: None,
    0x4802: 0x4803,
    0x4804: None,
    0x4805: 0x4806,
    0x4807: 0x4808,
    0x480E: 0x480F,
    0x4811: None,
    0x4810: 0x3C02,
    0x4812: 0x4813,
    0x4814: 0x4813,
    0x4815: None,
    0x4816: 0x4817,
    0x4818: 0x4819,
    0x481A: 0x4819,
    0x481C: 0x481D,
    0x481E: 0x481D,
    0x4821: None,
    0x4822: None,
    0x4823: None,
    0x4830: None,
    0x4831: 0x4832,
    0x4833: 0x4834,
    0x4837: None,
    0x4835: None,
    0x4836: None,
    0x483A: None,
    0x483B: 0x483C,
    0x483D: 0x483E,
    0x483F: None,
    0x7266: 0x7267,
}


def test_table_covers_every_request_of_the_catalog() -> None:
    requests = {m.command for m in PROFILE if m.kind == "request"}
    assert requests - set(TABLE) == {0x4820}  # reply depends on type: its own test
    for command, reply in TABLE.items():
        assert PROFILE.messages[command].replies == (() if reply is None else (reply,))


@pytest.mark.parametrize("command", sorted(TABLE), ids=lambda c: f"0x{c:04X}")
def test_each_row_is_answered_as_the_table_says(client: SimClient, command: int) -> None:
    reply = TABLE[command]
    if reply is None:
        client.assert_unanswered(command, example(command))
    else:
        client.request(command, example(command), reply)
        client.probe()  # exactly one reply


@pytest.mark.parametrize(("kind", "reply"), [(0, 0x4819), (1, 0x481D)])
def test_sensor_clear_answers_by_type(client: SimClient, kind: int, reply: int) -> None:
    client.request(0x4820, {**R1C1, "type": kind}, reply)
    client.probe()


def test_heartbeat_echoes_the_time(client: SimClient) -> None:
    assert client.request(0x7266, {"time": 1765600000000}, 0x7267) == {"time": 1765600000000}


# -- workflows ------------------------------------------------------------------------------


def test_user_frame_calibration_over_the_wire(client: SimClient) -> None:
    assert client.request(0x4810, R1C1, 0x3C02) == {"result": False, "status": {"O": False, "X": False, "Y": False}}
    client.send(0x4811, {**R1C1, "posNum": 1})
    client.send(0x4811, {**R1C1, "posNum": 2})
    assert client.request(0x4810, R1C1, 0x3C02) == {"result": False, "status": {"O": True, "X": True, "Y": False}}
    client.send(0x4811, {**R1C1, "posNum": 3})
    assert client.request(0x4810, R1C1, 0x3C02) == {"result": True, "status": {"O": True, "X": True, "Y": True}}
    got = client.request(0x480E, R1C1, 0x480F)
    p1 = client.request(0x4812, {**R1C1, "posNum": 1}, 0x4813)
    assert got["userFrame"][:2] == [p1["posX"], p1["posY"]]
    assert any(abs(v) > 1e-3 for v in got["userFrame"][3:])  # a real rotation
    assert got["userFrameDeg"][3:] == [math.degrees(v) for v in got["userFrame"][3:]]
    assert client.request(0x4814, {**R1C1, "posNum": 3}, 0x4813)["posNum"] == 3
    client.send(0x4815, R1C1)
    assert client.request(0x4810, R1C1, 0x3C02)["status"] == {"O": False, "X": False, "Y": False}


def test_scripted_poses_make_the_frame(tmp_path: Path) -> None:
    poses = [[100.0, 0.0, 0.0, 0, 0, 0], [200.0, 0.0, 0.0, 0, 0, 0], [100.0, 50.0, 0.0, 0, 0, 0]]
    with running_sim(poses=poses) as sim, SimClient(sim.address) as c:
        for n in (1, 2, 3):
            c.send(0x4811, {**R1C1, "posNum": n})
        assert c.request(0x4810, R1C1, 0x3C02)["result"] is True
        assert c.request(0x480E, R1C1, 0x480F)["userFrame"] == [100.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def test_sensor_calibration_over_the_wire(client: SimClient) -> None:
    client.send(0x4804, example(0x4804, identification={"communication": 0, "sensorTrg": 1, "type": 1}))
    client.request(0x4818, R1C1, 0x4819)
    trigger = client.request(0x481A, R1C1, 0x4819)["sensorCalibration"]
    touch = client.request(0x481A, R1C1, 0x4819)["sensorCalibration"]
    assert trigger["IO_time"] > 0 and touch["calib_time"] >= trigger["IO_time"]
    grab = client.request(0x481E, R1C1, 0x481D)
    assert grab["grabGestureDeg"]["A"] == math.degrees(grab["grabGesture"]["A"])
    client.assert_unanswered(0x4822, R1C1)
    pos = client.request(0x4816, R1C1, 0x4817)
    assert (pos["sensorPos"]["X"], pos["sensorPos"]["Y"]) == (touch["calib_X"], touch["calib_Y"])  # belt stopped
    client.send(0x4823, example(0x4823))
    assert client.request(0x4816, R1C1, 0x4817)["sensorPos"] == example(0x4823)["sensorPos"]


#: the tracking range's fields, in the order of 0x4833's ``type`` (1-7), and the axis each is taught on
RANGE_FIELDS = (
    "trackStartXPoint",
    "trackRangeXMax",
    "trackRangeYMin",
    "trackRangeYMax",
    "trackRangeZMin",
    "trackRangeZMax",
    "receLatestPos",
)
RANGE_AXES = (0, 0, 1, 1, 2, 2, 0)


def teach_range(client: SimClient) -> list[float]:
    """Each point of the tracking range taught (0x4833 types 1-7): the values the sim replies."""
    return [client.request(0x4833, {**R1C1, "type": t}, 0x4834)["value"] for t in range(1, 8)]


def test_teaching_tracking_range_points_stores_nothing(client: SimClient) -> None:
    before = client.request(0x4831, R1C1, 0x4832)
    teach_range(client)
    assert client.request(0x4831, R1C1, 0x4832) == before


def test_taught_range_values_set_back_are_stored_with_their_poses(client: SimClient) -> None:
    values = teach_range(client)
    client.send(0x4830, {**R1C1, "position": dict(zip(RANGE_FIELDS, values, strict=True))})
    position = client.request(0x4831, R1C1, 0x4832)["position"]
    for t, field in enumerate(RANGE_FIELDS):
        assert position[field] == position["posToMove"][t][RANGE_AXES[t]] == values[t]


def test_moving_to_a_taught_range_point_is_not_answered(client: SimClient) -> None:
    teach_range(client)
    client.assert_unanswered(0x4837, {**R1C1, "type": 4})


@pytest.mark.parametrize(
    ("command", "inquiry", "reply"),
    [
        (0x4801, 0x4802, 0x4803),
        (0x4804, 0x4805, 0x4806),
        (0x4823, 0x4816, 0x4817),
        (0x4830, 0x4831, 0x4832),
        (0x483A, 0x483B, 0x483C),
    ],
)
def test_set_then_inquire(client: SimClient, command: int, inquiry: int, reply: int) -> None:
    sent = example(command)
    client.send(command, sent)
    got = client.request(inquiry, R1C1, reply)
    if command == 0x4801:
        got["conveyor"].pop("encoderValue")
        assert {k: got[k] for k in sent} == sent
    elif command == 0x4830:
        got["position"].pop("posToMove")
        assert got == sent
    elif command == 0x483A:
        assert got["pos"] == [*sent["pos"], None] and got["delayDetectTime"] == sent["delayDetectTime"]
    else:
        assert {k: got[k] for k in sent} == sent


def test_copy_then_clear(client: SimClient) -> None:
    client.send(0x4801, example(0x4801, conveyorID=1))
    client.send(0x483A, example(0x483A, conveyorID=1))
    client.send(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    for inquiry, reply in ((0x4802, 0x4803), (0x483B, 0x483C)):
        src = client.request(inquiry, ids(1, 1), reply)
        dst = client.request(inquiry, ids(1, 2), reply)
        for got in (src, dst):  # the live count is not a parameter: each belt keeps its own
            got.get("conveyor", {}).pop("encoderValue", None)
        assert {**src, "conveyorID": 2} == dst
    client.send(0x4836, ids(1, 2))
    cleared, fresh = client.request(0x4802, ids(1, 2), 0x4803), client.request(0x4802, ids(1, 5), 0x4803)
    for got in (cleared, fresh):  # the belt stops at the default speed 0, where it got to meanwhile
        got["conveyor"].pop("encoderValue")
    assert cleared == fresh | {"conveyorID": 2}


def test_the_belt_moves_live(client: SimClient) -> None:
    fast = {"encoderResolution": 1000.0, "speed": 1e6, "minEncoderVal": -9e15, "maxEncoderVal": 9e15}
    client.send(0x4801, example(0x4801, conveyor={**example(0x4801)["conveyor"], **fast}))
    counts = [client.request(0x4807, R1C1, 0x4808)["conveyor"]["encoderValue"] for _ in range(3)]
    counts.append(client.request(0x4802, R1C1, 0x4803)["conveyor"]["encoderValue"])
    assert counts == sorted(counts) and len(set(counts)) == 4  # 1e9 counts/s: every round trip advances
    assert re.search(rb'"encoderValue":-?[0-9]+\.0[,}]', client.chunks[-1])  # a double, like the controller


def test_a_second_client_sees_the_first_clients_state(sim: RunningSim) -> None:
    with SimClient(sim.address) as first, SimClient(sim.address) as second:
        first.send(0x4801, example(0x4801, conveyorID=3, conveyor={**example(0x4801)["conveyor"], "userCoord": 8}))
        first.probe()
        assert second.request(0x4802, ids(1, 3), 0x4803)["conveyor"]["userCoord"] == 8


def test_a_partial_set_like_the_vendor_hmis_is_stored(client: SimClient) -> None:
    """The vendor HMI's conveyor page saves 0x4801 without posRecordMode, speed and track (and adds
    nothing the sim knows): the fields it carries are stored, the others keep their values."""
    before = client.request(0x4802, R1C1, 0x4803)
    saved = {
        **R1C1,
        "compensation": {"encoderVal": 3.0, "time": 1.5},
        "conveyor": {
            "encoderDirection": -1,
            "encoderResolution": 20.0,
            "maxEncoderVal": 1e9,
            "minEncoderVal": -1e9,
            "userCoord": 5,
            "hmiOnly": 1,
        },
    }
    client.send(0x4801, saved)
    after = client.request(0x4802, R1C1, 0x4803)
    assert after["compensation"] == saved["compensation"]
    assert {k: after["conveyor"][k] for k in saved["conveyor"] if k != "hmiOnly"} == {
        k: v for k, v in saved["conveyor"].items() if k != "hmiOnly"
    }
    assert "hmiOnly" not in after["conveyor"]
    for kept in ("posRecordMode", "speed"):
        assert after["conveyor"][kept] == before["conveyor"][kept]
    assert after["track"] == before["track"]


# -- bad input never kills it --------------------------------------------------------------

GOOD = encode(0x4802, json.dumps(R1C1).encode())
BAD_INPUT = {
    "garbage": b"\x00\x01garbage\x4e\x4e\x66",
    "bad crc": GOOD[:-1] + bytes([GOOD[-1] ^ 0xFF]),
    "unknown command": encode(0x4899, json.dumps(R1C1).encode()),
    "a reply word": encode(0x4803, json.dumps(R1C1).encode()),
    "invalid json": encode(0x4801, b'{"robot":1,'),
    "not utf-8": encode(0x4801, b'{"robot":"\xff"}'),
    "empty payload": encode(0x4801, b""),
    "wrong types": encode(0x4801, json.dumps({**example(0x4801), "robot": "1"}).encode()),
    "out of range": encode(0x4801, json.dumps({**example(0x4801), "conveyorID": 10}).encode()),
    "beyond a double": encode(0x483A, json.dumps(example(0x483A)).replace("0.5", "1e999").encode()),
    "wrong type in a partial set": encode(0x4830, json.dumps({**R1C1, "position": {"receLatestPos": "1"}}).encode()),
}


@pytest.mark.parametrize("name", sorted(BAD_INPUT))
def test_bad_input_is_ignored_and_the_connection_goes_on(client: SimClient, name: str) -> None:
    before = client.request(0x4802, R1C1, 0x4803)
    client.send_raw(BAD_INPUT[name])
    client.probe()  # no reply to the bad input, and the connection still answers
    after = client.request(0x4802, R1C1, 0x4803)
    assert after == before


@pytest.mark.parametrize("junk", [GOOD[:7], GOOD[:-1], b"Nf\x4e\x66\x00\x16", b"\x4e\x66\xff\xff\x48\x02"])
def test_the_decoder_resynchronises_on_the_next_frame(client: SimClient, junk: bytes) -> None:
    """A cut frame or a bogus header (declaring thousands of bytes) never swallows the next frame."""
    client.send_raw(junk + GOOD)
    assert client.read().command == 0x4803
    client.probe()


def test_a_frame_fed_byte_by_byte_is_answered(client: SimClient) -> None:
    for i in range(len(GOOD)):
        client.send_raw(GOOD[i : i + 1])
    assert client.read().command == 0x4803


def test_many_clients_at_once(sim: RunningSim) -> None:
    def work(n: int) -> None:
        with SimClient(sim.address) as c:
            for i in range(15):
                conveyor = n % 9 + 1
                c.send(0x4811, {**ids(n % 4 + 1, conveyor), "posNum": i % 3 + 1})
                got = c.request(0x4812, {**ids(n % 4 + 1, conveyor), "posNum": i % 3 + 1}, 0x4813)
                assert got["posNum"] == i % 3 + 1
                c.probe()

    with ThreadPoolExecutor(16) as pool:  # a client's failure is raised by result()
        for client in [pool.submit(work, n) for n in range(16)]:
            client.result(timeout=60)


def test_a_client_that_does_not_read_holds_up_nobody(sim: RunningSim) -> None:
    flood = SimClient(sim.address)
    flood.send_raw(GOOD * 3000)  # ~1 MB of replies the client does not read for now
    with SimClient(sim.address) as other:
        other.request(0x4802, R1C1, 0x4803)
    assert all(flood.read().command == 0x4803 for _ in range(3000))
    flood.probe()
    flood.close()


def test_a_client_vanishing_mid_reply_leaves_no_error(caplog: pytest.LogCaptureFixture) -> None:
    with (
        caplog.at_level("DEBUG", logger="proto_probe.sim"),
        faulty("split-replies", "slow-reply", reply_delay=0.05) as sim,
    ):
        for _ in range(3):
            c = SimClient(sim.address)
            c.send(0x4831, R1C1)  # delayed 0.05 s, then written byte by byte
            c.send(0x4802, R1C1)
            assert c.read().command == 0x4803
            c.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            c.close()  # a reset while the 0x4832 is pending or half written
        with SimClient(sim.address) as c:
            c.request(0x4802, R1C1, 0x4803)
    assert sim.faults == ("slow-reply", "split-replies")
    assert not [r for r in caplog.records if r.levelname in ("WARNING", "ERROR", "CRITICAL")]
    assert sum("open from" in r.getMessage() for r in caplog.records) == 4


# -- heartbeat and idle drop ----------------------------------------------------------------


def test_a_silent_connection_is_dropped() -> None:
    with running_sim(idle_timeout=0.3) as sim, SimClient(sim.address) as c:
        c.probe()
        took = c.wait_closed(10.0)
        assert took >= 0.25


def test_heartbeats_keep_the_connection() -> None:
    with running_sim(idle_timeout=0.4) as sim, SimClient(sim.address) as c:
        start = time.monotonic()
        while time.monotonic() - start < 1.2:  # three idle timeouts, kept alive every ~0.1 s
            c.probe()
            ready, _, _ = select.select([c.sock], [], [], 0.1)
            assert not ready, "the sim closed or sent something unasked"
        c.probe()


def test_leaving_running_sim_closes_the_connections() -> None:
    with running_sim() as sim:
        c = SimClient(sim.address)
        c.probe()
    assert c.wait_closed(5.0) < 5.0
    c.close()
    with pytest.raises(OSError):
        socket.create_connection((sim.host, sim.port), timeout=2).close()


def _hammer(address: tuple[str, int], started: threading.Event, read: bool) -> None:
    """Send requests back to back until the sim drops the connection (at most 50,000 bursts;
    a send blocked for 5 s ends it too: the test then finds the client still running)."""
    frame = encode(0x4802, json.dumps(R1C1).encode())
    with socket.create_connection(address, timeout=5.0) as sock:
        try:
            for i in range(50_000):
                sock.sendall(frame * 20)
                if read:
                    sock.recv(65536)
                if i == 10:
                    started.set()
        except OSError:  # reset or closed by the sim: what the test waits for
            pass
        finally:
            started.set()


@pytest.mark.parametrize("read", [False, True], ids=["not-reading", "reading"])
def test_leaving_running_sim_while_a_client_hammers_it_is_prompt(read: bool) -> None:
    # the client connects just before the block ends (an accept may be in flight) or well before
    for _ in range(4):
        started = threading.Event()
        with running_sim() as sim:
            client = threading.Thread(target=_hammer, args=((sim.host, sim.port), started, read))
            client.start()
            assert started.wait(10.0)
            left = time.monotonic()
        took = time.monotonic() - left
        assert took < 2.0, f"leaving running_sim took {took:.2f} s"
        assert not [t for t in threading.enumerate() if t.name.startswith("proto-probe-sim")]
        client.join(2.0)  # its connection was cut off, not left open
        assert not client.is_alive(), "the client's connection was left open"


def test_running_sim_on_a_busy_port_is_a_usage_error(sim: RunningSim) -> None:
    with pytest.raises(UsageError, match="cannot listen on"), running_sim(port=sim.port):
        pass


def test_running_sim_with_an_unknown_fault_is_a_usage_error() -> None:
    with pytest.raises(UsageError, match="unknown fault 'oops'"), running_sim(faults=["oops"]):
        pass


# -- every fault, observable on the wire ----------------------------------------------------


def faulty(*names: str, **options: Any) -> Any:
    return running_sim(faults=names, **options)


def test_fault_reply_wrong_type() -> None:
    with faulty("reply-wrong-type") as sim, SimClient(sim.address) as c:
        c.send(0x4807, R1C1)
        got = c.read(allow_invalid=True)
        assert got.command == 0x4808 and isinstance(got.payload["conveyor"]["encoderValue"], str)
        assert any(i.path == "conveyor.encoderValue" for i in got.issues)


def test_fault_reply_missing_field() -> None:
    with faulty("reply-missing-field") as sim, SimClient(sim.address) as c:
        c.send(0x4802, R1C1)
        got = c.read(allow_invalid=True)
        assert got.command == 0x4803 and "userCoord" not in got.payload["conveyor"]
        assert any("'userCoord' is a required property" in i.message for i in got.issues)


def test_fault_reply_wrong_command() -> None:
    with faulty("reply-wrong-command") as sim, SimClient(sim.address) as c:
        c.send(0x4805, R1C1)
        got = c.read(allow_invalid=True)
        assert got.command == 0x4803 and "detectSrc" in got.payload


def test_fault_no_reply() -> None:
    with faulty("no-reply") as sim, SimClient(sim.address) as c:
        c.assert_unanswered(0x4807, R1C1)
        c.request(0x4802, R1C1, 0x4803)


def test_fault_calc_early() -> None:
    with faulty("calc-early") as sim, SimClient(sim.address) as c:
        c.send(0x4811, {**R1C1, "posNum": 1})
        got = c.request(0x4810, R1C1, 0x3C02)
        assert got == {"result": True, "status": {"O": True, "X": False, "Y": False}}


def test_fault_set_not_persisted() -> None:
    with faulty("set-not-persisted") as sim, SimClient(sim.address) as c:
        c.send(0x483A, example(0x483A))
        got = c.request(0x483B, R1C1, 0x483C)
        assert got["pos"][:6] != example(0x483A)["pos"] and got["delayDetectTime"] != 0.5


def test_fault_copy_noop() -> None:
    with faulty("copy-noop") as sim, SimClient(sim.address) as c:
        c.send(0x4801, example(0x4801))
        c.send(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
        assert c.request(0x4802, ids(1, 2), 0x4803)["conveyor"]["userCoord"] != example(0x4801)["conveyor"]["userCoord"]


def test_fault_bad_reply_crc() -> None:
    with faulty("bad-reply-crc") as sim, SimClient(sim.address) as c:
        c.send(0x4831, R1C1)
        c.send(0x7266, {"time": 7})
        got = c.read(allow_invalid=True)
        assert (got.command, got.payload) == (0x7267, {"time": 7})
        assert len(c.errors) == 1 and isinstance(c.errors[0], CrcMismatch)
        assert c.errors[0].raw[4:6] == b"\x48\x32"
        c.request(0x4802, R1C1, 0x4803)  # other replies intact


def test_fault_wrong_conveyor_id() -> None:
    with faulty("wrong-conveyor-id") as sim, SimClient(sim.address) as c:
        assert c.request(0x4816, ids(1, 3), 0x4817)["conveyorID"] == 4
        assert c.request(0x4816, ids(1, 9), 0x4817)["conveyorID"] == 1


def test_fault_no_heartbeat() -> None:
    with faulty("no-heartbeat") as sim, SimClient(sim.address) as c:
        c.send(0x7266, {"time": 1})
        assert c.request(0x4802, R1C1, 0x4803)["robot"] == 1  # the next frame is not a 0x7267


def test_fault_deg_mismatch() -> None:
    with faulty("deg-mismatch") as sim, SimClient(sim.address) as c:
        got = c.request(0x480E, R1C1, 0x480F)
        assert got["userFrameDeg"][3:] != [math.degrees(v) for v in got["userFrame"][3:]]
        assert got["userFrameDeg"][:3] == got["userFrame"][:3]


@pytest.mark.parametrize("bad", ["garbage", "bad crc", "invalid json"])
def test_fault_close_on_malformed(bad: str) -> None:
    with faulty("close-on-malformed") as sim, SimClient(sim.address) as c:
        c.probe()
        c.send_raw(BAD_INPUT[bad] + GOOD)
        assert c.wait_closed(5.0) < 5.0


def test_fault_close_on_malformed_keeps_valid_but_invalid_requests() -> None:
    with faulty("close-on-malformed") as sim, SimClient(sim.address) as c:
        c.send_raw(BAD_INPUT["out of range"])  # a well-formed frame: ignored, not closed
        c.probe()


def test_fault_slow_reply() -> None:
    with faulty("slow-reply", reply_delay=0.4) as sim, SimClient(sim.address) as c:
        start = time.monotonic()
        c.send(0x4831, R1C1)
        c.send(0x4802, R1C1)
        assert c.read().command == 0x4803  # overtakes the slow one
        assert c.read().command == 0x4832
        assert time.monotonic() - start >= 0.4


def test_fault_split_replies() -> None:
    with faulty("split-replies") as sim, SimClient(sim.address) as c:
        got = c.request(0x4802, R1C1, 0x4803)
        assert got["robot"] == 1
        assert len(c.chunks) >= 2, "one reply arrived in several segments"
        c.probe()


def test_fault_coalesce_replies() -> None:
    with faulty("coalesce-replies") as sim, SimClient(sim.address) as c:
        c.send_raw(GOOD + encode(0x4807, json.dumps(R1C1).encode()) + encode(0x7266, b'{"time":3}'))
        assert [c.read().command for _ in range(3)] == [0x4803, 0x4808, 0x7267]
        assert len(c.chunks) == 1, "three replies written together"


def test_fault_wrong_robot_heartbeat_wrong_time_clear_noop() -> None:
    with faulty("wrong-robot", "heartbeat-wrong-time", "clear-noop") as sim, SimClient(sim.address) as c:
        assert c.request(0x4805, ids(4, 1), 0x4806)["robot"] == 1
        assert c.request(0x7266, {"time": 5}, 0x7267) == {"time": 1005}
        c.send(0x4801, example(0x4801))
        c.send(0x4836, R1C1)
        assert c.request(0x4802, R1C1, 0x4803)["conveyor"]["userCoord"] == example(0x4801)["conveyor"]["userCoord"]


def test_every_fault_has_a_test_here() -> None:
    source = Path(__file__).read_text(encoding="utf-8")
    for fault in FAULTS:
        assert f'"{fault.name}"' in source, fault.name


# -- the command line -----------------------------------------------------------------------


def test_list_faults(cli: CliRunner) -> None:
    proc = cli("sim", "--list-faults")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split()[0] for line in lines] == [f.name for f in FAULTS]
    assert lines[0].split()[1] == "0x4808" and "(any)" in lines[11]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--fault", "bogus"), "unknown fault 'bogus': known faults are reply-wrong-type, "),
        (("--idle-timeout", "-1"), "--idle-timeout must be >= 0"),
        (("--port", "70000"), "--port must be 0-65535"),
        (("--poses", "/nonexistent/poses.yaml"), "cannot read poses file"),
        (("--profile", "rtl-99.99"), "unknown profile"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(cli: CliRunner, args: tuple[str, ...], needle: str) -> None:
    proc = cli("sim", *args)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and needle in proc.stderr and "Traceback" not in proc.stderr


def test_busy_port_is_a_usage_error(cli: CliRunner, sim: RunningSim) -> None:
    proc = cli("sim", "--port", str(sim.port))
    assert proc.returncode == 2 and "cannot listen on 127.0.0.1:" in proc.stderr and proc.stderr.count("\n") == 1


def test_bad_poses_file_is_a_usage_error(cli: CliRunner, tmp_path: Path) -> None:
    bad = tmp_path / "poses.yaml"
    bad.write_text("poses: [[1, 2, 3]]\n")
    proc = cli("sim", "--poses", str(bad))
    assert proc.returncode == 2 and "pose 1" in proc.stderr and proc.stderr.count("\n") == 1


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sim_process_serves_and_exits_0_on_signal(sig: signal.Signals) -> None:
    poses = Path(__file__).resolve().parents[2] / "conformance" / "rtl-22.07" / "sim-poses.yaml"
    proc, address = start_sim("--verbose", "--poses", str(poses), "--fault", "no-reply")
    try:
        with SimClient(address) as c:
            c.assert_unanswered(0x4807, R1C1)
            for n in (1, 2, 3):
                c.send(0x4811, {**R1C1, "posNum": n})
            assert c.request(0x4810, R1C1, 0x3C02)["result"] is True
            c.send_raw(b"junk")
            c.probe()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "recv 0x4811" in err and "send 0x3C02" in err and "ignored no sync" in err
    assert "Traceback" not in err
