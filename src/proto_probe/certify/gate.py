"""What certify may send to a controller that may be driving a real plant (pure).

Every frame certify writes passes `Gate.check` first:

- a robot field must be ``--robot``; a conveyor field (the catalog's ``conveyor_fields``, e.g.
  0x4835's srcConveyorID/dstConveyorID) must be one of ``--conveyor``; a request whose schema
  has those fields must carry them (firmware might default a missing id to a plant's conveyor);
- a command that moves the robot (catalog ``moves_robot``) needs ``--allow-motion``;
- a payload that is not a JSON object (invalid JSON, not UTF-8, empty) is allowed only for the
  read-only inquiries, and even then every id it spells must be an allowed one;
- garbage (bytes meant to form no frame) must not contain the sync byte 0x4E at all.
"""

from __future__ import annotations

import json
import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from ..errors import UsageError
from ..protocol.catalog import Profile, hexword
from ..wire.frame import HEADER_SIZE, SYNC, header_at


class UnsafeRequest(UsageError):
    """A request certify refuses to send (it would touch what the user did not allow): a usage error."""


@dataclass(frozen=True, slots=True)
class Gate:
    robot: int
    conveyors: frozenset[int]
    allow_motion: bool
    #: every field name that names a conveyor, in any message of the profile
    conveyor_fields: frozenset[str]
    #: command -> the id fields its schema declares (robot and conveyor fields)
    id_fields: dict[int, frozenset[str]]
    moving: frozenset[int]
    read_only: frozenset[int]

    @classmethod
    def for_profile(
        cls,
        profile: Profile,
        robot: int,
        conveyors: Collection[int],
        *,
        allow_motion: bool,
        read_only: Collection[int] = (),
    ) -> Gate:
        fields = frozenset(f for m in profile for f in m.conveyor_fields)
        ids = {
            m.command: frozenset(f for f in ("robot", *m.conveyor_fields) if f in m.properties)
            for m in profile
            if m.kind == "request"
        }
        moving = frozenset(m.command for m in profile if m.moves_robot)
        return cls(robot, frozenset(conveyors), allow_motion, fields, ids, moving, frozenset(read_only))

    def allowed(self) -> str:
        return f"robot {self.robot}, conveyors {', '.join(map(str, sorted(self.conveyors)))}"

    def check(self, command: int, payload: bytes) -> None:
        """Raise `UnsafeRequest` unless the frame (command, payload) may be sent."""
        name = hexword(command)
        if command in self.moving and not self.allow_motion:
            raise UnsafeRequest(f"refusing to send {name}: it moves the robot (give --allow-motion)")
        value = _json_object(payload)
        if value is None:
            if command not in self.read_only:
                raise UnsafeRequest(
                    f"refusing to send {name} with a payload that is not a JSON object "
                    "naming its ids: only read-only inquiries may be malformed"
                )
            self._check_spelled_ids(name, payload)
            return
        required = self.id_fields.get(command, frozenset({"robot", "conveyorID"}))
        missing = sorted(f for f in required if f not in value)
        if missing:
            raise UnsafeRequest(f"refusing to send {name} without {', '.join(missing)}")
        if "robot" in value and not _is_int(value["robot"], {self.robot}):
            raise UnsafeRequest(f"refusing to send {name} to robot {value['robot']!r}: only {self.allowed()}")
        for key in self.conveyor_fields & value.keys():
            if not _is_int(value[key], self.conveyors):
                raise UnsafeRequest(f"refusing to send {name} with {key} {value[key]!r}: only {self.allowed()}")

    def check_garbage(self, data: bytes) -> None:
        if SYNC[0] in data:
            raise UnsafeRequest("refusing to send garbage containing the sync byte 0x4E: it could form a frame")

    def check_bytes(self, data: bytes) -> None:
        """Raw bytes (a broken frame, garbage): every frame they could start passes `check`.

        A peer that ignores CRCs or resynchronises its own way acts on any header it finds, so
        each sync in the bytes is read as a frame header with the payload its length declares.
        """
        start = data.find(SYNC)
        while start >= 0:
            if len(data) - start >= HEADER_SIZE:
                length, command = header_at(data, start)
                self.check(command, data[start + HEADER_SIZE : start + HEADER_SIZE + length])
            start = data.find(SYNC, start + 1)

    def _check_spelled_ids(self, name: str, payload: bytes) -> None:
        text = payload.decode("utf-8", errors="replace")
        for key, number in _ID_SPELLED.findall(text):
            allowed = {self.robot} if key == "robot" else self.conveyors
            if key in ("robot", *self.conveyor_fields) and int(number) not in allowed:
                raise UnsafeRequest(
                    f"refusing to send {name}: its payload spells {key} {number}, only {self.allowed()}"
                )


_ID_SPELLED = re.compile(r'"?([A-Za-z]+)"?\s*:\s*(-?\d+)')


def _json_object(payload: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _is_int(value: Any, allowed: Collection[int]) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value in allowed
