"""The observed session: records (frames, decode errors, connection events), messages read from
them, request/reply pairing and the stream observer that numbers records.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .marks import Deliberate
    from .messages import Message, MessageReader
    from .observer import Observer, RecordSink
    from .pairing import Session
    from .records import ConnEvent, Direction, Record

#: where each export lives: imported on first use, so that importing one module of the package loads
#: that module alone (a command's start-up)
_HOMES = {
    "Deliberate": "marks",
    "Message": "messages",
    "MessageReader": "messages",
    "Observer": "observer",
    "RecordSink": "observer",
    "Session": "pairing",
    "ConnEvent": "records",
    "Direction": "records",
    "Record": "records",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "ConnEvent",
    "Deliberate",
    "Direction",
    "Message",
    "MessageReader",
    "Observer",
    "Record",
    "RecordSink",
    "Session",
]
