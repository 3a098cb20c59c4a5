"""Every rule, table-driven: a trace that breaks it yields EXACTLY the expected (rule, command)
findings; the same trace done right yields none.  Plus what "not checked" means, state across
connections, and a crashing rule."""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import ClassVar

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proto_probe.check.engine import CRASH_RULE, RuleEngine, RuleSpec, rule_kind
from proto_probe.check.findings import Finding
from proto_probe.check.registry import Rule
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.messages import Message
from proto_probe.trace.records import ConnKind, Direction, Record
from proto_probe.wire.frame import encode
from tests.helpers.traces import (
    C2S,
    S2C,
    Trace,
    conveyor_reply,
    found,
    ident,
    payload,
    position_reply,
    sensor_reply,
    waitpoint_reply,
)

Expected = set[tuple[str, str | None]]
Builder = Callable[[bool], Trace]  # broken? -> trace


def corrupt(frame: bytes) -> bytes:
    out = bytearray(frame)
    out[-1] ^= 0xFF
    return bytes(out)


# -- frame level ------------------------------------------------------------------------------
def frame_sync(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    data = encode(0x4808, b'{"conveyor":{"encoderValue":1.0,"speed":0.0},"conveyorID":1,"robot":1}')
    tr.raw((b"\x00\x01garbage" if broken else b"") + data, S2C)
    return tr


def frame_length(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    tr.request(0x4802, ident())
    reply = encode(0x4803, json.dumps(payload(0x4803, conveyorID=1)).encode())
    tr.raw(reply[:8] if broken else reply, S2C)  # the controller stopped mid-frame, then closed
    tr.half_close(1, S2C)
    tr.close()
    return tr


def frame_crc(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4831, ident())
    good = encode(0x4832, b'{"x":1}')
    if broken:
        tr.raw(corrupt(good), S2C)
    else:
        tr.reply(0x4832)
    return tr


def frame_json(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4802, ident())
    tr.reply(0x4803, '{"robot":1,' if broken else None)
    return tr


def frame_json_client(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4807, '{"robot":1 "conveyorID":1}' if broken else None)
    if not broken:
        tr.reply(0x4808)
    return tr


def closed_on_malformed(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    tr.raw(corrupt(encode(0x4802, b'{"robot":1,"conveyorID":1}')), C2S)
    if broken:
        tr.half_close(1, S2C, dt=0.002)
        tr.close()
    else:
        tr.wait(2)
        tr.request(0x4807, ident())
        tr.reply(0x4808)
        tr.half_close(1, C2S)
        tr.close()
    return tr


# -- schemas ----------------------------------------------------------------------------------
def request_schema(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4802, {"robot": 1, "conveyorID": 0} if broken else ident())
    if not broken:
        tr.reply(0x4803)
    tr.wait(3)
    tr.request(0x7266, {"time": 1})
    tr.reply(0x7267, {"time": 1})
    return tr


def request_partial(broken: bool) -> Trace:
    """The vendor HMI's tracking-range save of one release: receLatestPos left out."""
    tr = Trace()
    body = payload(0x4830)
    if broken:
        del body["position"]["receLatestPos"]
    for _ in range(2):  # one finding per command word and set of fields
        tr.request(0x4830, body)
    return tr


def request_undocumented(broken: bool) -> Trace:
    tr = Trace()
    body = payload(0x4801)
    if broken:
        body["conveyor"]["checkSpeed"] = 0  # the vendor HMI's field of another release
    tr.request(0x4801, body)
    return tr


def request_unknown(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x9999 if broken else 0x4807, ident())
    if not broken:
        tr.reply(0x4808)
    return tr


def reply_schema(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4807, ident())
    body = payload(0x4808)
    if broken:
        body["conveyor"]["encoderValue"] = "72361"
    tr.reply(0x4808, body)
    return tr


def reply_extra(broken: bool) -> Trace:
    tr = Trace()
    for _ in range(3):
        tr.request(0x4807, ident())
        body = payload(0x4808)
        if broken:
            body["conveyor"]["acceleration"] = 0.5
        tr.reply(0x4808, body)
    return tr


# -- pairing ----------------------------------------------------------------------------------
def pair_wrong(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4805, ident())
    tr.reply(0x4803 if broken else 0x4806)
    return tr


def pair_missing(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4807, ident())
    if not broken:
        tr.reply(0x4808)
    tr.wait(2.5)
    tr.request(0x7266, {"time": 7})
    tr.reply(0x7267, {"time": 7})
    return tr


def pair_echo(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4816, ident(1, 3))
    tr.reply(0x4817, payload(0x4817, conveyorID=2 if broken else 3))
    tr.request(0x4812, ident(posNum=2))
    tr.reply(0x4813, payload(0x4813, posNum=2))
    return tr


def pair_unsolicited(broken: bool) -> Trace:
    tr = Trace()
    if not broken:
        tr.request(0x4807, ident())
    tr.reply(0x4808)
    tr.reply(0x2B03, {"code": 12})
    return tr


def heartbeat_echo(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x7266, {"time": 1765600000000})
    tr.reply(0x7267, {"time": 1765600000001 if broken else 1765600000000})
    return tr


def heartbeat_missing(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x7266, {"time": 1765600000000})
    if not broken:
        tr.reply(0x7267, {"time": 1765600000000})
    tr.wait(3)
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    return tr


# -- workflows --------------------------------------------------------------------------------
def calc_points(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4815, ident())
    for pos in (1, 2) if broken else (2, 1, 3):
        tr.request(0x4811, ident(posNum=pos))
    tr.request(0x4810, ident())
    tr.reply(0x3C02, {"result": True})
    return tr


def calc_status(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4811, ident(posNum=1))
    tr.request(0x4814, ident(posNum=2))
    tr.reply(0x4813, payload(0x4813, posNum=2))
    tr.request(0x4810, ident())
    tr.reply(0x3C02, {"result": False, "status": {"O": True, "X": broken, "Y": False}})
    return tr


def move_after_inquire(broken: bool) -> Trace:
    tr = Trace()
    tr.open()
    if not broken:
        tr.request(0x4831, ident())
        tr.reply(0x4832)
    tr.request(0x4837, ident(type=3))
    return tr


STORED_RANGE = payload(0x4830)


def position_persist_unwritten(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4830, STORED_RANGE)
    tr.request(0x4831, ident())
    tr.reply(0x4832, position_reply(STORED_RANGE))
    tr.request(0x4833, ident(type=1))
    tr.reply(0x4834, ident(type=1, value=555.5))
    poses = copy.deepcopy(payload(0x4832)["position"]["posToMove"])
    if broken:
        poses[0][0] = 555.5  # shown before any 0x4830
    tr.request(0x4831, ident())
    tr.reply(0x4832, position_reply(STORED_RANGE, poses))
    return tr


def position_persist_written(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x4833, ident(type=4))
    tr.reply(0x4834, ident(type=4, value=77.25))
    tr.request(0x4830, STORED_RANGE)
    poses = copy.deepcopy(payload(0x4832)["position"]["posToMove"])
    if not broken:
        poses[3][1] = 77.25
    tr.request(0x4831, ident())
    tr.reply(0x4832, position_reply(STORED_RANGE, poses))
    return tr


def sensor_ident(broken: bool) -> Trace:
    tr = Trace()
    ident_params = payload(0x4804)
    ident_params["identification"]["type"] = 0 if broken else 1
    tr.request(0x4804, ident_params)
    tr.request(0x481A, ident())
    tr.reply(0x4819)
    return tr


# -- state ------------------------------------------------------------------------------------
WAIT = payload(0x483A)


def set_inquire(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x483A, WAIT)
    tr.request(0x483B, ident())
    stored = copy.deepcopy(WAIT)
    if broken:
        stored["pos"][1] = -209.902
        stored["isWait"] = True
    tr.reply(0x483C, waitpoint_reply(stored))
    return tr


def set_inquire_conveyor(broken: bool) -> Trace:
    stored = payload(0x4801)
    tr = Trace()
    tr.request(0x4801, stored)
    tr.request(0x4802, ident())
    got = conveyor_reply(stored, encoder=123456.0)
    got["conveyor"]["speed"] = 4.5  # live: masked
    if broken:
        got["conveyor"]["userCoord"] = 2
    tr.reply(0x4803, got)
    return tr


def set_inquire_sensor(broken: bool) -> Trace:
    stored = payload(0x4823)
    tr = Trace()
    tr.request(0x4823, stored)
    tr.request(0x4816, ident())
    got = sensor_reply(stored)
    if broken:
        got["sensorPos"]["X"] += 1.0
        got["sensorPosDeg"]["X"] += 1.0
    tr.reply(0x4817, got)
    return tr


def partial_set(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x483A, {**ident(), "delayDetectTime": 2.5})  # pos and isWait left out
    tr.request(0x483B, ident())
    stored = copy.deepcopy(WAIT)
    stored["delayDetectTime"] = 2.0 if broken else 2.5
    tr.reply(0x483C, waitpoint_reply(stored))
    return tr


def copy_params(broken: bool) -> Trace:
    tr = Trace()
    src = payload(0x4804, conveyorID=1)
    dst = payload(0x4804, conveyorID=2)
    dst["detectSrc"]["type"] = 2
    tr.request(0x4804, src)
    tr.request(0x4804, dst)
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    tr.request(0x4805, ident(1, 2))
    tr.reply(0x4806, dst if broken else {**src, "conveyorID": 2})
    return tr


WAIT_DEFAULTS = {**ident(), "delayDetectTime": 0.0, "isWait": False, "pos": [0.0] * 6}


def learn_defaults(tr: Trace, conveyor: int = 3) -> None:
    """A clear and its inquiry on another conveyor: the capture shows the wait point's defaults."""
    tr.request(0x4836, ident(1, conveyor))
    tr.request(0x483B, ident(1, conveyor))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": conveyor}))


def clear_params(broken: bool) -> Trace:
    tr = Trace()
    learn_defaults(tr)
    stored = payload(0x483A)
    tr.request(0x483A, stored)
    tr.request(0x4836, ident())
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(stored if broken else WAIT_DEFAULTS))
    return tr


def clear_defaults(broken: bool) -> Trace:
    tr = Trace()
    defaults = {**ident(), "delayDetectTime": 0.0, "isWait": False, "pos": [0.0] * 6}
    tr.request(0x483A, WAIT)
    tr.request(0x4836, ident())
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(defaults))
    tr.request(0x483B, ident(1, 2))  # conveyor 2, observed
    tr.reply(0x483C, waitpoint_reply({**WAIT, "conveyorID": 2}))
    tr.request(0x4836, ident(1, 2))
    tr.request(0x483B, ident(1, 2))
    other = {**defaults, "conveyorID": 2, "delayDetectTime": 1.0 if broken else 0.0}
    tr.reply(0x483C, waitpoint_reply(other))
    return tr


def deg_rad(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x480E, ident())
    body = payload(0x480F)
    if broken:
        body["userFrameDeg"][4] = 90.0
    tr.reply(0x480F, body)
    tr.request(0x483B, ident())
    tr.reply(0x483C)  # the spec's own example: consistent twins (7th entry skipped)
    tr.request(0x481C, ident())
    tr.reply(0x481D)
    return tr


def deg_rad_wraps(broken: bool) -> Trace:
    tr = Trace()
    tr.request(0x481C, ident())
    body = payload(0x481D)
    body["grabGesture"]["A"] = math.pi
    body["grabGestureDeg"]["A"] = -180.0 if not broken else 179.0  # -180 and 180 are the same angle
    tr.reply(0x481D, body)
    return tr


#: name -> (trace builder, findings when broken, findings when done right)
CASES: dict[str, tuple[Builder, Expected, Expected]] = {
    "FRAME-SYNC": (frame_sync, {("FRAME-SYNC", None)}, set()),
    "FRAME-LENGTH": (frame_length, {("FRAME-LENGTH", "0x4803"), ("PAIR-REPLY", "0x4802")}, set()),
    "FRAME-CRC": (frame_crc, {("FRAME-CRC", "0x4832"), ("PAIR-REPLY", "0x4831")}, set()),
    "FRAME-JSON": (frame_json, {("FRAME-JSON", "0x4803")}, set()),
    "FRAME-JSON client": (frame_json_client, {("FRAME-JSON", "0x4807")}, set()),
    # the client's malformed frame is in both traces: only the controller's reaction differs
    "CONN-CLOSED-ON-MALFORMED": (
        closed_on_malformed,
        {("FRAME-CRC", "0x4802"), ("CONN-CLOSED-ON-MALFORMED", "0x4802")},
        {("FRAME-CRC", "0x4802")},
    ),
    "REQUEST-SCHEMA": (request_schema, {("REQUEST-SCHEMA", "0x4802")}, set()),
    "REQUEST-UNKNOWN": (request_unknown, {("REQUEST-UNKNOWN", "0x9999")}, set()),
    "REQUEST-PARTIAL": (request_partial, {("REQUEST-PARTIAL", "0x4830")}, set()),
    "REQUEST-UNDOCUMENTED-FIELD": (request_undocumented, {("REQUEST-UNDOCUMENTED-FIELD", "0x4801")}, set()),
    "REPLY-SCHEMA": (reply_schema, {("REPLY-SCHEMA", "0x4808")}, set()),
    "REPLY-EXTRA-FIELD": (reply_extra, {("REPLY-EXTRA-FIELD", "0x4808")}, set()),
    "PAIR-REPLY wrong": (pair_wrong, {("PAIR-REPLY", "0x4805")}, set()),
    "PAIR-REPLY missing": (pair_missing, {("PAIR-REPLY", "0x4807")}, set()),
    "PAIR-ECHO": (pair_echo, {("PAIR-ECHO", "0x4817")}, set()),
    "PAIR-UNSOLICITED": (pair_unsolicited, {("PAIR-UNSOLICITED", "0x4808")}, set()),
    "HEARTBEAT-ECHO time": (heartbeat_echo, {("HEARTBEAT-ECHO", "0x7266")}, set()),
    "HEARTBEAT-ECHO missing": (heartbeat_missing, {("HEARTBEAT-ECHO", "0x7266")}, set()),
    "WF-CALC-3POINTS": (calc_points, {("WF-CALC-3POINTS", "0x4810")}, set()),
    "WF-CALC-3POINTS status": (calc_status, {("WF-CALC-3POINTS", "0x4810")}, set()),
    "WF-MOVE-AFTER-INQUIRE": (move_after_inquire, {("WF-MOVE-AFTER-INQUIRE", "0x4837")}, set()),
    "WF-POSITION-PERSIST unwritten": (position_persist_unwritten, {("WF-POSITION-PERSIST", "0x4833")}, set()),
    "WF-POSITION-PERSIST written": (position_persist_written, {("WF-POSITION-PERSIST", "0x4833")}, set()),
    "WF-SENSOR-IDENT": (sensor_ident, {("WF-SENSOR-IDENT", "0x481A")}, set()),
    "STATE-SET-INQUIRE": (set_inquire, {("STATE-SET-INQUIRE", "0x483A")}, set()),
    "STATE-SET-INQUIRE conveyor": (set_inquire_conveyor, {("STATE-SET-INQUIRE", "0x4801")}, set()),
    "STATE-SET-INQUIRE sensor": (set_inquire_sensor, {("STATE-SET-INQUIRE", "0x4823")}, set()),
    "STATE-PARTIAL-SET": (
        partial_set,
        {("STATE-PARTIAL-SET", "0x483A"), ("REQUEST-PARTIAL", "0x483A")},
        {("REQUEST-PARTIAL", "0x483A")},
    ),
    "STATE-COPY": (copy_params, {("STATE-COPY", "0x4835")}, set()),
    "STATE-CLEAR": (clear_params, {("STATE-CLEAR", "0x4836")}, set()),
    "STATE-CLEAR defaults": (clear_defaults, {("STATE-CLEAR", "0x4836")}, set()),
    "STATE-DEG-RAD": (deg_rad, {("STATE-DEG-RAD", "0x480F")}, set()),
    "STATE-DEG-RAD wraps": (deg_rad_wraps, {("STATE-DEG-RAD", "0x481D")}, set()),
}


@pytest.mark.parametrize("name", list(CASES))
def test_broken_trace_fires_exactly_the_rule(name: str) -> None:
    build, expected, _ = CASES[name]
    findings = build(True).check()
    assert found(findings) == expected, [str(f) for f in findings]
    for f in findings:
        assert f.frames, f
        assert f.recording == "trace"
        assert f.severity == {r.id: r.severity for r in RuleEngine(load_profile()).rules}[f.rule]


@pytest.mark.parametrize("name", list(CASES))
def test_same_trace_done_right_is_clean(name: str) -> None:
    build, _, clean = CASES[name]
    findings, engine = build(False).run()
    assert found(findings) == clean, [str(f) for f in findings]
    rule = name.split()[0]
    assert engine.coverage.rules[rule]["checked"] >= 1, engine.coverage.rules[rule]


def test_every_profile_rule_has_a_breaking_case() -> None:
    ids = {r.id for r in RuleEngine(load_profile()).rules}
    covered = {rule for _, expected, _ in CASES.values() for rule, _ in expected}
    assert ids <= covered, ids - covered


def test_messages_say_expected_and_actual_and_whose_fault() -> None:
    by_rule = {f.rule: f for f in request_schema(True).check()}
    assert by_rule["REQUEST-SCHEMA"].message.startswith("client sent 0x4802")
    assert "conveyorID: 0 is less than the minimum of 1" in by_rule["REQUEST-SCHEMA"].message
    (f,) = reply_schema(True).check()
    assert f.message.endswith("conveyor.encoderValue: '72361' is not of type 'integer'")
    (f,) = set_inquire(True).check()
    assert "pos[1]: expected -229.902, got -209.902" in f.message and "isWait: expected false, got true" in f.message
    (f,) = pair_wrong(True).check()
    assert f.message == "0x4805 answered by 0x4803, expected 0x4806"
    (f,) = [x for x in frame_json_client(True).check()]
    assert f.message.startswith("client sent a 0x4807 frame")
    (f,) = heartbeat_missing(True).check()
    assert "no 0x7267 reply to 0x7266 within 2 s" in f.message


# -- not checked: captures that start mid-session ----------------------------------------------
def not_checked(engine: RuleEngine, rule: str) -> int:
    return engine.coverage.rules[rule]["not_checked"]


def test_calc_true_without_any_history_is_not_checked() -> None:
    tr = Trace()
    tr.request(0x4811, ident(posNum=1))
    tr.request(0x4811, ident(posNum=2))
    tr.request(0x4810, ident())
    tr.reply(0x3C02, {"result": True})  # point 3 may have been recorded before the capture
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "WF-CALC-3POINTS") == 1
    assert engine.coverage.rules["WF-CALC-3POINTS"]["checked"] == 0


