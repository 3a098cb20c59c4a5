"""Files from records: an MCAP recording (the recorder's McapWriter) and a pcap of the same
session built with scapy (IPv4/TCP segments with proper sequence numbers, handshake and FINs).

The pcap carries each record's exact wire bytes as one TCP segment at the record's time, so
reading it back (reassembly, decoding) must give the same frames and errors as the recording.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from scapy.layers.inet import IP, TCP
from scapy.layers.l2 import Ether
from scapy.packet import Packet
from scapy.utils import wrpcap

from proto_probe.protocol.catalog import Profile, load_profile
from proto_probe.recording.writer import McapWriter
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import DecodeError, Frame

CLIENT_IP, SERVER_IP = "10.0.0.1", "10.0.0.2"
SERVER_PORT = 6001


def write_mcap(records: Iterable[Record], path: Path, profile: Profile | None = None) -> Path:
    with McapWriter(path, profile or load_profile()) as writer:
        for record in records:
            writer.add(record)
    return path


class _TcpConn:
    def __init__(self, conn: int) -> None:
        self.client = (CLIENT_IP, 40000 + conn)
        self.server = (SERVER_IP, SERVER_PORT)
        self.seq = {Direction.C2S: 1000 * conn, Direction.S2C: 500000 + 1000 * conn}
        self.fin: set[Direction] = set()

    def packet(self, d: Direction, flags: str, data: bytes = b"") -> Packet:
        src, dst = (self.client, self.server) if d == Direction.C2S else (self.server, self.client)
        seq, ack = self.seq[d], self.seq[d.other]
        pkt = (
            Ether()
            / IP(src=src[0], dst=dst[0])
            / TCP(sport=src[1], dport=dst[1], flags=flags, seq=seq, ack=ack, window=65535)
        )
        if data:
            pkt = pkt / data
        self.seq[d] = (seq + len(data) + (1 if "S" in flags or "F" in flags else 0)) & 0xFFFFFFFF
        return pkt


def pcap_packets(records: Iterable[Record]) -> list[Packet]:
    conns: dict[int, _TcpConn] = {}
    out: list[Packet] = []

    def emit(pkt: Packet, t: float) -> None:
        pkt.time = t
        out.append(pkt)

    for r in records:
        tcp = conns.get(r.conn)
        if tcp is None:  # without an open record: a connection joined mid-stream, no handshake
            tcp = conns[r.conn] = _TcpConn(r.conn)
        item = r.item
        if isinstance(item, ConnEvent):
            if item.kind == "open":
                emit(tcp.packet(Direction.C2S, "S"), r.t)
                emit(tcp.packet(Direction.S2C, "SA"), r.t)
                emit(tcp.packet(Direction.C2S, "A"), r.t)
            elif item.kind == "half_close" and r.dir is not None and r.dir not in tcp.fin:
                tcp.fin.add(r.dir)
                emit(tcp.packet(r.dir, "FA"), r.t)
            elif item.kind == "close":
                for d in (Direction.C2S, Direction.S2C):
                    if d not in tcp.fin:
                        tcp.fin.add(d)
                        emit(tcp.packet(d, "FA"), r.t)
            elif item.kind == "gap" and r.dir is not None:
                tcp.seq[r.dir] = (tcp.seq[r.dir] + item.missing) & 0xFFFFFFFF  # bytes never captured
        elif isinstance(item, Frame | DecodeError):
            assert r.dir is not None
            emit(tcp.packet(r.dir, "PA", item.raw), r.t)
    return out


def write_pcap(records: Iterable[Record], path: Path) -> Path:
    wrpcap(str(path), pcap_packets(records))
    return path


def stream_of(records: list[Record], conn: int, direction: Direction) -> bytes:
    """One direction's bytes rebuilt from its recorded frames and errors (nothing may be missing)."""
    out = bytearray()
    for r in records:
        if r.conn == conn and r.dir == direction and isinstance(r.item, Frame | DecodeError):
            assert r.item.offset == len(out)
            out += r.item.raw
    return bytes(out)
