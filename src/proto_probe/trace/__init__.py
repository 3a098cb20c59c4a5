"""The observed session: records (frames, decode errors, connection events), messages read from
them, request/reply pairing and the stream observer that numbers records.
"""

from __future__ import annotations

from .marks import Deliberate
from .messages import Message, MessageReader
from .observer import Observer, RecordSink
from .pairing import Session
from .records import ConnEvent, Direction, Record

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