def test_inquiry_without_a_set_is_not_checked() -> None:
    tr = Trace()
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply({**WAIT, "isWait": True}))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-SET-INQUIRE") == 1


def test_move_on_a_connection_whose_opening_is_not_captured_is_not_checked() -> None:
    tr = Trace()
    tr.records.clear()
    tr._opened.add(1)  # a pcap starting mid-connection: no open event
    tr.request(0x4837, ident(type=3))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "WF-MOVE-AFTER-INQUIRE") == 1


def test_garbage_at_the_start_of_a_stream_joined_mid_way_is_not_checked() -> None:
    tr = Trace()
    tr._opened.add(1)
    tr.raw(encode(0x4802, b'{"robot":1,"conveyorID":1}')[7:], C2S)  # the tail of a frame
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "FRAME-SYNC") == 1


def test_truncated_by_the_end_of_the_capture_is_not_checked() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.raw(encode(0x4808, b'{"robot":1}')[:9], S2C)
    findings, engine = tr.run()
    assert found(findings) == set()
    assert not_checked(engine, "FRAME-LENGTH") == 1
    assert not_checked(engine, "PAIR-REPLY") == 1


def test_request_pending_when_the_capture_ends_is_not_checked() -> None:
    tr = Trace()
    tr.request(0x4807, ident())
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "PAIR-REPLY") == 1
    findings, engine = tr.run(now=tr.t + 5)  # a live session ending later: the timeout is known
    assert found(findings) == {("PAIR-REPLY", "0x4807")}


