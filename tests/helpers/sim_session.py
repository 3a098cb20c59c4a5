"""A scripted session against a real sim over a real socket, recorded client-side as records.

`RecordingClient` sends frames on 127.0.0.1 and decodes what comes back with the project's
`FrameDecoder`; every frame, decode error and connection event becomes a `Record` stamped with
the time it was sent or received, as a recording proxy would write it.  `commissioning()` is a
full session touching every workflow the rules check; run against a clean sim it must yield no
finding, and against each fault exactly that fault's rule.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable
from typing import Any

from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import DecodeError, Frame, FrameDecoder, encode

PROFILE = load_profile()
#: how long the client waits for a reply that the profile documents (the check runs with a
#: reply timeout below it, so a missing reply is decided inside the recording)
REPLY_WAIT = 1.2
CHECK_TIMEOUT = 1.0


class RecordingClient:
    """One client connection whose traffic is appended to a shared list of records."""

    def __init__(self, address: tuple[str, int], records: list[Record], conn: int) -> None:
        self.records = records
        self.conn = conn
        self.sock = socket.create_connection(address, timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.decoder = FrameDecoder(PROFILE.max_payload, check_payload=True)
        self.sent_decoder = FrameDecoder(PROFILE.max_payload, check_payload=True)
        self.closed_by_peer = False
        self._add(None, ConnEvent("open", "127.0.0.1"))

    def _add(self, direction: Direction | None, item: Frame | DecodeError | ConnEvent) -> Record:
        record = Record(len(self.records), time.time(), self.conn, direction, item)
        self.records.append(record)
        return record

    def send_bytes(self, data: bytes) -> None:
        self.sock.sendall(data)
        for item in self.sent_decoder.feed(data):
            self._add(Direction.C2S, item)

    def send(self, command: int, payload: Any = None) -> None:
        body = b"" if payload is None else json.dumps(payload, separators=(",", ":")).encode()
        self.send_bytes(encode(command, body))

    def receive(self, frames: int = 1, wait: float = REPLY_WAIT) -> list[Frame | DecodeError]:
        """Read until ``frames`` frames or errors arrived, the peer closed, or ``wait`` passed."""
        got: list[Frame | DecodeError] = []
        deadline = time.monotonic() + wait
        while len(got) < frames and not self.closed_by_peer:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                break
            except ConnectionResetError:
                data = b""
            if not data:
                self._peer_closed()
                break
            for item in self.decoder.feed(data):
                got.append(item)
                self._add(Direction.S2C, item)
        return got

    def _peer_closed(self) -> None:
        self.closed_by_peer = True
        for item in self.decoder.close():
            self._add(Direction.S2C, item)
        self._add(Direction.S2C, ConnEvent("half_close", "FIN"))

    def ask(self, command: int, payload: Any = None) -> list[Frame | DecodeError]:
        """A request and, when the profile documents a reply, the reply (or nothing after REPLY_WAIT)."""
        self.send(command, payload)
        spec = PROFILE.messages.get(command)
        if spec is not None and spec.replies_for(payload):
            return self.receive(1)
        return []

    def close(self) -> None:
        """The client ends its side, drains what the controller still sends, then closes."""
        if not self.closed_by_peer:
            for item in self.sent_decoder.close():
                self._add(Direction.C2S, item)
            try:
                self.sock.shutdown(socket.SHUT_WR)
                self._add(Direction.C2S, ConnEvent("half_close", "FIN"))
                while not self.closed_by_peer:
                    if not self.receive(1 << 30, wait=2.0):
                        break
            except OSError:
                pass
        self.sock.close()
        self._add(None, ConnEvent("close", ""))


def ident(robot: int = 1, conveyor: int = 1, **more: Any) -> dict[str, Any]:
    return {"robot": robot, "conveyorID": conveyor, **more}


CONVEYOR_1 = {
    "compensation": {"encoderVal": 66, "time": 10.0},
    "conveyor": {
        "encoderDirection": 1,
        "encoderResolution": 44.33,
        "maxEncoderVal": 2147483647.0,
        "minEncoderVal": -2147483648.0,
        "posRecordMode": 0,
        "speed": 9.0,
        "userCoord": 4,
    },
    "conveyorID": 1,
    "robot": 1,
    "track": {"height": 1, "track_on_run_mode_with_target_overrun": 1},
}
CONVEYOR_2 = {
    **CONVEYOR_1,
    "conveyorID": 2,
    "compensation": {"encoderVal": 12, "time": 3.5},
    "track": {"height": 0, "track_on_run_mode_with_target_overrun": 0},
}
IDENT_1: dict[str, Any] = {
    "conveyorID": 1,
    "robot": 1,
    "detectSrc": {
        "type": 1,
        "globalVar": "GB018",
        "DI_capturePos": 9,
        "visionID": 3,
        "vision_io_filter_type": 0,
        "vision_latch_encoder_value_type": 1,
    },
    "identification": {"communication": 1, "sensorTrg": 1, "type": 1},
}
IDENT_2 = {**IDENT_1, "conveyorID": 2, "detectSrc": {**IDENT_1["detectSrc"], "type": 2, "globalVar": "GB001"}}
RANGE_1 = {
    "robot": 1,
    "conveyorID": 1,
    "position": {
        "trackStartXPoint": 460.0,
        "trackRangeXMax": 673.357,
        "trackRangeYMin": -18.08,
        "trackRangeYMax": 52.92,
        "trackRangeZMin": 624.779,
        "trackRangeZMax": 653.67,
        "receLatestPos": 504.164,
    },
}
WAIT_1 = {
    "conveyorID": 1,
    "robot": 1,
    "delayDetectTime": 0.5,
    "isWait": False,
    "pos": [679.543, -229.902, -25.272, 3.1415926, 0.0, 0.436454478601],
}
SENSOR_1 = {"conveyorID": 1, "robot": 1, "sensorPos": {"X": 300.0, "Y": 500.0, "Z": 0.0, "A": 2.0, "B": 3.0, "C": 1.0}}


def commissioning(c: RecordingClient, *, malformed: bool = False) -> None:
    """Every workflow the rules check, as an HMI commissioning two conveyors would run it."""
    c.ask(0x7266, {"time": int(time.time() * 1000)})
    # conveyor parameters, workpiece identification (sensor), live values
    c.ask(0x4801, CONVEYOR_1)
    c.ask(0x4802, ident())
    c.ask(0x4804, IDENT_1)
    c.ask(0x4805, ident())
    c.ask(0x4807, ident())
    # user frame: cancel, 3 points, calculate, read back; then an attempt with 1 point only
    c.ask(0x4815, ident())
    for pos in (1, 2, 3):
        c.ask(0x4811, ident(posNum=pos))
    c.ask(0x4810, ident())
    c.ask(0x4812, ident(posNum=2))
    c.ask(0x480E, ident())
    c.ask(0x4815, ident())
    c.ask(0x4811, ident(posNum=1))
    c.ask(0x4810, ident())
    c.ask(0x4814, ident(posNum=1))
    # sensor position calibration
    c.ask(0x4818, ident())
    c.ask(0x481A, ident())
    c.ask(0x481A, ident())
    c.ask(0x481E, ident())
    c.ask(0x481C, ident())
    c.ask(0x4822, ident())
    c.ask(0x4816, ident())
    c.ask(0x4823, SENSOR_1)
    c.ask(0x4816, ident())
    # tracking range: read, teach all 7 limits, read (unchanged), write, read, move
    c.ask(0x4831, ident())
    for kind in range(1, 8):
        c.ask(0x4833, ident(type=kind))
    c.ask(0x4831, ident())
    c.ask(0x4830, RANGE_1)
    c.ask(0x4831, ident())
    c.ask(0x4837, ident(type=2))
    # wait point
    c.ask(0x483A, WAIT_1)
    c.ask(0x483B, ident())
    c.ask(0x483D, ident())
    c.ask(0x483B, ident())
    c.ask(0x483F, ident())
    c.ask(0x7266, {"time": int(time.time() * 1000)})
    # conveyor 2: cleared and read back (the defaults a later clear must restore), its own
    # values, then a copy of conveyor 1, then a clear
    c.ask(0x4836, ident(1, 2))
    for inquiry in (0x4802, 0x4805, 0x4816, 0x4831, 0x483B):
        c.ask(inquiry, ident(1, 2))
    c.ask(0x4801, CONVEYOR_2)
    c.ask(0x4804, IDENT_2)
    c.ask(0x4802, ident(1, 2))
    c.ask(0x4805, ident(1, 2))
    c.ask(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    for inquiry in (0x4802, 0x4805, 0x4816, 0x4831, 0x483B):
        c.ask(inquiry, ident(1, 2))
    c.ask(0x4836, ident(1, 2))
    for inquiry in (0x4802, 0x4805, 0x4816, 0x4831, 0x483B):
        c.ask(inquiry, ident(1, 2))
    # sensor calibration clear (both reply types) and cancel
    c.ask(0x4820, ident(type=1))
    c.ask(0x4820, ident(type=0))
    c.ask(0x4821, ident())
    if malformed:  # a payload that is not JSON: the sim ignores it, or closes (close-on-malformed)
        c.send_bytes(encode(0x4802, b'{"robot":1,"conveyorID":'))
        c.receive(1, wait=0.3)
        if not c.closed_by_peer:
            c.ask(0x7266, {"time": int(time.time() * 1000)})


def run_session(
    address: tuple[str, int], script: Callable[[RecordingClient], None] = commissioning, connections: int = 1
) -> list[Record]:
    """The records of ``script`` run on ``connections`` connections in turn (one controller)."""
    records: list[Record] = []
    for conn in range(1, connections + 1):
        client = RecordingClient(address, records, conn)
        try:
            script(client)
        finally:
            client.close()
    return records


#: the client's deliberately malformed frame at the end of the session (close-on-malformed)
CLIENT_MALFORMED = ("FRAME-JSON", "0x4802")

#: fault -> the (rule, command) findings checking its session must give (ARCHITECTURE.md)
EXPECTED: dict[str, set[tuple[str, str | None]]] = {
    "reply-wrong-type": {("REPLY-SCHEMA", "0x4808")},
    "reply-missing-field": {("REPLY-SCHEMA", "0x4803")},
    "reply-wrong-command": {("PAIR-REPLY", "0x4805")},
    "no-reply": {("PAIR-REPLY", "0x4807")},
    "calc-early": {("WF-CALC-3POINTS", "0x4810")},
    "set-not-persisted": {("STATE-SET-INQUIRE", "0x483A")},
    "copy-noop": {("STATE-COPY", "0x4835")},
    "bad-reply-crc": {("FRAME-CRC", "0x4832"), ("PAIR-REPLY", "0x4831")},
    "wrong-conveyor-id": {("PAIR-ECHO", "0x4817")},
    "no-heartbeat": {("HEARTBEAT-ECHO", "0x7266")},
    "deg-mismatch": {("STATE-DEG-RAD", "0x480F")},
    "close-on-malformed": {CLIENT_MALFORMED, ("CONN-CLOSED-ON-MALFORMED", "0x4802")},
    "slow-reply": {("PAIR-REPLY", "0x4831")},
    "split-replies": set(),
    "coalesce-replies": set(),
    "wrong-robot": {("PAIR-ECHO", "0x4806")},
    "heartbeat-wrong-time": {("HEARTBEAT-ECHO", "0x7266")},
    "clear-noop": {("STATE-CLEAR", "0x4836")},
}
#: faults whose session includes the client's malformed frame (to provoke the defect)
MALFORMED = {"close-on-malformed"}
