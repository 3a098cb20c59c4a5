"""The TCP connections of a capture, as records: pure, no files, no sockets, no clocks.

`CaptureFlows` takes TCP segments in capture order (`packet()`), reassembles each direction
(`reassembly.Reassembler`), decodes it (`wire.streams.StreamDecoder`) and hands out `trace.Record`s in
time order (`drain()`).  It decides three things a capture does not say:

- Which connections are ours: a connection is ours from its first valid frame (sync, length
  and CRC right) in either direction, whatever its ports.  One that carries more than
  ``detect_limit`` bytes in a direction, or ends, without any valid frame is skipped with a
  note (`notes`); so is one without payload, unless one of its ports is a controller port
  (then its open/refused/close events are shown).
- Which side is the client: the sender of the SYN (or the receiver of the SYN-ACK).  Without
  a handshake in the capture (it started mid-stream): the side on a controller port (the
  profile's ports, and 7000) is the controller; else the sender of the first frame is the
  client if its command word is a request of the profile, the controller if it is a reply or
  a push; else the side on the lower port is the controller.  The open event says which rule
  decided.
- The time of a record: the capture time of the packet that completed it in order (as the
  receiving application would have read it).  A connection not yet known to be ours holds its
  records back, and everything later waits for it, so that the output stays in time order; a
  connection still undecided after ``max_hold`` seconds of capture time stops holding the
  others back (its records, if it turns out to be ours, then come late).

A direction that starts mid-stream gets a ``gap`` event with ``missing`` 0 before its first
bytes: what precedes the first sync belongs to a frame the capture did not see.  Offsets of
frames and errors are stream offsets (bytes since the first byte of the direction, gaps
included).
"""

from __future__ import annotations

import heapq
import ipaddress
from collections.abc import Callable, Iterable
from functools import partial
from typing import Any, Final

from ..protocol.catalog import Profile
from ..trace.records import ConnEvent, Direction, Item, Record, new_record
from ..wire.frame import DecodeError, Frame, PayloadError
from ..wire.streams import Fill, FrameCut, JsonCheck, StreamDecoder
from .reassembly import ACK, FIN, RST, SYN, Data, End, Gap, Piece, Reassembler

EXTRA_CONTROLLER_PORTS: Final = (7000,)  #: host service, same framing (wire-format.md)
_UNDECIDED, _OURS, _FOREIGN = 0, 1, 2
_SYN_FIN_RST: Final = SYN | FIN | RST
_C2S: Final = Direction.C2S  #: (an enum member read through its class costs ~0.1 us a time)
_S2C: Final = Direction.S2C

Endpoint = tuple[bytes, int]
#: (t, src, sport, dst, dport, seq, ack, flags, payload): a TCP segment as the capture reader hands it in
TimedSegment = tuple[float, bytes, int, bytes, int, int, int, int, bytes]
#: the native payload check, frame cutter and slot filler for the decoders (`wire.streams`), each None
#: without them
_Native = tuple[JsonCheck | None, FrameCut | None, Fill | None]


def endpoint_text(ep: Endpoint) -> str:
    addr = ipaddress.ip_address(ep[0])
    return f"[{addr}]:{ep[1]}" if addr.version == 6 else f"{addr}:{ep[1]}"


class _Side:
    """One direction of a connection: what the endpoint ``sender`` sent."""

    __slots__ = ("decoder", "got_data", "is_a", "max_payload", "native", "payload_bytes", "reasm", "sender")

    def __init__(self, sender: Endpoint, is_a: bool, max_payload: int, native: _Native) -> None:
        self.sender = sender
        self.is_a = is_a
        self.max_payload = max_payload
        self.native = native
        self.reasm = Reassembler()
        self.decoder = StreamDecoder(max_payload, certainly_json=native[0], cut_frames=native[1], fill=native[2])
        self.got_data = False
        self.payload_bytes = 0

    def restart(self, offset: int) -> None:
        """A new decoder after a gap, counting offsets from where the stream resumes."""
        json_check, cut, fill = self.native
        self.decoder = StreamDecoder(self.max_payload, offset, certainly_json=json_check, cut_frames=cut, fill=fill)


class _Conn:
    __slots__ = (
        "a",
        "b",
        "client_is_a",
        "decided_by",
        "ended",
        "first_t",
        "held",
        "number",
        "sides",
        "state",
        "syn_isn",
    )

    def __init__(self, a: Endpoint, b: Endpoint, t: float, max_payload: int, native: _Native) -> None:
        self.a, self.b = a, b
        self.sides = {a: _Side(a, True, max_payload, native), b: _Side(b, False, max_payload, native)}
        self.client_is_a: bool | None = None
        self.decided_by = ""
        self.state = _UNDECIDED
        self.first_t = t
        #: (t, side is a / None for the whole connection, item) waiting for the decision
        self.held: list[tuple[float, bool | None, Item]] = []
        self.number = 0  #: given when its first record is handed out
        self.ended = False
        self.syn_isn: int | None = None

    def describe(self) -> str:
        return f"{endpoint_text(self.a)} <-> {endpoint_text(self.b)}"


