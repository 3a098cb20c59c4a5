"""Readable traces for rule tests: requests and replies at times, as records a source would give.

    tr = Trace()
    tr.request(0x4802, {"robot": 1, "conveyorID": 1})
    tr.reply(0x4803, payload("0x4803"))
    findings = tr.check()

Frames are really encoded and decoded (`trace.decode_stream`), so a payload that is not JSON
arrives as the decoder reports it.  Payloads default to the schema examples of the profile
(valid by construction: tests/protocol/test_schemas.py holds them to their schemas).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterable
from functools import cache
from pathlib import Path
from typing import Any

from proto_probe.check.engine import RuleEngine
from proto_probe.check.findings import Finding
from proto_probe.protocol.catalog import Profile, load_profile
from proto_probe.trace.records import ConnEvent, ConnKind, Direction, Record, decode_stream
from proto_probe.wire.frame import encode

ROOT = Path(__file__).resolve().parents[2]
T0 = 1765600000.0
C2S, S2C = Direction.C2S, Direction.S2C


@cache
def _examples() -> dict[int, Any]:
    out: dict[int, Any] = {}
    for path in (ROOT / "schemas" / "rtl-22.07").glob("0x*.json"):
        examples = json.loads(path.read_text("utf-8")).get("examples")
        if examples:
            out[int(path.stem, 16)] = examples[0]
    # 0x4806 has no example on the spec page ("same data as 0x4804")
    out[0x4806] = copy.deepcopy(out[0x4804])
    out[0x7267] = {"time": 1765600000000}
    # the spec's angle examples are placeholders (1.1 rad next to 90 deg): make the degree
    # twins the radians' degrees, as a conformant controller sends them
    out[0x480F]["userFrameDeg"] = [*out[0x480F]["userFrame"][:3], *map(math.degrees, out[0x480F]["userFrame"][3:])]
    for cmd, rad in ((0x4817, "sensorPos"), (0x481D, "grabGesture")):
        out[cmd][rad + "Deg"] = {k: math.degrees(v) if k in "ABC" else v for k, v in out[cmd][rad].items()}
    out[0x483E]["pos"] = out[0x483E]["pos"][:6]
    out[0x483E]["posDeg"] = [*out[0x483E]["pos"][:3], *map(math.degrees, out[0x483E]["pos"][3:6])]
    return out


def payload(command: int, **changes: Any) -> dict[str, Any]:
    """A deep copy of the command's schema example with top-level ``changes`` applied."""
    value: dict[str, Any] = copy.deepcopy(_examples()[command])
    value.update(changes)
    return value


def ident(robot: int = 1, conveyor: int = 1, **more: Any) -> dict[str, Any]:
    return {"robot": robot, "conveyorID": conveyor, **more}


class Trace:
    """Builds the records of one capture; every method returns the seq numbers it added."""

    def __init__(self, t0: float = T0, *, step: float = 0.01, profile: Profile | None = None) -> None:
        self.records: list[Record] = []
        self.t = t0
        self.step = step
        self.profile = profile or load_profile()
        self._opened: set[int] = set()
        self._last: dict[int, Any] = {}

    def _add(self, records: Iterable[Record]) -> list[int]:
        seqs = []
        for r in records:
            seq = len(self.records)
            self.records.append(Record(seq, r.t, r.conn, r.dir, r.item))
            seqs.append(seq)
        return seqs

    def _tick(self, dt: float | None) -> float:
        self.t += self.step if dt is None else dt
        return self.t

    def event(
        self,
        kind: ConnKind,
        conn: int = 1,
        direction: Direction | None = None,
        *,
        dt: float | None = None,
        missing: int = 0,
    ) -> int:
        t = self._tick(dt)
        return self._add([Record(0, t, conn, direction, ConnEvent(kind, missing=missing))])[0]

    def open(self, conn: int = 1, *, dt: float | None = None) -> int:
        self._opened.add(conn)
        return self.event("open", conn, dt=dt)

    def close(self, conn: int = 1, *, dt: float | None = None) -> int:
        return self.event("close", conn, dt=dt)

    def half_close(self, conn: int, direction: Direction, *, dt: float | None = None) -> int:
        return self.event("half_close", conn, direction, dt=dt)

    def gap(self, conn: int, direction: Direction, missing: int = 100, *, dt: float | None = None) -> int:
        return self.event("gap", conn, direction, dt=dt, missing=missing)

    def wait(self, seconds: float) -> None:
        self.t += seconds

    def raw(self, data: bytes, direction: Direction, conn: int = 1, *, dt: float | None = None) -> list[int]:
        """Bytes as a stream delivers them: frames and decode errors."""
        t = self._tick(dt)
        return self._add(decode_stream(data, t=t, conn=conn, direction=direction, max_payload=self.profile.max_payload))

    def frame(self, command: int, body: Any, direction: Direction, conn: int = 1, *, dt: float | None = None) -> int:
        if conn not in self._opened:
            self.open(conn)
        if body is None:
            data = b""
        elif isinstance(body, bytes):
            data = body
        elif isinstance(body, str):
            data = body.encode("utf-8")
        else:
            data = json.dumps(body, separators=(",", ":")).encode("utf-8")
        seqs = self.raw(encode(command, data), direction, conn, dt=dt)
        assert len(seqs) == 1
        return seqs[0]

    def request(self, command: int, body: Any = None, *, conn: int = 1, dt: float | None = None) -> int:
        if body is None and command in _examples():
            body = payload(command)
        self._last[conn] = body
        return self.frame(command, body, C2S, conn, dt=dt)

    def reply(self, command: int, body: Any = None, *, conn: int = 1, dt: float | None = None) -> int:
        """A reply; by default the command's example echoing the last request's identity."""
        if body is None and command in _examples():
            body = payload(command)
            last = self._last.get(conn)
            if isinstance(last, dict):
                for name in ("robot", "conveyorID", "posNum", "type", "time"):
                    if name in body and name in last:
                        body[name] = last[name]
        return self.frame(command, body, S2C, conn, dt=dt)

    def engine(self, **options: Any) -> RuleEngine:
        return RuleEngine(self.profile, recording="trace", **options)

    def check(self, **options: Any) -> list[Finding]:
        return self.run(**options)[0]

    def run(self, **options: Any) -> tuple[list[Finding], RuleEngine]:
        now = options.pop("now", None)
        engine = self.engine(**options)
        return engine.run(self.records, now), engine


