"""The observation feed: what the relay hands the recorder process, as bytes.  Pure.

The relay does nothing but relay; everything it observes (a connection opened, bytes received
in one direction, a direction ended, a connection closed or refused) goes, in the order it
happened, through a pipe to the recorder process (`recorder_child`), which decodes and records
it.  One message of the feed::

    offset  size  field
    0       1     kind       OPEN, DATA, END, CLOSE, REFUSED or FINISH
    1       1     direction  0 c2s, 1 s2c, 255 none (events of the whole connection)
    2       4     conn       connection number, little-endian
    6       8     t          receive time, seconds since the epoch (IEEE 754 double, little-endian)
    14      4     length     of the body
    18      N     body       DATA: the bytes as received; OPEN, CLOSE, REFUSED: the detail text (UTF-8)

FINISH says the relay stopped cleanly; a feed that ends without it ends because the relay died.

Replies (recorder -> relay) are pickled tuples, each prefixed with its length (4 bytes,
little-endian): ``("closed", conn, c2s frames, s2c frames, errors)``, ``("records", [Record])``
(only when the relay has record sinks of its own), ``("ack", messages handled so far)``,
``("failed", message)``, ``("ready",)`` and ``("done", records)``.
"""

from __future__ import annotations

import pickle
import struct
from enum import IntEnum
from typing import Any, Final, NamedTuple

from .trace import Direction


class Kind(IntEnum):
    OPEN = 1  #: a client connected (body: "peer -> upstream")
    DATA = 2  #: bytes received in one direction, relayed as they are
    END = 3  #: one direction ended (FIN)
    CLOSE = 4  #: the connection is over (body: why)
    REFUSED = 5  #: the upstream could not be reached (body: why)
    FINISH = 6  #: the relay stopped cleanly; nothing follows


HEAD: Final = struct.Struct("<BBIdI")
_LENGTH: Final = struct.Struct("<I")
_DIRS: Final = {Direction.C2S: 0, Direction.S2C: 1, None: 255}
_BY_CODE: Final = {0: Direction.C2S, 1: Direction.S2C, 255: None}


def head(kind: Kind, conn: int, direction: Direction | None, t: float, length: int) -> bytes:
    """The fixed part of one message; its body (``length`` bytes) follows."""
    return HEAD.pack(kind, _DIRS[direction], conn, t, length)


def event(kind: Kind, conn: int, direction: Direction | None, t: float, text: str = "") -> bytes:
    body = text.encode("utf-8", "replace")
    return head(kind, conn, direction, t, len(body)) + body


class Message(NamedTuple):
    """One message of the feed (a tuple: the recorder makes hundreds of thousands a second)."""

    kind: int  #: a `Kind`
    conn: int
    dir: Direction | None
    t: float
    body: bytes | memoryview  #: a view into the bytes read, not a copy (copy what must outlive them)

    @property
    def text(self) -> str:
        return str(self.body, "utf-8", "replace")


class FeedReader:
    """Bytes of the feed in, in any chunking; whole messages out.  Only a message cut by the end of
    what was read is copied (to be completed by the next bytes); the others' bodies are views."""

    __slots__ = ("_rest",)

    def __init__(self) -> None:
        self._rest = b""

    @property
    def pending(self) -> int:
        """Bytes of a message not yet whole."""
        return len(self._rest)

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        start = 0
        size = HEAD.size
        if self._rest:  # complete the message begun before, from the front of data
            rest = self._rest
            if len(rest) < size:
                start = min(size - len(rest), len(data))
                rest += data[:start]
                if len(rest) < size:
                    self._rest = rest
                    return out
            need = size + HEAD.unpack_from(rest)[4] - len(rest)
            if need > len(data) - start:
                self._rest = rest + data[start:]
                return out
            whole = rest + data[start:start + need]
            start += need
            kind, code, conn, t, _ = HEAD.unpack_from(whole)
            out.append(Message(kind, conn, _BY_CODE[code], t, whole[size:]))
            self._rest = b""
        view = memoryview(data)
        pos, n = start, len(data)
        unpack = HEAD.unpack_from
        while n - pos >= size:
            kind, code, conn, t, length = unpack(data, pos)
            end = pos + size + length
            if end > n:
                break
            out.append(Message(kind, conn, _BY_CODE[code], t, view[pos + size:end]))
            pos = end
        self._rest = data[pos:]
        return out


def reply(*fields: Any) -> bytes:
    body = pickle.dumps(fields, protocol=pickle.HIGHEST_PROTOCOL)
    return _LENGTH.pack(len(body)) + body


class ReplyReader:
    """Reply bytes in, in any chunking; the reply tuples out."""

    __slots__ = ("_rest",)

    def __init__(self) -> None:
        self._rest = b""

    def feed(self, data: bytes) -> list[tuple[Any, ...]]:
        buf = self._rest + data if self._rest else data
        out = []
        pos, n = 0, len(buf)
        while n - pos >= 4:
            (length,) = _LENGTH.unpack_from(buf, pos)
            if n - pos - 4 < length:
                break
            out.append(pickle.loads(buf[pos + 4:pos + 4 + length]))
            pos += 4 + length
        self._rest = buf[pos:]
        return out
