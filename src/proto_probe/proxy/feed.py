"""The observation feed: what the relay hands the recorder process, as bytes.  Pure.

The relay does nothing but relay; everything it observes (a connection opened, bytes received
in one direction, a direction ended, a connection closed or refused) goes, in the order it
happened, through a pipe to the recorder process (`recorder_process`), which decodes and records
it.  One message of the feed::

    offset  size  field
    0       1     kind       OPEN, DATA, END, CLOSE, REFUSED or FINISH
    1       1     direction  0 c2s, 1 s2c, 255 none (events of the whole connection)
    2       4     conn       connection number, little-endian
    6       8     t          receive time, seconds since the epoch (IEEE 754 double, little-endian)
    14      4     length     of the body
    18      N     body       DATA: the bytes as received; OPEN, CLOSE, REFUSED: the detail text (UTF-8);
                             SHARED: where the bytes are in the shared buffer (offset, length: 4 bytes each)

FINISH says the relay stopped cleanly; a feed that ends without it ends because the relay died.

The shared buffer: the relay reads its sockets straight into a memory region it shares with the
recorder (a memfd both map), relays from there, and sends only a SHARED message down the pipe,
so the bytes are never copied by either process, nor through the pipe.  `Ring` is its
bookkeeping: regions are handed out in order and given back in order, once the recorder has
acknowledged the message that names them and no transport still holds a view of them (`Pin`).
When the buffer has no room (the recorder is behind), the bytes go inline (DATA) instead.

Replies (recorder -> relay) are pickled tuples, each prefixed with its length (4 bytes,
little-endian): ``("closed", conn, c2s frames, s2c frames, errors)``, ``("records", [Record])``
(only when the relay has record sinks of its own), ``("ack", messages handled so far)``,
``("failed", message)``, ``("ready",)`` and ``("done", records)``.
"""

from __future__ import annotations

import pickle
import struct
from collections import deque
from enum import IntEnum
from typing import Any, Final, NamedTuple

from ..trace.records import Direction


class Kind(IntEnum):
    OPEN = 1  #: a client connected (body: "peer -> upstream")
    DATA = 2  #: bytes received in one direction, relayed as they are
    END = 3  #: one direction ended (FIN)
    CLOSE = 4  #: the connection is over (body: why)
    REFUSED = 5  #: the upstream could not be reached (body: why)
    FINISH = 6  #: the relay stopped cleanly; nothing follows
    SHARED = 7  #: like DATA, the bytes in the shared buffer (body: offset, length)


HEAD: Final = struct.Struct("<BBIdI")
_LENGTH: Final = struct.Struct("<I")
_SPAN: Final = struct.Struct("<II")
_DIRS: Final = {Direction.C2S: 0, Direction.S2C: 1, None: 255}
_BY_CODE: Final = {0: Direction.C2S, 1: Direction.S2C, 255: None}


def head(kind: Kind, conn: int, direction: Direction | None, t: float, length: int) -> bytes:
    """The fixed part of one message; its body (``length`` bytes) follows."""
    return HEAD.pack(kind, _DIRS[direction], conn, t, length)


def event(kind: Kind, conn: int, direction: Direction | None, t: float, text: str = "") -> bytes:
    body = text.encode("utf-8", "replace")
    return head(kind, conn, direction, t, len(body)) + body


def shared(conn: int, direction: Direction, t: float, offset: int, length: int) -> bytes:
    """A SHARED message: ``length`` bytes received, at ``offset`` in the shared buffer."""
    return HEAD.pack(Kind.SHARED, _DIRS[direction], conn, t, _SPAN.size) + _SPAN.pack(offset, length)


