"""The layout of our MCAP recordings: every fact the writer and the reader share, once.

Every message's ``sequence`` is the record's seq, ``log_time`` = ``publish_time`` = the time the
bytes were received, in ns since the epoch (`to_ns`, `from_ns`)::

    topic           encoding                  schema                 one message per
    /c2s, /s2c      json                      the command's catalog  frame: its JSON payload as sent
                                              JSON Schema            (an empty payload as {})
    /raw/c2s,       application/octet-stream  none                   frame or decode error: its exact
    /raw/s2c                                                         wire bytes; or, with ``raw_chunks``
                                                                     (the proxy), chunk of bytes as
                                                                     received (`McapWriter.add_raw`)
    /errors         json                      proto-probe.DecodeError  decode error: kind, message,
                                                                     offset, expected, actual, raw hex
    /connections    json                      proto-probe.ConnEvent  connection event
    /certify/       json                      proto-probe.Deliberate robustness case of certify: the
    deliberate                                                       records it broke on purpose
                                                                     (`trace.marks.Deliberate`)

/c2s and /s2c have one channel per command word (its schema and spec name in the channel's
metadata); the raw topics have one channel per connection and direction (``conn`` in the
metadata), so that a raw channel's messages, concatenated, are that direction's byte stream:
a recording re-decodes exactly (the reader reads a ``raw_chunks`` recording by doing so).
The ``proto-probe`` metadata record holds the tool version, profile, start time, the raw
layout (``raw`` = ``chunks``) and what the writer adds (listen and upstream addresses).
"""

from __future__ import annotations

from typing import Final

from ..trace.records import Direction
from ..wire.frame import ERROR_CLASSES

MCAP_MAGIC: Final = b"\x89MCAP0\r\n"  #: the MCAP format's magic, first and last in a finished file
METADATA_NAME: Final = "proto-probe"
JSON_ENCODING: Final = "json"  #: message encoding of the frame, error, connection and deliberate topics
SCHEMA_ENCODING: Final = "jsonschema"
RAW_ENCODING: Final = "application/octet-stream"
ERRORS_TOPIC: Final = "/errors"
CONNECTIONS_TOPIC: Final = "/connections"
DELIBERATE_TOPIC: Final = "/certify/deliberate"
RAW_PREFIX: Final = "/raw/"
RAW_LAYOUT: Final = "raw"  #: metadata key saying what a raw topic's message is
RAW_CHUNKS: Final = "chunks"  #: ... a chunk of bytes as received (proxy), not a frame or an error
ERROR_SCHEMA_NAME: Final = "proto-probe.DecodeError"
EVENT_SCHEMA_NAME: Final = "proto-probe.ConnEvent"
DELIBERATE_SCHEMA_NAME: Final = "proto-probe.Deliberate"


def frame_topic(direction: Direction) -> str:
    """The topic of one direction's frames (their JSON payloads)."""
    return f"/{direction}"


def raw_topic(direction: Direction) -> str:
    """The topic of one direction's bytes."""
    return f"{RAW_PREFIX}{direction}"


ERROR_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe decode error",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "conn": {"type": "integer"},
        "dir": {"enum": ["c2s", "s2c"]},
        "kind": {"enum": sorted(ERROR_CLASSES)},
        "error": {"type": "string"},
        "offset": {"type": "integer"},
        "expected": {"type": "string"},
        "actual": {"type": "string"},
        "command": {"type": ["string", "null"]},
        "raw": {"type": "string"},
    },
    "required": ["seq", "conn", "dir", "kind", "error", "offset", "expected", "actual", "raw"],
}
EVENT_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe connection event",
    "type": "object",
    "properties": {
        "seq": {"type": "integer"},
        "conn": {"type": "integer"},
        "dir": {"enum": ["c2s", "s2c", None]},
        "event": {"enum": ["open", "close", "half_close", "refused", "gap"]},
        "detail": {"type": "string"},
        "missing": {"type": "integer"},
    },
    "required": ["seq", "conn", "dir", "event", "detail", "missing"],
}
DELIBERATE_SCHEMA: Final = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "proto-probe deliberately broken frames",
    "type": "object",
    "properties": {
        "case": {"type": "string"},
        "command": {"type": ["string", "null"]},
        "frames": {"type": "array", "items": {"type": "integer"}},
    },
    "required": ["case", "command", "frames"],
}


def to_ns(t: float) -> int:
    """Seconds since the epoch to integer ns, exactly enough that `from_ns` gives ``t`` back
    (``t * 1e9`` alone is off by up to 128 ns: doubles near 1.8e18 are 256 apart)."""
    sec = int(t)
    return sec * 1_000_000_000 + round((t - sec) * 1e9)


def from_ns(ns: int) -> float:
    return ns // 1_000_000_000 + (ns % 1_000_000_000) / 1e9