def test_gap_in_client_stream_forgets_state() -> None:
    tr = Trace()
    tr.open()
    tr.request(0x483A, WAIT)
    tr.gap(1, C2S)  # another 0x483A may be in the lost bytes
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply({**WAIT, "isWait": True}))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-SET-INQUIRE") == 1


def test_stale_reply_after_client_gap_is_not_unsolicited() -> None:
    tr = Trace()
    tr.open()
    tr.gap(1, C2S)
    tr.reply(0x4808)
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "PAIR-UNSOLICITED") == 1


# -- state across connections ------------------------------------------------------------------
def test_state_follows_the_capture_across_connections() -> None:
    tr = Trace()
    tr.request(0x483A, WAIT, conn=1)
    tr.close(1)
    tr.request(0x483B, ident(), conn=2)
    tr.reply(0x483C, waitpoint_reply({**WAIT, "delayDetectTime": 9.0}), conn=2)
    assert found(tr.check()) == {("STATE-SET-INQUIRE", "0x483A")}

    tr = Trace()
    tr.request(0x4815, ident(), conn=1)
    tr.request(0x4811, ident(posNum=1), conn=1)
    tr.request(0x4811, ident(posNum=2), conn=2)
    tr.request(0x4810, ident(), conn=3)
    tr.reply(0x3C02, {"result": True}, conn=3)
    assert found(tr.check()) == {("WF-CALC-3POINTS", "0x4810")}

    tr = Trace()
    tr.open(1)
    tr.open(2)
    tr.request(0x4831, ident(), conn=1)
    tr.reply(0x4832, conn=1)
    tr.request(0x4837, ident(type=1), conn=2)
    assert tr.check() == []