def found(findings: Iterable[Finding]) -> set[tuple[str, str | None]]:
    return {(f.rule, f.command) for f in findings}


# -- replies as a conformant controller gives them, from what was set -------------------------
def conveyor_reply(stored: dict[str, Any], encoder: float = 1000.0) -> dict[str, Any]:
    """0x4803 for what 0x4801 stored, with the live encoder value."""
    out = copy.deepcopy(stored)
    out["conveyor"]["encoderValue"] = encoder
    return out


def sensor_reply(stored: dict[str, Any]) -> dict[str, Any]:
    """0x4817 for what 0x4823 stored."""
    pos = stored["sensorPos"]
    return {
        **ident(stored["robot"], stored["conveyorID"]),
        "sensorPos": dict(pos),
        "sensorPosDeg": {k: math.degrees(v) if k in "ABC" else v for k, v in pos.items()},
    }


def position_reply(stored: dict[str, Any], poses: list[list[float]] | None = None) -> dict[str, Any]:
    """0x4832 for what 0x4830 stored, with the taught poses."""
    if poses is None:
        poses = copy.deepcopy(payload(0x4832)["position"]["posToMove"])
    return {**ident(stored["robot"], stored["conveyorID"]), "position": {**stored["position"], "posToMove": poses}}


def waitpoint_reply(stored: dict[str, Any]) -> dict[str, Any]:
    """0x483C for what 0x483A stored (pos with the undocumented 7th entry null)."""
    pos = stored["pos"]
    return {
        **ident(stored["robot"], stored["conveyorID"]),
        "delayDetectTime": stored["delayDetectTime"],
        "isWait": stored["isWait"],
        "pos": [*pos, None],
        "posDeg": [*pos[:3], *map(math.degrees, pos[3:6]), 0.0],
    }


# -- small sessions the report and verdict tests share ------------------------------------------


def clean_session(heartbeat: bool = False) -> Trace:
    """One answered inquiry (0x4807 -> 0x4808), a heartbeat if asked, and an orderly close."""
    tr = Trace()
    tr.open()
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    if heartbeat:
        tr.request(0x7266, {"time": 1765600000000})
        tr.reply(0x7267, {"time": 1765600000000})
        tr.half_close(1, C2S)
    tr.close()
    return tr


def controller_fault_session() -> Trace:
    """The controller answers 0x4805 with 0x4803 (PAIR-REPLY); the client does nothing wrong."""
    tr = Trace()
    tr.open()
    tr.request(0x4805, ident())
    tr.reply(0x4803)
    tr.close()
    return tr


def client_fault_session() -> Trace:
    """The client breaks a request's schema (a wrong type); the controller does nothing wrong."""
    tr = Trace()
    tr.open()
    tr.request(0x4802, {"robot": "one", "conveyorID": 1})
    tr.request(0x4807, ident())
    tr.reply(0x4808)
    tr.close()
    return tr