class CaptureFlows:
    """Segments in, records out (see the module docstring for the decisions it makes)."""

    def __init__(
        self,
        profile: Profile,
        *,
        detect_limit: int = 256 * 1024,
        max_hold: float = 10.0,
        certainly_json: JsonCheck | None = None,
        cut_frames: FrameCut | None = None,
        fill: Fill | None = None,
    ) -> None:
        self.profile = profile
        #: for the decoders (`wire.streams`: the native check, frame cutter and slot filler, from pcap)
        self.native: _Native = (certainly_json, cut_frames, fill)
        #: makes the records handed straight out (the native ``fill``: the same records, faster)
        self._new_record: Callable[[int, float, int, Direction | None, Item], Record] = (
            new_record if fill is None else partial(fill, Record)
        )
        #: the record class the native cutter makes records of (`StreamDecoder.feed_into`), with ``fill``
        self._made: type[Record] | None = None if fill is None or cut_frames is None else Record
        self.detect_limit = detect_limit
        self.max_hold = max_hold
        ports = profile.settings.get("ports") or {}
        self.controller_ports = frozenset(int(p) for p in ports.values()) | set(EXTRA_CONTROLLER_PORTS)
        self.notes: list[str] = []
        #: (src, sport, dst, dport) -> (connection, the sender's side, the receiver's side)
        self._conns: dict[tuple[bytes, int, bytes, int], tuple[_Conn, _Side, _Side]] = {}
        self._undecided: list[_Conn] = []
        self._heap: list[tuple[float, int, _Conn, bool | None, Item]] = []
        self._serial = 0
        self._out: list[Record] = []
        self._seq = 0
        self._numbers = 0
        self._now = 0.0

    # -- input -----------------------------------------------------------------------------

    def packets(
        self, batch: Iterable[TimedSegment | Any], other: Callable[[Any], TimedSegment | None] | None = None
    ) -> None:
        """`packet` for each segment of ``batch`` in order (a block of the file read by the capture
        reader), the common cases at once; an item that is not a segment (not 9 long) goes through
        ``other`` first (None: skip it)."""
        conns, general = self._conns, self.packet
        for segment in batch:
            if len(segment) != 9:
                segment = None if other is None else other(segment)
                if segment is None:
                    continue
            t, src, sport, dst, dport, seq, ack, flags, payload = segment
            entry = conns.get((src, sport, dst, dport))
            if entry is not None and not flags & _SYN_FIN_RST and not self._heap:
                conn, side, peer = entry
                if conn.state == _OURS and not conn.ended and side.reasm.started:
                    if not payload:
                        if peer.reasm.nothing_new(ack):
                            # a pure ACK on a connection of ours that acknowledges nothing new (half the
                            # packets of a link): what `packet` would do with it is nothing
                            self._now = t
                            continue
                    elif side.got_data and side.reasm.in_order(seq, len(payload)):
                        # the next bytes in order of a direction of ours, nothing held back anywhere: what
                        # `packet` does with them (a Data piece, decoded, its records straight out)
                        self._now = t
                        side.payload_bytes += len(payload)
                        if conn.number and not self._undecided and self._made is not None:
                            # nothing held back: the records go straight out (`_items`), the first of
                            # them made by the native cutter
                            direction = _C2S if side.is_a == conn.client_is_a else _S2C
                            out = self._out
                            before = len(out)
                            items = side.decoder.feed_into(
                                payload, out, (self._made, self._seq, t, conn.number, direction)
                            )
                            self._seq += len(out) - before
                        else:
                            items = side.decoder.feed(payload)
                        if items:
                            self._items(conn, side, t, items)
                        if flags & ACK and not peer.reasm.nothing_new(ack):
                            self._pieces(conn, peer, peer.reasm.acked(ack, t))
                        if self._heap:
                            self._release()
                        continue
            general(*segment)

    def packet(
        self, t: float, src: bytes, sport: int, dst: bytes, dport: int, seq: int, ack: int, flags: int, payload: bytes
    ) -> None:
        """One segment, the general path (`packets` takes the common cases at once, deciding the same)."""
        self._now = t
        entry = self._conns.get((src, sport, dst, dport))
        if flags & SYN and not flags & ACK and (entry is None or entry[0].ended or entry[0].syn_isn != seq):
            if entry is not None and not entry[0].ended:
                self._end(entry[0], t, "a new connection reused the addresses")
            entry = self._open((src, sport), (dst, dport), t)
            conn = entry[0]
            conn.client_is_a, conn.decided_by, conn.syn_isn = True, "SYN", seq
        elif entry is None:
            entry = self._open((src, sport), (dst, dport), t)
            if flags & SYN:  # SYN-ACK: the capture started during the handshake
                entry[0].client_is_a, entry[0].decided_by = False, "SYN-ACK"
        conn, side, other = entry
        if conn.ended or conn.state == _FOREIGN:
            return
        if flags & RST and not side.reasm.started and conn.client_is_a is not None and side.is_a != conn.client_is_a:
            # the controller side answers the SYN with a reset, before it ever sent anything
            self._hold(conn, t, None, ConnEvent("refused", f"{endpoint_text(side.sender)} answered the SYN with RST"))
            self._end(conn, t, "")
            return
        pieces = side.reasm.segment(seq, payload, flags, t)
        if pieces:
            self._pieces(conn, side, pieces)
        if flags & ACK and other.reasm.started:
            pieces = other.reasm.acked(ack, t)
            if pieces:
                self._pieces(conn, other, pieces)
        if flags & RST:
            self._pieces(conn, other, other.reasm.finish(t))
            self._end(conn, t, f"reset by {self._role(conn, side)}")
        elif side.reasm.ended and other.reasm.ended:
            self._end(conn, t, "closed")
        elif conn.state == _UNDECIDED:
            self._maybe_foreign(conn)
        if self._heap:
            self._release()

    def finish(self) -> None:
        """End of the capture: every connection delivers what it still holds."""
        for conn in list({id(e[0]): e[0] for e in self._conns.values()}.values()):
            if conn.ended or conn.state == _FOREIGN:
                continue
            for side in conn.sides.values():
                self._pieces(conn, side, side.reasm.finish(self._now))
                self._close_decoder(conn, side, self._now)
            self._decide_at_end(conn)
        self._undecided.clear()
        self._release()

    @property
    def ready(self) -> bool:
        """Records are waiting to be drained."""
        return bool(self._out)

    def drain(self) -> list[Record]:
        out, self._out = self._out, []
        return out

    # -- connections -----------------------------------------------------------------------

    def _open(self, s: Endpoint, d: Endpoint, t: float) -> tuple[_Conn, _Side, _Side]:
        conn = _Conn(s, d, t, self.profile.max_payload, self.native)
        a, b = conn.sides[s], conn.sides[d]
        entry = self._conns[(*s, *d)] = (conn, a, b)
        self._conns[(*d, *s)] = (conn, b, a)
        self._undecided.append(conn)
        self._hold(conn, t, None, ConnEvent("open", ""))  # detail filled in when handed out
        return entry

    def _end(self, conn: _Conn, t: float, detail: str) -> None:
        for side in conn.sides.values():
            self._close_decoder(conn, side, t)
        if detail:
            self._hold(conn, t, None, ConnEvent("close", detail))
        conn.ended = True
        if conn.state == _UNDECIDED:
            self._decide_at_end(conn)

    def _role(self, conn: _Conn, side: _Side) -> str:
        if conn.client_is_a is None:
            return endpoint_text(side.sender)
        return "client" if side.is_a == conn.client_is_a else "controller"

    # -- bytes to items --------------------------------------------------------------------

    def _pieces(self, conn: _Conn, side: _Side, pieces: Iterable[Piece]) -> None:
        for p in pieces:
            if isinstance(p, Data):
                if not side.got_data:
                    side.got_data = True
                    if side.reasm.midstream:
                        self._hold(conn, p.t, side.is_a, ConnEvent("gap", "capture starts mid-stream", 0))
                side.payload_bytes += len(p.data)
                self._items(conn, side, p.t, side.decoder.feed(p.data))
            elif isinstance(p, Gap):
                self._items(conn, side, p.t, side.decoder.close())
                self._hold(conn, p.t, side.is_a, ConnEvent("gap", "", p.missing))
                side.restart(p.offset + p.missing)
            elif isinstance(p, End):
                self._close_decoder(conn, side, p.t)
                if not p.reset:
                    self._hold(conn, p.t, side.is_a, ConnEvent("half_close", "FIN"))

    def _close_decoder(self, conn: _Conn, side: _Side, t: float) -> None:
        self._items(conn, side, t, side.decoder.close())

    def _items(self, conn: _Conn, side: _Side, t: float, items: list[Frame | DecodeError]) -> None:
        if not items:
            return
        if conn.state == _UNDECIDED:
            first = next((i for i in items if isinstance(i, Frame | PayloadError)), None)
            if first is not None:
                self._decide_ours(conn, side, first)
        if conn.state == _OURS and conn.number and not self._heap and not self._undecided:
            # nothing held back: straight out, in order (what `_push` and `_record` do, per item)
            direction = _C2S if side.is_a == conn.client_is_a else _S2C
            out, seq, number, make = self._out, self._seq, conn.number, self._new_record
            for item in items:
                out.append(make(seq, t, number, direction, item))
                seq += 1
            self._seq = seq
            return
        for item in items:
            self._hold(conn, t, side.is_a, item)

    # -- decisions -------------------------------------------------------------------------

    def _decide_ours(self, conn: _Conn, side: _Side, first: Frame | DecodeError) -> None:
        conn.state = _OURS
        self._undecided.remove(conn)
        if conn.client_is_a is None:
            conn.client_is_a, conn.decided_by = self._orient(conn, side, first)
        self._flush_held(conn)

    def _orient(self, conn: _Conn, side: _Side, first: Frame | DecodeError) -> tuple[bool, str]:
        a_ctl, b_ctl = conn.a[1] in self.controller_ports, conn.b[1] in self.controller_ports
        if a_ctl != b_ctl:
            return b_ctl, f"port {conn.b[1] if b_ctl else conn.a[1]}"
        command = first.command if isinstance(first, Frame | PayloadError) else -1
        spec = self.profile.get(command)
        if spec is not None:
            sender_is_client = spec.kind == "request"
            return side.is_a == sender_is_client, f"{spec.kind} {spec.hex}"
        if conn.a[1] != conn.b[1]:
            return conn.a[1] > conn.b[1], "lower port"
        return True, "first seen"

    def _maybe_foreign(self, conn: _Conn) -> None:
        if any(s.payload_bytes > self.detect_limit for s in conn.sides.values()):
            self._skip(conn)

    def _decide_at_end(self, conn: _Conn) -> None:
        if conn.state != _UNDECIDED:
            return
        payload = sum(s.payload_bytes for s in conn.sides.values())
        if payload == 0 and {conn.a[1], conn.b[1]} & self.controller_ports:
            conn.state = _OURS
            self._undecided.remove(conn)
            if conn.client_is_a is None:
                conn.client_is_a = conn.b[1] in self.controller_ports
                conn.decided_by = "port"
            self._flush_held(conn)
        else:
            self._skip(conn)

    def _skip(self, conn: _Conn) -> None:
        conn.state = _FOREIGN
        if conn in self._undecided:
            self._undecided.remove(conn)
        conn.held.clear()
        payload = sum(s.payload_bytes for s in conn.sides.values())
        why = "no payload" if payload == 0 else f"no frame of the protocol in {payload:,} bytes"
        self.notes.append(f"skipped TCP connection {conn.describe()}: {why}")
        for side in conn.sides.values():  # free the buffers
            side.reasm = Reassembler()
            side.decoder = StreamDecoder(0)

    # -- time order and numbering ----------------------------------------------------------

    def _hold(self, conn: _Conn, t: float, side_is_a: bool | None, item: Item) -> None:
        if conn.state == _UNDECIDED:
            conn.held.append((t, side_is_a, item))
        elif conn.state == _OURS:
            self._push(t, conn, side_is_a, item)

    def _flush_held(self, conn: _Conn) -> None:
        for t, side_is_a, item in conn.held:
            self._push(t, conn, side_is_a, item)
        conn.held.clear()

    def _push(self, t: float, conn: _Conn, side_is_a: bool | None, item: Item) -> None:
        if not self._heap and not self._undecided:  # nothing held back: straight out, in order
            self._out.append(self._record(t, conn, side_is_a, item))
            return
        heapq.heappush(self._heap, (t, self._serial, conn, side_is_a, item))
        self._serial += 1

    def _release(self) -> None:
        heap = self._heap
        if not heap:
            return
        limit = float("inf")
        for conn in self._undecided:
            if conn.held and self._now - conn.first_t <= self.max_hold:
                limit = min(limit, conn.held[0][0])
        while heap and heap[0][0] <= limit:
            t, _, conn, side_is_a, item = heapq.heappop(heap)
            self._out.append(self._record(t, conn, side_is_a, item))

    def _record(self, t: float, conn: _Conn, side_is_a: bool | None, item: Item) -> Record:
        if not conn.number:
            self._numbers += 1
            conn.number = self._numbers
        if isinstance(item, ConnEvent) and item.kind == "open":
            client, server = (conn.a, conn.b) if conn.client_is_a else (conn.b, conn.a)
            detail = f"{endpoint_text(client)} -> {endpoint_text(server)}"
            if conn.decided_by not in ("SYN", "SYN-ACK"):
                detail += f" (no handshake captured: controller side chosen by {conn.decided_by})"
            item = ConnEvent("open", detail)
        direction = None if side_is_a is None else (Direction.C2S if side_is_a == conn.client_is_a else Direction.S2C)
        self._seq += 1
        return new_record(self._seq - 1, t, conn.number, direction, item)
