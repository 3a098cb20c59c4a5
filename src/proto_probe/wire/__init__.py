"""The wire: the binary envelope of a frame (header, command word, length, CRC-32), its codec and
resynchronisation, and payload JSON (parsed strictly, checked without raising, encoded compactly):
every byte-level and JSON fact, once.  Imports nothing of the package (but its first-use loader, `lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .frame import DecodeError, Frame, FrameDecoder, PayloadError, encode, header_command, json_text, parse_payload
    from .streams import StreamDecoder

#: where each export lives: imported on first use, so that importing one module of the package loads
#: that module alone (a command's start-up)
_HOMES = {
    "DecodeError": "frame",
    "Frame": "frame",
    "FrameDecoder": "frame",
    "PayloadError": "frame",
    "encode": "frame",
    "header_command": "frame",
    "json_text": "frame",
    "parse_payload": "frame",
    "StreamDecoder": "streams",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "DecodeError",
    "Frame",
    "FrameDecoder",
    "PayloadError",
    "StreamDecoder",
    "encode",
    "header_command",
    "json_text",
    "parse_payload",
]
