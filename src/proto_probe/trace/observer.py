"""What the proxy observes, as records: pure, no sockets, no clocks (times come in as arguments).

`Observer` keeps one `StreamDecoder` per connection and direction, numbers the records in the
order they are observed (the ``seq`` that evidence points at) and hands each to its sinks (the
MCAP writer, a test's list).  It counts frames and errors for the proxy's lines and summary.
``certainly_json``, ``cut_frames`` and ``fill`` go to its decoders (`wire.streams`: the native check,
frame cutter and slot filler, from the shell that has them; the reader of a proxy recording hands
in all three), ``fill`` makes its records too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

from ..wire.frame import Decoded, Frame
from ..wire.streams import Fill, FrameCut, JsonCheck, StreamDecoder
from .records import ConnEvent, Direction, Item, Record

C2S, S2C = Direction.C2S, Direction.S2C
RecordSink = Callable[[Record], None]


@dataclass
class ConnStats:
    frames: dict[Direction, int] = field(default_factory=lambda: {C2S: 0, S2C: 0})
    errors: int = 0


@dataclass
class ProxyStats:
    connections: int = 0
    refused: int = 0
    frames: dict[Direction, int] = field(default_factory=lambda: {C2S: 0, S2C: 0})
    errors: int = 0
    records: int = 0
    pauses: int = 0  #: times a side was not read because the other could not take more
    waits: int = 0  #: times no side was read because the recorder was behind

    def add(self, per: ConnStats) -> None:
        """Count a finished connection's frames and errors."""
        for d in (C2S, S2C):
            self.frames[d] += per.frames[d]
        self.errors += per.errors

    def summary(self) -> str:
        refused = f" ({self.refused} refused)" if self.refused else ""
        waits = f"; relaying waited {self.waits} time(s) for the recorder" if self.waits else ""
        return (
            f"{self.connections} connection(s){refused}; c2s {self.frames[C2S]} frames, "
            f"s2c {self.frames[S2C]} frames; {self.errors} decode error(s); {self.records} records{waits}"
        )


class Observer:
    """Decoders per connection and direction; numbers the records in order of observation."""

    def __init__(
        self,
        sinks: list[RecordSink],
        max_payload: int,
        *,
        certainly_json: JsonCheck | None = None,
        cut_frames: FrameCut | None = None,
        fill: Fill | None = None,
    ) -> None:
        self.max_payload = max_payload
        self.certainly_json = certainly_json
        self.cut_frames = cut_frames
        self.fill = fill
        #: makes the records (the native ``fill``, when handed in: the same records, faster)
        self._record: Callable[[int, float, int, Direction | None, Item], Record] = (
            Record if fill is None else partial(fill, Record)
        )
        self.sinks = sinks
        self.stats = ProxyStats()
        self.per_conn: dict[int, ConnStats] = {}
        self._decoders: dict[tuple[int, Direction], StreamDecoder] = {}
        self._seq = 0
        self.failed: Exception | None = None  #: why observing stopped (the relay goes on)

    @property
    def seq(self) -> int:
        """The seq number the next record gets."""
        return self._seq

    def emit(self, t: float, conn: int, direction: Direction | None, item: Item) -> None:
        record = Record(self._seq, t, conn, direction, item)
        self._seq += 1
        self.stats.records += 1
        for sink in self.sinks:
            sink(record)

    def open(self, t: float, conn: int, detail: str) -> None:
        self.stats.connections += 1
        self.per_conn[conn] = ConnStats()
        for d in (C2S, S2C):
            self._decoders[(conn, d)] = StreamDecoder(
                self.max_payload, certainly_json=self.certainly_json, cut_frames=self.cut_frames, fill=self.fill
            )
        self.emit(t, conn, None, ConnEvent("open", detail))

    def data(self, t: float, conn: int, direction: Direction, data: bytes | memoryview) -> None:
        decoder = self._decoders.get((conn, direction))
        if decoder is not None:
            self._items(t, conn, direction, decoder.feed(data))

    def end(self, t: float, conn: int, direction: Direction, *, half_close: bool = True) -> None:
        """One direction ended: what its decoder still holds is reported (truncated)."""
        decoder = self._decoders.pop((conn, direction), None)
        if decoder is not None:
            self._items(t, conn, direction, decoder.close())
            if half_close:
                self.emit(t, conn, direction, ConnEvent("half_close", "FIN"))

    def close(self, t: float, conn: int, detail: str, refused: bool = False) -> None:
        for d in (C2S, S2C):
            self.end(t, conn, d, half_close=False)
        if refused:
            self.stats.refused += 1
        self.emit(t, conn, None, ConnEvent("refused" if refused else "close", detail))

    def _items(self, t: float, conn: int, direction: Direction, items: list[Decoded]) -> None:
        if not items:
            return
        per = self.per_conn.get(conn)
        stats = self.stats
        sinks = self.sinks
        seq = self._seq
        make = self._record
        for item in items:  # emit() inlined: this loop runs for every frame the proxy sees
            if type(item) is Frame:
                stats.frames[direction] += 1
                if per is not None:
                    per.frames[direction] += 1
            else:
                stats.errors += 1
                if per is not None:
                    per.errors += 1
            record = make(seq, t, conn, direction, item)
            seq += 1
            self._seq = seq
            stats.records += 1
            for sink in sinks:
                sink(record)
