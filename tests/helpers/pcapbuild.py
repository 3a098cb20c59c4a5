"""Build real captures with scapy: TCP sessions segment by segment, on any link type."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scapy.layers.inet import IP, TCP
from scapy.layers.inet6 import IPv6
from scapy.layers.l2 import CookedLinux, CookedLinuxV2, Dot1Q, Ether, Loopback
from scapy.packet import Packet, Raw
from scapy.utils import RawPcapNgWriter, RawPcapWriter

T0 = 1765600000.0

#: link type name -> (wrap an IP packet in its link header, the pcap link type)
LINKS: dict[str, tuple[Callable[[Packet], Packet], int]] = {
    "ethernet": (lambda ip: Ether(src="02:00:00:00:00:01", dst="02:00:00:00:00:02") / ip, 1),
    "vlan": (lambda ip: Ether(src="02:00:00:00:00:01", dst="02:00:00:00:00:02") / Dot1Q(vlan=100) / ip, 1),
    "sll": (
        lambda ip: CookedLinux(pkttype=0, lladdrtype=1, lladdrlen=6, src=b"\x02\0\0\0\0\1\0\0", proto=_proto(ip)) / ip,
        113,
    ),
    "sll2": (lambda ip: CookedLinuxV2(proto=_proto(ip), ifindex=2, lladdrtype=1, lladdrlen=6) / ip, 276),
    "raw": (lambda ip: ip, 101),
    "loopback": (lambda ip: Loopback(type=2 if ip.version == 4 else 24) / ip, 0),
}


def _proto(ip: Packet) -> int:
    return 0x0800 if ip.version == 4 else 0x86DD


@dataclass
class Side:
    addr: str
    port: int
    isn: int
    sent: int = 0  #: payload bytes sent so far (after the SYN)

    @property
    def next_seq(self) -> int:
        return (self.isn + 1 + self.sent) & 0xFFFFFFFF


@dataclass
class Session:
    """One TCP connection, written packet by packet; ``c`` is the client, ``s`` the controller."""

    client: tuple[str, int] = ("10.0.0.1", 40000)
    server: tuple[str, int] = ("10.0.0.2", 6001)
    isn_c: int = 1000
    isn_s: int = 500_000
    t: float = T0
    step: float = 0.001
    packets: list[Packet] = field(default_factory=list)
    capture: Capture | None = None

    def __post_init__(self) -> None:
        self.c = Side(*self.client, self.isn_c)
        self.s = Side(*self.server, self.isn_s)

    def _ip(self, src: Side, dst: Side) -> Packet:
        if ":" in src.addr:
            return IPv6(src=src.addr, dst=dst.addr)
        return IP(src=src.addr, dst=dst.addr)

    def packet(
        self,
        src: Side,
        dst: Side,
        flags: str,
        data: bytes = b"",
        *,
        seq: int | None = None,
        ack: int | None = None,
        keep: bool = True,
    ) -> Packet:
        seq = src.next_seq if seq is None else seq
        ack = dst.next_seq if ack is None else ack
        pkt = self._ip(src, dst) / TCP(sport=src.port, dport=dst.port, seq=seq, ack=ack, flags=flags)
        if data:
            pkt = pkt / Raw(data)
        self.t += self.step
        pkt.time = self.t
        if keep:
            (self.capture.packets if self.capture is not None else self.packets).append(pkt)
        return pkt

    def handshake(self) -> Session:
        self.packet(self.c, self.s, "S", seq=self.c.isn, ack=0)
        self.packet(self.s, self.c, "SA", seq=self.s.isn)
        self.packet(self.c, self.s, "A")
        return self

    def send(self, side: Side, data: bytes, *, lost: bool = False) -> Packet:
        """One data segment; ``lost``: advance the sequence but keep it out of the capture."""
        other = self.s if side is self.c else self.c
        pkt = self.packet(side, other, "PA", data, keep=not lost)
        side.sent += len(data)
        return pkt

    def ack(self, side: Side) -> Packet:
        other = self.s if side is self.c else self.c
        return self.packet(side, other, "A")

    def fin(self, side: Side) -> None:
        other = self.s if side is self.c else self.c
        self.packet(side, other, "FA")
        side.sent += 1  # the FIN takes a sequence number

    def rst(self, side: Side) -> None:
        other = self.s if side is self.c else self.c
        self.packet(side, other, "R", ack=0)


@dataclass
class Capture:
    """Packets of several sessions in capture order."""

    packets: list[Packet] = field(default_factory=list)

    def session(self, **kw: Any) -> Session:
        return Session(capture=self, **kw)

    def write(self, path: Path, link: str = "ethernet", *, pcapng: bool = False) -> Path:
        return write(path, self.packets, link, pcapng=pcapng)


def write(path: Path, packets: list[Packet], link: str = "ethernet", *, pcapng: bool = False) -> Path:
    """Write the packets with the link header of ``link``, as pcap or pcapng."""
    wrap, linktype = LINKS[link]
    writer: Any = RawPcapNgWriter(str(path)) if pcapng else RawPcapWriter(str(path))
    writer.linktype = linktype  # set, not passed: the constructor ignores 0 (BSD loopback)
    writer.write_header(None)
    with writer:
        for p in packets:
            t = float(p.time)
            if pcapng:  # the pcapng writer takes the time as one float
                writer.write_packet(bytes(wrap(p)), sec=t)
            else:
                writer.write_packet(bytes(wrap(p)), sec=int(t), usec=round((t - int(t)) * 1e6))
    return path