class FeedMessage(NamedTuple):
    """One message of the feed (a tuple, the cheapest record to make: the recorder makes one for
    every read and connection event the relay hands it)."""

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
    what was read is copied (to be completed by the next bytes); the others' bodies are views.
    With the ``shared`` buffer, SHARED messages come out as DATA with a view of their bytes in it
    (valid until the message is acknowledged)."""

    __slots__ = ("_rest", "_shared")

    def __init__(self, shared: memoryview | None = None) -> None:
        self._rest = b""
        self._shared = shared

    @property
    def pending(self) -> int:
        """Bytes of a message not yet whole."""
        return len(self._rest)

    def feed(self, data: bytes) -> list[FeedMessage]:
        out: list[FeedMessage] = []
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
            whole = rest + data[start : start + need]
            start += need
            kind, code, conn, t, _ = HEAD.unpack_from(whole)
            out.append(self._message(kind, conn, code, t, whole[size:]))
            self._rest = b""
        view = memoryview(data)
        pos, n = start, len(data)
        unpack = HEAD.unpack_from
        while n - pos >= size:
            kind, code, conn, t, length = unpack(data, pos)
            end = pos + size + length
            if end > n:
                break
            if kind == Kind.SHARED:
                out.append(self._message(kind, conn, code, t, view[pos + size : end]))
            else:  # (`_message` inlined: the recorder's hot loop)
                out.append(FeedMessage(kind, conn, _BY_CODE[code], t, view[pos + size : end]))
            pos = end
        self._rest = data[pos:]
        return out

    def _message(self, kind: int, conn: int, code: int, t: float, body: bytes | memoryview) -> FeedMessage:
        if kind == Kind.SHARED:
            offset, length = _SPAN.unpack_from(body)
            if self._shared is None or offset + length > len(self._shared):
                raise ValueError(f"feed: bytes at {offset}+{length} are not in the shared buffer")
            return FeedMessage(Kind.DATA, conn, _BY_CODE[code], t, self._shared[offset : offset + length])
        return FeedMessage(kind, conn, _BY_CODE[code], t, body)


class Pin:
    """A transport's hold on the regions it was handed and has not yet written out."""

    __slots__ = ("held",)

    def __init__(self) -> None:
        self.held = True


class Ring:
    """Which part of the shared buffer (``size`` bytes) is in use.  `reserve` gives the free space to
    read into (contiguous, at least ``least`` bytes, at most ``most``); `take` makes the front of it a
    region, named by the message that carries it and perhaps pinned by a transport; `release` gives
    back, oldest first, the regions of acknowledged messages that no pin holds."""

    __slots__ = ("_regions", "head", "least", "most", "size")

    def __init__(self, size: int, *, least: int, most: int) -> None:
        assert 0 < least <= most <= size
        self.size, self.least, self.most = size, least, most
        self.head = 0  #: where the next region starts
        self._regions: deque[tuple[int, int, int, Pin | None]] = deque()  #: (start, end, message, pin)

    @property
    def used(self) -> int:
        """Bytes from the oldest region kept to the head (a skipped tail end included)."""
        if not self._regions:
            return 0
        tail = self._regions[0][0]
        return self.head - tail if self.head > tail else self.size - tail + self.head

    def reserve(self) -> tuple[int, int] | None:
        """(offset, length) of free space to read into, or None when there is not enough."""
        if not self._regions:
            self.head = 0
            return 0, self.most
        tail = self._regions[0][0]
        if self.head > tail:  # in use: [tail, head); free: [head, size) and [0, tail)
            if self.size - self.head >= self.least:
                return self.head, min(self.most, self.size - self.head)
            return (0, min(self.most, tail)) if tail >= self.least else None
        free = tail - self.head  # wrapped: free is [head, tail)
        return (self.head, min(self.most, free)) if free >= self.least else None

    def take(self, offset: int, length: int, message: int, pin: Pin | None) -> None:
        """[offset, offset + length), from the last `reserve`, now carries ``message``."""
        self._regions.append((offset, offset + length, message, pin))
        self.head = offset + length

    def release(self, acknowledged: int) -> None:
        regions = self._regions
        while regions and regions[0][2] <= acknowledged and (regions[0][3] is None or not regions[0][3].held):
            regions.popleft()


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
            out.append(pickle.loads(buf[pos + 4 : pos + 4 + length]))
            pos += 4 + length
        self._rest = buf[pos:]
        return out
