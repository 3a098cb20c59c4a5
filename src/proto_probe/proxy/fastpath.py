"""The recorder's fast path: runs of whole valid frames go from the received bytes straight into the
MCAP chunk (`native`, C), everything else takes the observer's Python path.

`RecordingObserver` is an `Observer` whose only sink is an `McapWriter` of a ``raw_chunks``
recording (the proxy's, whose raw topics the recorder writes chunk by chunk, as received).
Per connection and direction it keeps a `FrameDecoder` and the bytes of a frame not yet whole:

- Idle decoder (nothing pending): the bytes go to `McapWriter.add_frames`, which decodes,
  checks and records every whole valid frame from the front in one call.  Where it stops:
  a frame cut by the end of the bytes waits for the next ones; a payload the native validator
  is not sure of is checked in Python (`check_payload`) and recorded as the frame or the error
  it is; bytes that are not a valid frame (garbage, a bad CRC, a length over the limit) go to
  the decoder.
- Busy decoder (it holds the start of an error or of a frame): the bytes go to it, a slice at
  a time, until it is idle again; then the fast path takes the rest.

The records are the observer's: the same seq numbers, frames, errors, offsets and counts, in
the same order, so the recording is the same file as the Python path writes (tested message
for message); the native path is only faster.  `native_observer()` gives one when it can.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

from ..native import NATIVE, json_valid
from ..recording.writer import McapWriter
from ..trace.observer import ConnStats, Observer
from ..trace.records import ConnEvent, Direction
from ..wire.frame import OVERHEAD, Frame, FrameDecoder, header_at
from ..wire.streams import check_payload, checked

C2S, S2C = Direction.C2S, Direction.S2C
SLICE: Final = 4096  #: bytes fed to a busy decoder at a time, to be back on the fast path soon after it is idle


@dataclass(slots=True)
class _Stream:
    """One direction of one connection."""

    decoder: FrameDecoder
    base: int = 0  #: stream offset of ``rest[0]`` (when idle) / of the decoder's next byte
    rest: bytes = field(default=b"")  #: a frame not yet whole (only while the decoder is idle)


class RecordingObserver(Observer):
    """An `Observer` recording into ``writer`` through the native fast path (``writer`` is its only sink)."""

    def __init__(self, writer: McapWriter, max_payload: int) -> None:
        super().__init__([writer.add], max_payload, certainly_json=json_valid)
        self.writer: McapWriter | None = writer
        self._streams: dict[tuple[int, Direction], _Stream] = {}

    def detach(self) -> None:
        """The writer is gone (recording failed): decode and count only, in Python."""
        self.writer = None
        self.sinks = []

    def open(self, t: float, conn: int, detail: str) -> None:
        self.stats.connections += 1
        self.per_conn[conn] = ConnStats()
        for d in (C2S, S2C):
            self._streams[(conn, d)] = _Stream(FrameDecoder(self.max_payload))
        self.emit(t, conn, None, ConnEvent("open", detail))

    def data(self, t: float, conn: int, direction: Direction, data: bytes | memoryview) -> None:
        stream = self._streams.get((conn, direction))
        if stream is None or not data:
            return
        if self.writer is None:
            self._slow(t, conn, direction, stream, data, whole=True)
            return
        if not stream.decoder.idle:
            data = self._slow(t, conn, direction, stream, data)
            if not data:
                return
        buf = stream.rest + data if stream.rest else data
        stream.rest = b""
        pos = 0
        while pos < len(buf):
            pos, count, status, _ = self.writer.add_frames(t, direction, buf, pos, self._seq, self.max_payload)
            if count:
                self._counted(conn, direction, count)
            if status == NATIVE_MORE:  # a frame not yet whole: it waits for the next bytes
                stream.rest = bytes(buf[pos:])
                stream.base += pos
                return
            if status == NATIVE_CHECK:  # a payload for Python to judge: that one frame, then on
                end = pos + OVERHEAD + header_at(buf, pos)[0]
                item = check_payload(Frame.from_wire(buf[pos:end], stream.base + pos), json_valid)
                self._items(t, conn, direction, [item])
                pos = end
            elif status == NATIVE_SLOW:  # not a valid frame: the decoder takes over until it is idle
                stream.decoder.skip(stream.base + pos - stream.decoder.offset)
                buf = self._slow(t, conn, direction, stream, buf[pos:])
                pos = 0
                if self.writer is None:  # the decoder's records stopped the recording
                    self._slow(t, conn, direction, stream, buf, whole=True)
                    return
        stream.base += pos

    def end(self, t: float, conn: int, direction: Direction, *, half_close: bool = True) -> None:
        stream = self._streams.pop((conn, direction), None)
        if stream is None:
            return
        decoder = stream.decoder
        if stream.rest:  # the frame that was not whole is reported as the decoder reports it
            decoder.skip(stream.base - decoder.offset)
            self._items(t, conn, direction, checked(decoder.feed(stream.rest), json_valid))
        self._items(t, conn, direction, checked(decoder.close(), json_valid))
        if half_close:
            self.emit(t, conn, direction, ConnEvent("half_close", "FIN"))

    def _slow(
        self,
        t: float,
        conn: int,
        direction: Direction,
        stream: _Stream,
        data: bytes | memoryview,
        *,
        whole: bool = False,
    ) -> bytes | memoryview:
        """Feed ``data`` to the decoder (a slice at a time, until it is idle, unless ``whole``);
        returns what it was not fed, which starts at its next offset."""
        decoder = stream.decoder
        if stream.rest:
            decoder.skip(stream.base - decoder.offset)
            data, stream.rest = stream.rest + data, b""
        i = 0
        step = len(data) if whole else SLICE
        while i < len(data):
            self._items(t, conn, direction, checked(decoder.feed(data[i : i + step]), json_valid))
            i += step
            if decoder.idle and not whole:
                break
        stream.base = decoder.offset
        return data[i:]

    def _counted(self, conn: int, direction: Direction, count: int) -> None:
        """``count`` frames recorded by the fast path: numbered and counted as `Observer._items` does."""
        self._seq += count
        self.stats.records += count
        self.stats.frames[direction] += count
        per = self.per_conn.get(conn)
        if per is not None:
            per.frames[direction] += count


NATIVE_MORE: Final = -1 if NATIVE is None else NATIVE.MORE
NATIVE_CHECK: Final = -1 if NATIVE is None else NATIVE.CHECK
NATIVE_SLOW: Final = -1 if NATIVE is None else NATIVE.SLOW


def native_observer(writer: McapWriter | None, max_payload: int, *, other_sinks: bool) -> Observer | None:
    """A `RecordingObserver` for ``writer`` when the fast path can serve it (native module built, a
    ``raw_chunks`` writer, no sinks but it), else None (use `Observer`)."""
    if NATIVE is None or writer is None or not writer.raw_chunks or other_sinks:
        return None
    return RecordingObserver(writer, max_payload)
