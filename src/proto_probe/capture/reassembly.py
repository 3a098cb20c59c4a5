"""TCP stream reassembly for one direction of a connection: pure, no sockets, no clocks.

Segments go in as ``(seq, payload, flags, t)`` in capture order; what comes out is the byte
stream in order, as the receiving application read it, cut into `Data` pieces, plus a `Gap`
wherever bytes were never captured and an `End` when the stream finished (FIN reached in
order, or RST)::

    segment()  ->  [Data(offset, bytes, t), Gap(offset, missing, t), ..., End(t, reset)]

Offsets count bytes from the first byte of the stream (the one after the SYN), or from the
first byte captured when the capture started mid-stream (`midstream` is then true).  TCP
sequence numbers wrap at 2**32; offsets do not.

Policies (what real stacks disagree on, decided here):

- a retransmission or an overlap never replaces bytes already delivered; among copies waiting
  behind a hole, the one starting earliest wins, and of two starting at the same place the
  first captured (real stacks differ here; retransmitted bytes are normally identical);
- a hole is declared a `Gap` when the peer acknowledges bytes beyond it (they reached the
  peer, so the capture lost them: `acked()`), when more than ``max_buffer`` bytes wait behind
  it, when it is older than ``max_wait`` seconds of capture time, or at `finish()`;
- data after the FIN or after an RST is ignored (counted in `ignored`).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Final

FIN: Final = 0x01
SYN: Final = 0x02
RST: Final = 0x04
ACK: Final = 0x10

_MASK: Final = 0xFFFFFFFF
_HALF: Final = 1 << 31


@dataclass(frozen=True, slots=True)
class Data:
    """In-order bytes of the stream starting at ``offset``, delivered at capture time ``t``."""

    offset: int
    data: bytes
    t: float


@dataclass(frozen=True, slots=True)
class Gap:
    """``missing`` bytes at ``offset`` that were never captured; the stream resumes after them."""

    offset: int
    missing: int
    t: float


@dataclass(frozen=True, slots=True)
class End:
    """The stream finished: FIN reached in order (``reset`` false) or an RST (``reset`` true)."""

    offset: int
    t: float
    reset: bool


Piece = Data | Gap | End


class Reassembler:
    """One direction of one TCP connection."""

    __slots__ = (
        "_fin_at",
        "_heap",
        "_hole_since",
        "_next",
        "_origin",
        "_pending",
        "_serial",
        "ended",
        "ignored",
        "max_buffer",
        "max_wait",
        "midstream",
        "retransmitted",
    )

    def __init__(self, *, max_buffer: int = 4 << 20, max_wait: float = 5.0) -> None:
        self.max_buffer = max_buffer
        self.max_wait = max_wait
        self._origin: int | None = None  #: sequence number of offset 0
        self._next = 0  #: offset of the next byte to deliver
        self._heap: list[tuple[int, int, bytes, float]] = []  #: (offset, serial, data, t) waiting
        self._pending = 0  #: bytes waiting in the heap
        self._serial = 0
        self._hole_since = 0.0
        self._fin_at: int | None = None
        self.midstream = False  #: the first segment seen carried no SYN
        self.ended = False
        self.retransmitted = 0  #: bytes received again that were already delivered
        self.ignored = 0  #: bytes after the end of the stream

    @property
    def started(self) -> bool:
        return self._origin is not None

    @property
    def delivered(self) -> int:
        """Offset up to which the stream has been delivered (bytes and gaps)."""
        return self._next

    @property
    def isn(self) -> int | None:
        """The initial sequence number (of the SYN), when the stream started with one."""
        return None if self._origin is None or self.midstream else (self._origin - 1) & _MASK

    def offset_of(self, seq: int) -> int:
        """The stream offset of sequence number ``seq`` (nearest to the delivery point)."""
        assert self._origin is not None
        rel = (seq - self._origin - self._next) & _MASK
        if rel >= _HALF:
            rel -= 1 << 32
        return self._next + rel

    def nothing_new(self, ack: int) -> bool:
        """`acked` (``ack``) would deliver nothing and change nothing (the usual pure ACK)."""
        if self._origin is None or self.ended:
            return True
        rel = (ack - self._origin - self._next) & _MASK  # `offset_of(ack) <= self._next`, inline
        return rel == 0 or rel >= _HALF

    def in_order(self, seq: int, size: int) -> bool:
        """A data segment (no SYN, FIN or RST) of ``size`` bytes at ``seq`` is the next in order, with
        nothing waiting: `segment` would deliver it whole as one `Data` and change nothing else.
        When true the bytes are taken as delivered (the caller hands them on itself)."""
        if self._origin is None or self.ended or self._heap or self._fin_at is not None:
            return False
        if (seq - self._origin - self._next) & _MASK:
            return False
        self._next += size
        return True

    def segment(self, seq: int, payload: bytes, flags: int, t: float) -> list[Piece]:
        if not payload and not flags & (SYN | FIN | RST) and self._origin is not None:
            return []  # a pure ACK carries nothing for this direction (the fast path: half the packets)
        if self.ended:
            self.ignored += len(payload)
            return []
        if self._origin is None:
            if flags & SYN:
                self._origin = (seq + 1) & _MASK
            else:
                self._origin = seq
                self.midstream = True
        out: list[Piece] = []
        if flags & RST:
            return self._finish(t, reset=True, out=out)
        start = self.offset_of((seq + 1) & _MASK if flags & SYN else seq)
        if payload:
            if start == self._next and not self._heap:  # in order, nothing waiting: straight out
                self._next = start + len(payload)
                out.append(Data(start, payload, t))
            else:
                self._insert(start, payload, t)
        if flags & FIN and self._fin_at is None:
            self._fin_at = start + len(payload)
        self._deliver(t, out)
        if self._heap and (self._pending > self.max_buffer or t - self._hole_since > self.max_wait):
            self._skip_hole(t, out)
        return self._check_end(t, out)

    def acked(self, ack: int, t: float) -> list[Piece]:
        """The peer acknowledged up to sequence number ``ack``: any hole below it is a capture loss."""
        if self._origin is None or self.ended:
            return []
        upto = self.offset_of(ack)
        if upto <= self._next:
            return []  # nothing acknowledged beyond what was delivered (the usual case)
        if self._fin_at is not None:
            upto = min(upto, self._fin_at)  # the FIN itself takes one sequence number
        out: list[Piece] = []
        while upto > self._next:
            first = self._heap[0][0] if self._heap else upto
            end = min(first, upto)
            if end <= self._next:
                break
            out.append(Gap(self._next, end - self._next, t))
            self._next = end
            self._deliver(t, out)
        return self._check_end(t, out)

    def finish(self, t: float) -> list[Piece]:
        """End of capture (or of the connection): deliver everything waiting, holes as gaps."""
        if self.ended or self._origin is None:
            return []
        return self._finish(t, reset=False, out=[], end=False)

    def _finish(self, t: float, *, reset: bool, out: list[Piece], end: bool = True) -> list[Piece]:
        while self._heap:
            self._skip_hole(t, out)
        if self._fin_at is not None and self._fin_at > self._next:
            out.append(Gap(self._next, self._fin_at - self._next, t))
            self._next = self._fin_at
        if end or self._fin_at is not None:
            self.ended = True
            out.append(End(self._next, t, reset))
        return out

    def _insert(self, start: int, data: bytes, t: float) -> None:
        end = start + len(data)
        if end <= self._next:
            self.retransmitted += len(data)
            return
        if start < self._next:
            self.retransmitted += self._next - start
            data = data[self._next - start :]
            start = self._next
        if not self._heap:
            self._hole_since = t
        heapq.heappush(self._heap, (start, self._serial, data, t))
        self._serial += 1
        self._pending += len(data)

    def _deliver(self, t: float, out: list[Piece]) -> None:
        heap = self._heap
        chunks: list[bytes] = []
        begin = self._next
        while heap and heap[0][0] <= self._next:
            start, _, data, _ = heapq.heappop(heap)
            self._pending -= len(data)
            end = start + len(data)
            if end <= self._next:
                self.retransmitted += len(data)
                continue
            if start < self._next:
                self.retransmitted += self._next - start
                data = data[self._next - start :]
            chunks.append(data)
            self._next = end
        if chunks:
            out.append(Data(begin, chunks[0] if len(chunks) == 1 else b"".join(chunks), t))
        if chunks and heap:
            self._hole_since = t  # a new hole now holds back what is waiting

    def _skip_hole(self, t: float, out: list[Piece]) -> None:
        first = self._heap[0][0]
        if first > self._next:
            out.append(Gap(self._next, first - self._next, t))
            self._next = first
        self._deliver(t, out)

    def _check_end(self, t: float, out: list[Piece]) -> list[Piece]:
        if self._fin_at is not None and self._next >= self._fin_at and not self.ended:
            self.ended = True
            out.append(End(self._next, t, False))
        return out
