"""What a replay sends and expects, from a recording's records (pure: no IO, no clock).

Per recorded connection, in order: every client frame as recorded (byte for byte; malformed
ones too unless skipped), with the reply the recorded controller gave it.  Requests and replies
are paired by `trace.pairing.Session`, the one pairing policy, exactly as `check` pairs them.
``--map-conveyor`` / ``--map-robot`` re-address the identity fields of the requests and of the
expected replies alike (a re-addressed request is re-encoded as compact JSON, keys in the
recorded order); nothing else is changed.  Requests that move the robot are kept in the plan,
marked skipped, unless motion is allowed.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..check.outcomes import UNKNOWN, Pairer, Seen
from ..protocol.catalog import Profile
from ..protocol.numeric import FieldPath, as_int
from ..trace.messages import MessageReader
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError, Frame, PayloadError, encode, header_command, parse_payload
from .data import ReplayData

__all__ = ["UNKNOWN", "ConnPlan", "Pairer", "PlanOptions", "Seen", "Step", "build_plan", "parse_map"]


@dataclass(frozen=True, slots=True)
class Step:
    """One client frame to re-send, and what the recorded controller did with it."""

    record: Record  #: the recorded c2s record
    data: bytes  #: the bytes to send (the recorded ones, or re-addressed)
    command: int | None  #: None for bytes that form no frame header
    expects: tuple[int, ...]  #: the documented reply command words (() = none documented)
    offset: float  #: seconds after the connection opened in the recording (--timing recorded)
    recorded: Seen = UNKNOWN
    #: replies the recorded controller sent that answered no request, after this frame
    extra: tuple[Seen, ...] = ()
    masked: tuple[FieldPath, ...] = ()  #: live and derived fields of the expected reply (type still compared)
    ignored: tuple[FieldPath, ...] = ()  #: ``--ignore``: not compared at all
    skipped: str | None = None  #: why the frame is not sent (motion without --allow-motion)
    malformed: bool = False
    #: the frame ``data`` is, when it is one whole frame with a JSON payload (the driver records it
    #: without decoding ``data`` again); None for malformed bytes
    frame: Frame | None = None

    @property
    def seq(self) -> int:
        return self.record.seq


@dataclass(frozen=True, slots=True)
class ConnPlan:
    conn: int
    steps: tuple[Step, ...]
    #: the recorded controller closed the connection (before the client ended its side)
    closed_by_controller: bool = False
    #: the recording holds the connection from its opening (not joined mid-stream)
    opened: bool = True


@dataclass(frozen=True, slots=True)
class PlanOptions:
    map_conveyor: Mapping[int, int] = field(default_factory=dict)
    map_robot: Mapping[int, int] = field(default_factory=dict)
    allow_motion: bool = False
    skip_malformed: bool = False
    ignore: tuple[FieldPath, ...] = ()
    mask_poses: bool = False  #: also mask the fields taken from the robot's pose (replay.yaml ``pose``)


# -- re-addressing -------------------------------------------------------------------------------


def parse_map(items: Sequence[str], what: str) -> dict[int, int]:
    """``["3=8", "4=9"]`` -> {3: 8, 4: 9}; ValueError with a one-line reason when malformed."""
    out: dict[int, int] = {}
    for item in items:
        a, sep, b = item.partition("=")
        try:
            if not sep:
                raise ValueError
            src, dst = int(a.strip()), int(b.strip())
        except ValueError:
            raise ValueError(f"--map-{what} {item!r}: expected A=B with integer ids, e.g. 3=8") from None
        if src in out and out[src] != dst:
            raise ValueError(f"--map-{what} {src} given twice ({out[src]} and {dst})")
        out[src] = dst
    return out


def _readdress(payload: Any, id_fields: Iterable[str], robot_fields: Iterable[str], opts: PlanOptions) -> Any:
    """The payload with its top-level robot and conveyor ids mapped (a copy when anything changed)."""
    if not isinstance(payload, dict) or not (opts.map_conveyor or opts.map_robot):
        return payload
    out = payload
    for fields, mapping in ((id_fields, opts.map_conveyor), (robot_fields, opts.map_robot)):
        for key in fields:
            n = as_int(payload.get(key))
            if n is not None and n in mapping:
                if out is payload:
                    out = dict(payload)
                out[key] = mapping[n]
    return out


# -- the plan ------------------------------------------------------------------------------------


def build_plan(
    records: Sequence[Record],
    data: ReplayData,
    opts: PlanOptions,
    timeout: float | None = None,
    reader: MessageReader | None = None,
) -> list[ConnPlan]:
    """The connections of one recording, in order of first appearance, each with its steps."""
    profile = data.profile
    pairer = Pairer(profile, profile.reply_timeout if timeout is None else timeout, reader)
    for r in records:
        pairer.feed(r)
    pairer.finish()
    conveyor_fields = sorted({f for m in profile for f in m.conveyor_fields})
    derived_state: dict[tuple[int, int, int], bool] = {}  #: (reply, robot, conveyor) -> computed
    conns: dict[int, list[Step]] = {}
    opened: dict[int, bool] = {}
    starts: dict[int, float] = {}
    client_ended: set[int] = set()
    closed: set[int] = set()
    for r in records:
        conns.setdefault(r.conn, [])
        starts.setdefault(r.conn, r.t)
        if isinstance(r.item, ConnEvent):
            if r.item.kind == "open":
                opened.setdefault(r.conn, True)
            elif r.item.kind == "half_close" and r.dir == Direction.C2S:
                client_ended.add(r.conn)
            elif r.item.kind in ("close", "half_close") and r.conn not in client_ended:
                closed.add(r.conn)
            continue
        opened.setdefault(r.conn, False)
        if r.dir != Direction.C2S:
            continue
        conns[r.conn].append(
            _step(r, r.t - starts[r.conn], pairer, profile, conveyor_fields, data, opts, derived_state)
        )
    return [ConnPlan(n, tuple(steps), n in closed, opened.get(n, False)) for n, steps in conns.items()]


def _step(
    r: Record,
    offset: float,
    pairer: Pairer,
    profile: Profile,
    conveyor_fields: list[str],
    data: ReplayData,
    opts: PlanOptions,
    derived_state: dict[tuple[int, int, int], bool],
) -> Step:
    item = r.item
    assert isinstance(item, Frame | DecodeError)
    extra = tuple(_map_seen(s, conveyor_fields, opts) for s in pairer.extra.get(r.seq, ()))
    if not isinstance(item, Frame) or isinstance(item, PayloadError):
        command = item.command if isinstance(item, PayloadError) else header_command(item)
        skipped = "--skip-malformed" if opts.skip_malformed else None
        spec = profile.messages.get(command) if command is not None else None
        if spec is not None and spec.moves_robot and not opts.allow_motion:
            skipped = "moves the robot (give --allow-motion)"
        recorded = pairer.seen.get(r.seq, UNKNOWN)
        return Step(r, item.raw, command, (), offset, recorded, extra, (), opts.ignore, skipped, True)
    msg = pairer.reader.read(r, item)
    spec = msg.spec
    payload = msg.payload
    expects = spec.replies_for(payload) if spec is not None and spec.kind == "request" else ()
    raw = item.raw
    frame: Frame | None = item
    fields = spec.conveyor_fields if spec is not None else ("conveyorID",)
    mapped = _readdress(payload, fields, ("robot",), opts)
    if mapped is not payload:
        body = json.dumps(mapped, separators=(",", ":"), ensure_ascii=False).encode()
        raw, readdressed = encode(item.command, body), Frame(item.command, body)
        frame = readdressed if parse_payload(readdressed)[1] is None else None
    skipped = None
    if spec is not None and spec.moves_robot and not opts.allow_motion:
        skipped = "moves the robot (give --allow-motion)"
    recorded = _map_seen(pairer.seen.get(r.seq, Seen("none") if not expects else UNKNOWN), conveyor_fields, opts)
    masked: list[FieldPath] = []
    for reply in expects:
        masked += data.live.get(reply, ())
        if opts.mask_poses:
            masked += data.pose_live.get(reply, ())
    key = msg.key
    derived = (*data.derived, *(data.pose_derived if opts.mask_poses else ()))
    if data.copy is not None and item.command == data.copy[0] and isinstance(payload, dict):
        robot, src, dst = (as_int(payload.get(f)) for f in ("robot", data.copy[1], data.copy[2]))
        if robot is not None and src is not None and dst is not None:
            for d in derived:  # the copied values are what they were on the source
                derived_state[(d.reply, robot, dst)] = derived_state.get((d.reply, robot, src), False)
    for d in derived:
        if key is None:
            continue
        state = (d.reply, *key)
        if item.command in d.after:
            derived_state[state] = True
        elif item.command in d.reset_by:
            derived_state[state] = False
        if d.reply in expects and derived_state.get(state, False):
            masked += d.fields
    return Step(
        r, raw, item.command, expects, offset, recorded, extra, tuple(masked), opts.ignore, skipped, frame=frame
    )


def _map_seen(seen: Seen, conveyor_fields: list[str], opts: PlanOptions) -> Seen:
    if seen.kind != "reply":
        return seen
    payload = _readdress(seen.payload, conveyor_fields, ("robot",), opts)
    return seen if payload is seen.payload else Seen(seen.kind, seen.command, payload, seen.seq, seen.raw)