def test_state_is_per_robot_and_conveyor() -> None:
    tr = Trace()
    tr.request(0x483A, WAIT)
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT, "conveyorID": 2, "isWait": True}))
    tr.request(0x483B, ident(2, 1))
    tr.reply(0x483C, waitpoint_reply({**WAIT, "robot": 2, "isWait": True}))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-SET-INQUIRE") == 2


def test_one_defect_is_reported_once() -> None:
    tr = set_inquire(True)
    for _ in range(3):
        tr.request(0x483B, ident())
        tr.reply(0x483C, waitpoint_reply({**WAIT, "isWait": True}))
    assert [f.rule for f in tr.check()] == ["STATE-SET-INQUIRE"]


def test_malformed_set_makes_state_unknown() -> None:
    tr = Trace()
    tr.request(0x483A, WAIT)
    tr.request(0x483A, {**WAIT, "isWait": "yes"})
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply({**WAIT, "isWait": True}))
    assert found(tr.check()) == {("REQUEST-SCHEMA", "0x483A")}


def test_calibrate_from_pose_changes_wait_point_unpredictably() -> None:
    tr = Trace()
    tr.request(0x483A, WAIT)
    tr.request(0x483D, ident())
    tr.reply(0x483E)
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply({**WAIT, "pos": [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]}))
    assert tr.check() == []


