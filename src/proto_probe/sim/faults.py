"""Named firmware defects the sim can inject, as data: ``proto-probe sim --fault NAME``.

Each fault is a defect on one command word (the names and words are shared with the checker
and the certifier: ARCHITECTURE.md, "Shared names").  A fault works on one of three layers:

- ``request``: the request is swallowed before the controller sees it (nothing is stored);
- ``reply``: the controller's replies are altered before they are encoded (pure, here);
- ``wire``: the encoded bytes or their timing are altered by the server (sim/server.py).

The two ``stress`` faults are not defects: a conformant client must not notice them.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

from ..errors import UsageError
from .reply import Reply

Layer = Literal["request", "reply", "wire"]


@dataclass(frozen=True, slots=True)
class Fault:
    name: str
    command: int | None  #: the command word the defect is on; None: any / all
    layer: Layer
    description: str
    stress: bool = False  #: not a defect: a conformant client must cope with it


FAULTS: tuple[Fault, ...] = (
    Fault("reply-wrong-type", 0x4808, "reply", "0x4808 conveyor.encoderValue sent as a string"),
    Fault("reply-missing-field", 0x4803, "reply", "0x4803 conveyor.userCoord left out"),
    Fault("reply-wrong-command", 0x4805, "reply", "0x4805 answered with 0x4803 instead of 0x4806"),
    Fault("no-reply", 0x4807, "reply", "0x4807 never answered"),
    Fault("calc-early", 0x4810, "reply", "0x4810 answers 0x3C02 result true with fewer than 3 points"),
    Fault("set-not-persisted", 0x483A, "request", "0x483A wait point not stored"),
    Fault("copy-noop", 0x4835, "request", "0x4835 copy does nothing"),
    Fault("bad-reply-crc", 0x4832, "wire", "0x4832 reply sent with a corrupted CRC"),
    Fault("wrong-conveyor-id", 0x4817, "reply", "0x4817 reply carries another conveyorID than the request"),
    Fault("no-heartbeat", 0x7266, "reply", "0x7266 heartbeat not answered"),
    Fault("deg-mismatch", 0x480F, "reply", "0x480F userFrameDeg angles 1 degree off userFrame"),
    Fault("close-on-malformed", None, "wire", "the connection is closed on a malformed frame"),
    Fault("slow-reply", 0x4831, "wire", "0x4831 answered only after --reply-delay seconds (default 3)"),
    Fault("split-replies", None, "wire", "stress, not a defect: replies written one byte at a time", True),
    Fault("coalesce-replies", None, "wire", "stress, not a defect: replies held back and written together", True),
    Fault("wrong-robot", 0x4806, "reply", "0x4806 reply carries another robot than the request"),
    Fault("heartbeat-wrong-time", 0x7266, "reply", "0x7267 echoes another time than the 0x7266 sent"),
    Fault("clear-noop", 0x4836, "request", "0x4836 reset does nothing"),
)

BY_NAME: dict[str, Fault] = {f.name: f for f in FAULTS}


def fault_line(fault: Fault) -> str:
    """The ``--list-faults`` line of one fault."""
    word = f"0x{fault.command:04X}" if fault.command is not None else "(any)"
    return f"{fault.name:<21} {word:<7} {fault.description}"


def _encoder_as_string(reply: Reply) -> Reply:
    payload = copy.deepcopy(reply.payload)
    value = payload["conveyor"]["encoderValue"]
    payload["conveyor"]["encoderValue"] = str(int(value))
    return Reply(reply.command, payload)


def _without_user_coord(reply: Reply) -> Reply:
    payload = copy.deepcopy(reply.payload)
    del payload["conveyor"]["userCoord"]
    return Reply(reply.command, payload)


def _success_anyway(reply: Reply) -> Reply:
    return Reply(reply.command, {**reply.payload, "result": True})


def _other_conveyor(reply: Reply) -> Reply:
    return Reply(reply.command, {**reply.payload, "conveyorID": int(reply.payload["conveyorID"]) % 9 + 1})


def _other_robot(reply: Reply) -> Reply:
    return Reply(reply.command, {**reply.payload, "robot": int(reply.payload["robot"]) % 4 + 1})


def _degrees_off(reply: Reply) -> Reply:
    deg = list(reply.payload["userFrameDeg"])
    deg[3:6] = [v + 1.0 for v in deg[3:6]]
    return Reply(reply.command, {**reply.payload, "userFrameDeg": deg})


def _time_off(reply: Reply) -> Reply:
    return Reply(reply.command, {**reply.payload, "time": int(reply.payload["time"]) + 1000})


#: reply-layer faults: (the request, the reply of it they alter, how); a None "how" drops the reply
_REPLY_EDITS: dict[str, tuple[int, int, Callable[[Reply], Reply] | None]] = {
    "reply-wrong-type": (0x4807, 0x4808, _encoder_as_string),
    "reply-missing-field": (0x4802, 0x4803, _without_user_coord),
    "reply-wrong-command": (0x4805, 0x4806, lambda r: Reply(0x4803, r.payload)),
    "no-reply": (0x4807, 0x4808, None),
    "calc-early": (0x4810, 0x3C02, _success_anyway),
    "wrong-conveyor-id": (0x4816, 0x4817, _other_conveyor),
    "no-heartbeat": (0x7266, 0x7267, None),
    "deg-mismatch": (0x480E, 0x480F, _degrees_off),
    "wrong-robot": (0x4805, 0x4806, _other_robot),
    "heartbeat-wrong-time": (0x7266, 0x7267, _time_off),
}


class FaultSet:
    """The faults switched on for one sim; unknown names are a usage error."""

    __slots__ = ("_names",)

    def __init__(self, names: Iterable[str] = ()) -> None:
        chosen = tuple(dict.fromkeys(names))
        unknown = [n for n in chosen if n not in BY_NAME]
        if unknown:
            raise UsageError(f"unknown fault {unknown[0]!r}: known faults are {', '.join(BY_NAME)}")
        self._names = frozenset(chosen)

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def __bool__(self) -> bool:
        return bool(self._names)

    @property
    def names(self) -> tuple[str, ...]:
        """The active faults, in registry order."""
        return tuple(f.name for f in FAULTS if f.name in self._names)

    def swallows(self, command: int) -> bool:
        """True when a request-layer fault makes the controller ignore this request."""
        return any(BY_NAME[n].layer == "request" and BY_NAME[n].command == command for n in self._names)

    def alter(self, request: int, replies: list[Reply]) -> list[Reply]:
        """The replies as the faulty firmware sends them.

        ``calc-early`` only lies when the calculation failed for lack of points (its defect);
        a failure on 3 degenerate points stays a failure.
        """
        out: list[Reply] = []
        for reply in replies:
            current: Reply | None = reply
            for name in self.names:
                if current is None or name not in _REPLY_EDITS:
                    continue
                on_request, on_reply, edit = _REPLY_EDITS[name]
                if (request, reply.command) != (on_request, on_reply):
                    continue
                if name == "calc-early" and all(current.payload.get("status", {}).values()):
                    continue
                current = None if edit is None else edit(current)
            if current is not None:
                out.append(current)
        return out
