"""certify's marks on the records of its recording that it broke on purpose (pure data).

Written by certify (`recording.layout.DELIBERATE_TOPIC`), read back by the recording reader, judged
by `check.deliberate.judge`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Deliberate:
    """One robustness case of a certify recording: what was broken on purpose, and its records."""

    case: str  #: what was sent, in words ("a 0x4812 frame with a bad CRC")
    command: str | None  #: the case's command word ("0x4812"), None for garbage
    frames: tuple[int, ...]  #: seq numbers of the case's records

    def to_json(self) -> dict[str, Any]:
        return {"case": self.case, "command": self.command, "frames": list(self.frames)}

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> Deliberate:
        command = doc.get("command")
        return cls(
            str(doc["case"]), None if command is None else str(command), tuple(int(n) for n in doc.get("frames", ()))
        )