def test_copy_with_unknown_source_is_not_checked() -> None:
    tr = Trace()
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    tr.request(0x4805, ident(1, 2))
    tr.reply(0x4806, payload(0x4806, conveyorID=2))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-COPY") == 1


def test_copy_from_observed_source() -> None:
    tr = Trace()
    src = payload(0x4806)
    tr.request(0x4805, ident())
    tr.reply(0x4806, src)
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 3})
    tr.request(0x4805, ident(1, 3))
    changed = copy.deepcopy(src)
    changed["conveyorID"] = 3
    changed["identification"]["sensorTrg"] = 0
    tr.reply(0x4806, changed)
    (f,) = tr.check()
    assert (f.rule, f.command) == ("STATE-COPY", "0x4835")
    assert "identification.sensorTrg: expected 1, got 0" in f.message


def test_clear_after_copying_values_that_were_the_defaults_is_fine() -> None:
    # the source shows the defaults, the copy puts them on conveyor 2, the clear leaves them
    tr = Trace()
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT_DEFAULTS))
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))
    tr.request(0x4836, ident(1, 2))
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))
    findings, engine = tr.run()
    assert findings == [], [str(f) for f in findings]
    assert engine.coverage.rules["STATE-COPY"]["checked"] == 1
    assert not_checked(engine, "STATE-CLEAR") == 1


