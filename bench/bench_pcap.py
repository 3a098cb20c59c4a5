"""pcap / pcapng decoding speed on one core: packets/s through the whole path.

Target (issue: recorder): >= 100,000 packets/s.  The capture is generated here (Ethernet,
IPv4, TCP, packed with struct and written with scapy's raw writers): ``--conns`` connections
doing request/reply with frames of the protocol, each frame in its own segment, every data
segment followed by the peer's pure ACK, as on a real link.  Timed: `pcap.read_capture`, i.e.
scapy's raw reader, our header parsing, TCP reassembly, frame decoding with the JSON payload
check, records in time order.  Best of ``--repeat`` runs.

    python bench/bench_pcap.py [--packets N] [--conns N]
"""

from __future__ import annotations

import argparse
import struct
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from scapy.utils import RawPcapNgWriter, RawPcapWriter

from proto_probe.capture.pcap import read_capture
from proto_probe.protocol.catalog import load_profile
from proto_probe.wire.frame import encode

ETH = bytes.fromhex("0200000000020200000000010800")


_TCP = struct.Struct(">HHIIBBHHH")
_IP = struct.Struct(">BBHHHBBHII")


def packet(src: int, dst: int, sport: int, dport: int, seq: int, ack: int, flags: int, data: bytes) -> bytes:
    """An Ethernet/IPv4/TCP packet (sequence numbers wrap as TCP's do)."""
    tcp = _TCP.pack(sport, dport, seq & 0xFFFFFFFF, ack & 0xFFFFFFFF, 5 << 4, flags, 65535, 0, 0)
    ip = _IP.pack(0x45, 0, 40 + len(data), 0, 0x4000, 64, 6, 0, src, dst)
    return ETH + ip + tcp + data


def link_traffic(packets: int, conns: int) -> Iterator[bytes]:
    """The packets of ``conns`` connections doing request/reply, as on a real link: the handshakes,
    then rounds of a request, its ACK, the reply and its ACK on every connection, until at least
    ``packets`` packets."""
    req = encode(0x4807, b'{"robot":1,"conveyorID":1}')
    rep = encode(0x4808, b'{"robot":1,"conveyorID":1,"conveyor":{"encoderValue":72361.0,"speed":120.5}}')
    client, server = 0x0A000001, 0x0A000002
    state = [[1000 + i * 7919, 5000 + i * 104729] for i in range(conns)]
    n = 3 * conns
    for i in range(conns):  # handshakes
        c, s = state[i]
        yield packet(client, server, 40000 + i, 6001, c - 1, 0, 0x02, b"")
        yield packet(server, client, 6001, 40000 + i, s - 1, c, 0x12, b"")
        yield packet(client, server, 40000 + i, 6001, c, s, 0x10, b"")
    while n < packets:
        for i in range(conns):
            c, s = state[i]
            yield packet(client, server, 40000 + i, 6001, c, s, 0x18, req)
            c += len(req)
            yield packet(server, client, 6001, 40000 + i, s, c, 0x10, b"")
            yield packet(server, client, 6001, 40000 + i, s, c, 0x18, rep)
            s += len(rep)
            yield packet(client, server, 40000 + i, 6001, c, s, 0x10, b"")
            state[i] = [c, s]
        n += 4 * conns


def generate(path: Path, packets: int, conns: int, pcapng: bool) -> int:
    """A pcap or pcapng file of `link_traffic`, written with scapy's raw writers; returns the count."""
    writer = RawPcapNgWriter(str(path)) if pcapng else RawPcapWriter(str(path))
    writer.linktype = 1
    writer.write_header(None)
    t = 1765600000.0
    n = 0
    with writer:
        for data in link_traffic(packets, conns):
            t += 0.0001
            n += 1
            if pcapng:
                writer.write_packet(data, sec=t)
            else:
                writer.write_packet(data, sec=int(t), usec=int((t % 1) * 1e6))
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--packets", type=int, default=400_000)
    ap.add_argument("--conns", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    profile = load_profile()
    with tempfile.TemporaryDirectory() as tmp:
        for pcapng in (False, True):
            path = Path(tmp) / ("bench.pcapng" if pcapng else "bench.pcap")
            count = generate(path, args.packets, args.conns, pcapng)
            best = float("inf")
            records = 0
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                records = sum(1 for _ in read_capture(path, profile))
                best = min(best, time.perf_counter() - t0)
            rate = count / best
            verdict = "meets" if rate >= 100_000 else "MISSES"
            print(
                f"{path.suffix:8} {count:,} packets ({path.stat().st_size / 1e6:.1f} MB), {records:,} records: "
                f"{rate:,.0f} packets/s, {records / best:,.0f} records/s (target >= 100,000 packets/s: {verdict})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
