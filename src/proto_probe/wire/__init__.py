"""The wire: the binary envelope of a frame (header, command word, length, CRC-32), its codec and
resynchronisation, and payload JSON (parsed strictly, checked without raising, encoded compactly):
every byte-level and JSON fact, once.  Imports nothing of the package.
"""

from __future__ import annotations

from .frame import DecodeError, Frame, FrameDecoder, PayloadError, encode, header_command, json_text, parse_payload
from .streams import StreamDecoder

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