def test_clear_of_set_values_unchanged_with_defaults_unknown_is_not_checked() -> None:
    # a set may store the defaults (an HMI saving a fresh form does): nothing shows they are not
    tr = Trace()
    tr.request(0x483A, WAIT_DEFAULTS)
    tr.request(0x4836, ident())
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT_DEFAULTS))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-CLEAR") == 1


def test_clear_after_copy_of_learned_defaults_passes_and_of_set_values_fails() -> None:
    tr = Trace()
    learn_defaults(tr)
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 3, "dstConveyorID": 2})  # the defaults, copied
    tr.request(0x4836, ident(1, 2))
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))
    assert tr.check() == []
    tr.request(0x483A, WAIT)  # values known to differ from the defaults, copied, then not reset
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 2})
    tr.request(0x4836, ident(1, 2))
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT, "conveyorID": 2}))
    (f,) = tr.check()
    assert (f.rule, f.command) == ("STATE-CLEAR", "0x4836")
    assert "still returns the values held before the clear" in f.message, f.message


def test_a_later_clear_that_resets_shows_an_earlier_one_did_not() -> None:
    tr = Trace()
    tr.request(0x483A, WAIT)
    first = tr.request(0x4836, ident())
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))  # unchanged: maybe WAIT is the defaults
    tr.request(0x483A, {**WAIT, "conveyorID": 2})
    tr.request(0x4836, ident(1, 2))
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))  # it was not
    (f,) = tr.check()
    assert (f.rule, f.command) == ("STATE-CLEAR", "0x4836")
    assert first in f.frames


def test_clear_with_an_undocumented_field_is_still_a_clear() -> None:
    # an undocumented field is a client deviation (a warning), not a malformed request: the
    # clear counts, and values that come back unchanged after it fail STATE-CLEAR
    tr = Trace()
    learn_defaults(tr)
    tr.request(0x483A, WAIT)
    tr.request(0x4836, {**ident(), "unexpectedField": {}})
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))
    assert found(tr.check()) == {("REQUEST-UNDOCUMENTED-FIELD", "0x4836"), ("STATE-CLEAR", "0x4836")}


def test_malformed_copy_makes_the_destination_unknown() -> None:
    tr = Trace()
    learn_defaults(tr)
    tr.request(0x483A, WAIT)
    tr.request(0x4835, {"robot": 1, "srcConveyorID": "1", "dstConveyorID": 2})  # a string id: malformed
    tr.request(0x4836, ident(1, 2))  # conveyor 2's values before the clear are not known
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))
    tr.request(0x4835, {"robot": 1, "srcConveyorID": "1", "dstConveyorID": 2})
    tr.request(0x483B, ident(1, 2))
    tr.reply(0x483C, waitpoint_reply({**WAIT_DEFAULTS, "conveyorID": 2}))  # ignored: fine
    findings, engine = tr.run()
    assert found(findings) == {("REQUEST-SCHEMA", "0x4835")}
    assert engine.coverage.rules["STATE-COPY"]["failed"] == 0


def test_clear_of_only_observed_values_unchanged_is_not_checked() -> None:
    tr = Trace()
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))
    tr.request(0x4836, ident())
    tr.request(0x483B, ident())
    tr.reply(0x483C, waitpoint_reply(WAIT))
    findings, engine = tr.run()
    assert findings == []
    assert not_checked(engine, "STATE-CLEAR") == 1


# -- the engine --------------------------------------------------------------------------------
@rule_kind("test-crashing")
class Crashing(Rule):
    calls: ClassVar[int] = 0

    def on_message(self, msg: Message) -> Iterable[Finding]:
        type(self).calls += 1
        raise ZeroDivisionError("boom")


def test_a_crashing_rule_is_a_finding_and_the_run_goes_on() -> None:
    profile = load_profile()
    crash = RuleSpec("TEST-CRASH", "test-crashing", "error", "tests", (), "always raises", side="client")
    pair = next(s for s in _specs() if s.id == "PAIR-REPLY")
    tr = pair_wrong(True)
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    engine = RuleEngine(profile, recording="trace", rules=[crash, pair])
    findings = engine.run(tr.records)
    assert [(f.rule, f.command) for f in findings] == [(CRASH_RULE, "0x4805"), ("PAIR-REPLY", "0x4805")]
    assert "rule TEST-CRASH (test-crashing) crashed on record 1: ZeroDivisionError: boom" in findings[0].message
    assert Crashing.calls == 1  # disabled after its crash
    assert engine.coverage.rules[CRASH_RULE]["failed"] == 1
    assert engine.coverage.rules["PAIR-REPLY"] == {"checked": 2, "failed": 1, "not_checked": 0}


def _specs() -> list[RuleSpec]:
    from proto_probe.check.registry import load_rules_file, rules_path

    return load_rules_file(rules_path(load_profile()))[0]


def test_rules_subset_by_id_and_engine_attributes() -> None:
    engine = RuleEngine(load_profile(), rules=["PAIR-REPLY", "STATE-DEG-RAD"])
    assert [r.id for r in engine.rules] == ["PAIR-REPLY", "STATE-DEG-RAD"]
    deg = engine.rules[1]
    assert deg.severity == "error" and deg.section and deg.description and 0x480F in deg.messages
    assert deg_rad(True).check(rules=["PAIR-REPLY"]) == []


def test_reply_timeout_option() -> None:
    tr = Trace()
    tr.request(0x4831, ident())
    tr.reply(0x4832, dt=0.5)
    assert tr.check() == []
    assert found(tr.check(reply_timeout=0.2)) == {("PAIR-REPLY", "0x4831")}


def test_records_fed_one_by_one_give_findings_as_soon_as_known() -> None:
    tr = pair_wrong(True)
    engine = tr.engine()
    per_record = [engine.feed(r) for r in tr.records]
    assert per_record[:2] == [[], []] and [f.rule for f in per_record[2]] == ["PAIR-REPLY"]
    assert engine.finish() == [] and engine.finish() == []


def test_time_going_backwards_does_not_crash() -> None:
    tr = Trace()
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    records = [Record(i, 100.0 - i, r.conn, r.dir, r.item) for i, r in enumerate(tr.records)]
    engine = tr.engine()
    assert engine.run(records) == []


def test_every_case_helper_payload_is_schema_valid() -> None:
    profile = load_profile()
    for command in (0x480F, 0x4817, 0x481D, 0x483E, 0x4806, 0x7267):
        assert profile.messages[command].validate(payload(command)) == [], hex(command)
    assert profile.messages[0x4803].validate(conveyor_reply(payload(0x4801))) == []
    assert profile.messages[0x4817].validate(sensor_reply(payload(0x4823))) == []
    assert profile.messages[0x4832].validate(position_reply(payload(0x4830))) == []
    assert profile.messages[0x483C].validate(waitpoint_reply(payload(0x483A))) == []


# -- robustness: whatever arrives, findings and never an exception ------------------------------
_WORDS = [*sorted(load_profile().messages), 0x9999, 0x0000]
_json_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-5, 2**64),
        st.floats(allow_nan=False, allow_infinity=False),
        st.text(max_size=4),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=7),
        st.dictionaries(
            st.sampled_from(
                [
                    "robot",
                    "conveyorID",
                    "posNum",
                    "type",
                    "time",
                    "result",
                    "status",
                    "pos",
                    "posDeg",
                    "position",
                    "posToMove",
                    "value",
                    "conveyor",
                    "sensorPos",
                    "identification",
                    "x",
                ]
            ),
            inner,
            max_size=6,
        ),
    ),
    max_leaves=12,
)


@st.composite
def _bodies(draw: st.DrawFn, command: int) -> object:
    if draw(st.booleans()):
        try:
            body = payload(command)
        except KeyError:
            return draw(_json_values)
        for key in draw(st.lists(st.sampled_from(sorted(body)), max_size=2)):
            body[key] = draw(_json_values)
        return body
    return draw(_json_values)


@dataclass(frozen=True)
class _FrameStep:
    command: int
    direction: Direction
    conn: int
    dt: float
    body: object


@dataclass(frozen=True)
class _RawStep:
    data: bytes


@dataclass(frozen=True)
class _EventStep:
    kind: ConnKind
    conn: int
    direction: Direction | None


@st.composite
def _frame_steps(draw: st.DrawFn) -> _FrameStep:
    command = draw(st.sampled_from(_WORDS))
    direction = draw(st.sampled_from([C2S, S2C]))
    return _FrameStep(command, direction, draw(st.integers(1, 3)), draw(st.floats(0, 3)), draw(_bodies(command)))


_CONN_KINDS: list[ConnKind] = ["open", "close", "half_close", "gap", "refused"]
_steps = st.one_of(
    _frame_steps(),
    st.builds(_RawStep, st.binary(max_size=40)),
    st.builds(_EventStep, st.sampled_from(_CONN_KINDS), st.integers(1, 3), st.sampled_from([None, C2S, S2C])),
)


@settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_steps, max_size=40))
def test_engine_never_raises_and_no_rule_crashes(steps: list[_FrameStep | _RawStep | _EventStep]) -> None:
    tr = Trace()
    for step in steps:
        if isinstance(step, _FrameStep):
            tr.frame(step.command, step.body, step.direction, step.conn, dt=step.dt)
        elif isinstance(step, _RawStep):
            tr.raw(step.data, C2S)
        else:
            tr.event(step.kind, step.conn, step.direction if step.kind in ("gap", "half_close") else None)
    engine = tr.engine()
    findings = engine.run(tr.records)
    assert all(f.rule != CRASH_RULE for f in findings), [str(f) for f in findings if f.rule == CRASH_RULE]
    ids = {r.id for r in engine.rules}
    for f in findings:
        assert f.rule in ids and f.severity in ("error", "warning") and f.message
        assert all(0 <= n < len(tr.records) for n in f.frames)
    for counts in engine.coverage.rules.values():
        assert 0 <= counts["failed"] <= counts["checked"]


def test_a_late_reply_of_an_inquiry_before_a_copy_is_not_taken_for_the_copys_read_back() -> None:
    # a controller slow on 0x4805 but quick on the rest: the inquiry of conveyor 3 before the copy
    # times out, other requests are answered, and its late reply (the old values) comes while the
    # read-back after the copy waits; it may be either inquiry's, so the copy is not judged by it
    # (as check saw a commissioning session against the slow-reply fault on a loaded machine)
    tr = Trace()
    src = payload(0x4806)
    tr.request(0x4805, ident())
    tr.reply(0x4806, src)
    tr.request(0x4805, ident(1, 3))  # before the copy: its reply is late
    tr.wait(1.5)
    tr.request(0x4802, ident())
    tr.reply(0x4803, payload(0x4803, **ident()))
    tr.request(0x4835, {"robot": 1, "srcConveyorID": 1, "dstConveyorID": 3})
    tr.request(0x4805, ident(1, 3))  # the read-back
    old = copy.deepcopy(src)
    old["conveyorID"] = 3
    old["identification"]["sensorTrg"] = 0
    tr.reply(0x4806, old)  # the first inquiry's late reply
    tr.reply(0x4806, {**copy.deepcopy(src), "conveyorID": 3}, dt=0.5)  # the read-back's, late too
    findings = tr.check(reply_timeout=1.0)
    assert found(findings) == {("PAIR-REPLY", "0x4805")}, [str(f) for f in findings]


def test_a_repeated_clean_reply_is_counted_each_time_and_an_extra_field_after_it_still_fails() -> None:
    """REPLY-EXTRA-FIELD remembers the bytes of replies free of undocumented fields: each repeat is a
    check passed, and a reply with an undocumented field is judged, never taken from that memory."""
    tr = Trace()
    for _ in range(3):
        tr.request(0x4807, ident())
        tr.reply(0x4808)
    tr.request(0x4807, ident())
    body = payload(0x4808)
    body["conveyor"]["acceleration"] = 0.5
    tr.reply(0x4808, body)
    engine = RuleEngine(load_profile())
    found = engine.run(tr.records)
    assert [(f.rule, f.command) for f in found if f.rule == "REPLY-EXTRA-FIELD"] == [("REPLY-EXTRA-FIELD", "0x4808")]
    assert engine.coverage.rules["REPLY-EXTRA-FIELD"] == {"checked": 4, "failed": 1, "not_checked": 0}
