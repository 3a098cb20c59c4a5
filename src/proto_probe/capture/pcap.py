"""tcpdump / Wireshark captures (.pcap, .pcapng) as records.

scapy's raw readers (`RawPcapReader`, `RawPcapNgReader`) deliver each packet's bytes, time and
link type; the link, IP and TCP headers are parsed here with `struct`, because dissecting every
packet with scapy's layers is far slower (docs/performance.md).  `flows.CaptureFlows` turns the TCP
segments into records.

Link types: Ethernet (with 802.1Q / QinQ tags), Linux cooked capture v1 (SLL) and v2 (SLL2),
raw IP (LINKTYPE_RAW and the old DLT 12/14 values, LINKTYPE_IPV4/IPV6), BSD loopback (NULL,
host byte order) and OpenBSD loopback (LOOP).  IPv4 and IPv6 (extension headers skipped).
IP fragments are not reassembled (TCP on the protocol's links does not fragment): they are
counted and noted.  TCP checksums are not checked: captures on the sending host carry
unfinished checksums (offloading).

With the native module, a classic (uncompressed) pcap file is read here in 128 KiB blocks (`_BLOCK`) and its
records scanned in C (``pcap_scan``: Ethernet / IPv4 / TCP segments straight out, any other packet
handed to `tcp_segment`); a record the scan does not take (cut off, empty, or longer than it reads)
hands the rest of the file to the scapy reader, from that record on.  Both paths give the same records
(tests/capture/test_pcap_native.py).  In a pcapng file (not gzipped), scapy's reader reads the
section header, interface descriptions and every other block, and the native ``pcapng_scan`` the
runs of plain Enhanced Packet Blocks between them (no options, lengths consistent, a described
interface: what a capture is mostly made of), 128 KiB at a time; both give the same records too.
"""

from __future__ import annotations

import io
import logging
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Final, Literal

from ..errors import InputError, UsageError
from ..native import NATIVE, cut_frames, fill, json_valid
from ..protocol.catalog import Profile
from ..trace.records import Record
from .flows import CaptureFlows, TimedSegment

log = logging.getLogger("proto_probe")

LINKTYPE_NULL: Final = 0
LINKTYPE_ETHERNET: Final = 1
LINKTYPE_RAW: Final = 101
LINKTYPE_LOOP: Final = 108
LINKTYPE_LINUX_SLL: Final = 113
LINKTYPE_IPV4: Final = 228
LINKTYPE_IPV6: Final = 229
LINKTYPE_LINUX_SLL2: Final = 276
_RAW_IP: Final = frozenset({LINKTYPE_RAW, 12, 14, LINKTYPE_IPV4, LINKTYPE_IPV6})
_LOOPBACK: Final = frozenset({LINKTYPE_NULL, LINKTYPE_LOOP})
SUPPORTED_LINKTYPES: Final = (
    frozenset({LINKTYPE_ETHERNET, LINKTYPE_LINUX_SLL, LINKTYPE_LINUX_SLL2}) | _RAW_IP | _LOOPBACK
)

ETH_IPV4: Final = 0x0800
ETH_IPV6: Final = 0x86DD
_VLAN: Final = frozenset({0x8100, 0x88A8, 0x9100})
_ETH_IP: Final = frozenset({b"\x08\x00", b"\x86\xdd"})
_IPV6_EXT: Final = frozenset({0, 43, 60})  #: hop-by-hop, routing, destination options
_IPV6_FRAGMENT: Final = 44
_IPV6_AH: Final = 51
TCP: Final = 6
MAX_PACKET: Final = 1 << 18  #: read whole packets (scapy's default cuts at 65535; loopback goes beyond)
#: bytes read at a time by the native scan: a block's records (a few thousand) are checked or written
#: while the objects the scan and the flows made of them are still in the CPU's cache (1 MiB blocks
#: cost `check` ~13 % more, `decode` ~4 %: docs/performance.md)
_BLOCK: Final = 1 << 17
_PCAP_ENDIAN: Final = {b"\xa1\xb2\xc3\xd4": (True, False), b"\xd4\xc3\xb2\xa1": (False, False)} | {
    b"\xa1\xb2\x3c\x4d": (True, True),
    b"\x4d\x3c\xb2\xa1": (False, True),
}  #: classic pcap magic -> (big endian, nanoseconds)

PCAP_MAX_CAPLEN: Final = 4 * 65535  #: the longest record the native scan takes (what scapy reads in one go)
PcapScan = Callable[[bytes, int, bool, bool, int, list[tuple[Any, ...]]], int]
#: the native record scan, None without the module (tests set it to None to compare the paths)
pcap_scan: PcapScan | None = None if NATIVE is None else NATIVE.pcap_scan
PcapngScan = Callable[[bytes, int, bool, list[tuple[int, int]], list[tuple[Any, ...]]], int]
#: the native scan of plain pcapng packet blocks, None without the module (tests set it to None to compare)
pcapng_scan: PcapngScan | None = None if NATIVE is None else NATIVE.pcapng_scan

MAX_BLOCK: Final = 16 << 20  #: bytes of one pcapng block (or read) believed: a longer one is damage, not read
MAX_EMPTY_RUN: Final = 64  #: packets of no bytes in a row believed (zeros read as pcap records are such a run)

_U16 = struct.Struct(">H")
_IPV4 = struct.Struct(">BxHxxHxB")  # version/ihl, total length, flags/fragment, protocol
_IPV6 = struct.Struct(">4xHB")  # payload length, next header
_TCP = struct.Struct(">HHIIBB")  # ports, seq, ack, data offset, flags


class Stats:
    """What the packet parser skipped, for the end-of-file note."""

    __slots__ = ("fragments", "non_tcp", "packets", "unsupported_link")

    def __init__(self) -> None:
        self.packets = 0
        self.non_tcp = 0
        self.fragments = 0
        self.unsupported_link: set[int] = set()


Segment = tuple[bytes, int, bytes, int, int, int, int, bytes]


def ip_offset(linktype: int, data: bytes) -> int:
    """Where the IP header starts in a packet of ``linktype``; -1 when it carries no IP."""
    if linktype == LINKTYPE_ETHERNET:
        off = 12
        if len(data) < 14:
            return -1
        ethertype = _U16.unpack_from(data, off)[0]
        while ethertype in _VLAN and len(data) >= off + 6:
            off += 4
            ethertype = _U16.unpack_from(data, off)[0]
        return off + 2 if ethertype in (ETH_IPV4, ETH_IPV6) else -1
    if linktype in _RAW_IP:
        return 0
    if linktype == LINKTYPE_LINUX_SLL:
        return 16 if len(data) >= 16 and _U16.unpack_from(data, 14)[0] in (ETH_IPV4, ETH_IPV6) else -1
    if linktype == LINKTYPE_LINUX_SLL2:
        return 20 if len(data) >= 20 and _U16.unpack_from(data, 0)[0] in (ETH_IPV4, ETH_IPV6) else -1
    if linktype in _LOOPBACK:
        # the 4-byte address family is in host byte order (NULL) or network order (LOOP), and
        # its IPv6 value differs between systems: the IP version nibble says it all
        return 4
    return -1


def tcp_segment(linktype: int, data: bytes, stats: Stats) -> Segment | None:
    """(src, sport, dst, dport, seq, ack, flags, payload) of a TCP packet, else None."""
    if linktype == LINKTYPE_ETHERNET and len(data) >= 14 and data[12:14] in _ETH_IP:
        off = 14  # the common case, without the call
    else:
        off = ip_offset(linktype, data)
    if off < 0 or len(data) < off + 20:
        stats.non_tcp += 1
        return None
    version = data[off] >> 4
    if version == 4:
        vihl, total, frag, proto = _IPV4.unpack_from(data, off)
        if proto != TCP:
            stats.non_tcp += 1
            return None
        if frag & 0x3FFF:  # more-fragments flag or a fragment offset
            stats.fragments += 1
            return None
        src, dst = data[off + 12 : off + 16], data[off + 16 : off + 20]
        end = off + total if total else len(data)
        off += (vihl & 0x0F) * 4
    elif version == 6:
        if len(data) < off + 40:
            stats.non_tcp += 1
            return None
        plen, nxt = _IPV6.unpack_from(data, off)
        src, dst = data[off + 8 : off + 24], data[off + 24 : off + 40]
        end = off + 40 + plen if plen else len(data)  # 0: jumbogram, take what was captured
        off += 40
        while nxt in _IPV6_EXT or nxt == _IPV6_AH:
            if len(data) < off + 2:
                stats.non_tcp += 1
                return None
            size = (data[off + 1] + 2) * 4 if nxt == _IPV6_AH else (data[off + 1] + 1) * 8
            nxt = data[off]
            off += size
        if nxt == _IPV6_FRAGMENT:
            stats.fragments += 1
            return None
        if nxt != TCP:
            stats.non_tcp += 1
            return None
    else:
        stats.non_tcp += 1
        return None
    if len(data) < off + 20:
        stats.non_tcp += 1
        return None
    sport, dport, seq, ack, doff, flags = _TCP.unpack_from(data, off)
    return src, sport, dst, dport, seq, ack, flags, data[off + (doff >> 4) * 4 : end]


class _Bounded:
    """A capture's stream (scapy's reader's ``f``) whose reads are bounded: scapy reads a pcapng block
    whole, as long as it claims (4 GiB: allocated at once, or inflated whole from a gzip bomb)."""

    def __init__(self, stream: Any, path: Path) -> None:
        self._stream, self._path = stream, path

    def read(self, n: int = -1) -> bytes:
        if n < 0 or n > MAX_BLOCK:
            raise InputError(f"cannot read capture {self._path}: a block of {n} bytes: expected at most {MAX_BLOCK}")
        data: bytes = self._stream.read(n)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _packets(path: Path, start: int = 0, last_t: float = 0.0) -> Iterator[list[tuple[Any, ...]]]:
    """Batches of packets: (time, link type, bytes) of each, or, for plain pcapng packet blocks read by
    the native scan, its segment tuples; a cut-off last packet ends the file with a warning.
    ``start``: the file offset of a record of a classic pcap file to begin at (``last_t``: the time of the
    record before it), where the native scan stopped.
    A block longer than `MAX_BLOCK` or a run of more than `MAX_EMPTY_RUN` empty packets is damage:
    an `InputError` (one line, exit 2) after what was read."""
    from scapy.error import Scapy_Exception
    from scapy.utils import RawPcapNgReader, RawPcapReader

    said: list[str] = []  # scapy's warnings, kept from its own stderr line: ours says it in one
    scapy_log = logging.getLogger("scapy.runtime")
    quiet = _Said(said)
    # first, before scapy's own filter, which renames a warning repeated within 5 s ("more ...") and then
    # drops it: the one line we write says what scapy said, however many files a process reads
    scapy_log.filters.insert(0, quiet)
    try:
        try:
            reader: Any = RawPcapReader(str(path))  # picks the pcapng reader by the magic bytes
        except (Scapy_Exception, OSError, EOFError) as exc:
            raise UsageError(f"cannot read capture {path}: {exc}") from None
        said.clear()
        yield from _read(path, reader, isinstance(reader, RawPcapNgReader), said, start, last_t)
    finally:
        scapy_log.removeFilter(quiet)


class _Said(logging.Filter):
    """Keeps scapy's warnings in a list instead of letting them print."""

    def __init__(self, said: list[str]) -> None:
        super().__init__()
        self.said = said

    def filter(self, record: logging.LogRecord) -> bool:
        self.said.append(record.getMessage())
        return False


def _plain_blocks(reader: Any, scan: PcapngScan) -> list[tuple[Any, ...]]:
    """The packets of the plain Enhanced Packet Blocks at the reader's position, scanned natively from
    up to `_BLOCK` bytes (`pcapng_scan`: segment tuples, or (t, link type, bytes)); the stream is left
    after them, at the first block the scan did not take (scapy's reader reads that one)."""
    stream = reader.f._stream  # the file under `_Bounded`
    at = stream.tell()
    data = stream.read(_BLOCK)
    out: list[tuple[Any, ...]] = []
    interfaces = [(i[0], i[2]["tsresol"]) for i in reader.interfaces]
    pos = scan(data, 0, reader.endian == ">", interfaces, out)
    stream.seek(at + pos)
    return out


def _read(
    path: Path, reader: Any, pcapng: bool, said: list[str], start: int, last_t: float
) -> Iterator[list[tuple[Any, ...]]]:
    with reader:
        scan = None
        if pcapng:
            if pcapng_scan is not None and isinstance(reader.f, io.BufferedReader):
                scan = pcapng_scan  # a plain file (not gzip): its plain packet blocks are scanned natively
            reader.f = _Bounded(reader.f, path)
        empty = 0
        scale = 1e-9 if getattr(reader, "nano", False) else 1e-6
        linktype = getattr(reader, "linktype", LINKTYPE_ETHERNET)
        if start:
            reader.f.seek(start)
        while True:
            if scan is not None:
                batch = _plain_blocks(reader, scan)
                if batch:
                    empty = 0
                    last_t = batch[-1][0]
                    yield batch
                    continue
            try:
                data, meta = reader._read_packet(MAX_PACKET)
            except EOFError:
                if said:  # scapy ends a file it cannot read further with an EOFError and a warning
                    log.warning(
                        "warning: %s: capture unreadable after %.6f (%s); decoded up to there", path, last_t, said[-1]
                    )
                return
            except InputError:
                raise
            except Exception as exc:  # a malformed block in the middle: stop there, keep what was read
                log.warning("warning: %s: capture unreadable after %.6f (%s); decoded up to there", path, last_t, exc)
                return
            if data:
                empty = 0
            else:
                empty += 1
                if empty > MAX_EMPTY_RUN:
                    raise InputError(f"cannot read capture {path}: more than {MAX_EMPTY_RUN} empty packets in a row")
            said.clear()
            if pcapng:
                if meta.tshigh is not None:
                    last_t = ((meta.tshigh << 32) | meta.tslow) / meta.tsresol
                yield [(last_t, meta.linktype, data)]
            else:
                if len(data) < meta.caplen:
                    log.warning(
                        "warning: %s: capture ends inside a packet (file cut off?); decoded up to %.6f", path, last_t
                    )
                    return
                last_t = meta.sec + meta.usec * scale
                yield [(last_t, linktype, data)]


def _scanned(path: Path) -> Iterator[list[tuple[Any, ...]]] | None:
    """Batches of a classic pcap file's records by the native scan: segment tuples ``(t, src, ...)`` and
    ``(t, link type, bytes)`` of other packets; None when the scan does not apply (no native module,
    pcapng, gzip, not a whole pcap header)."""
    if pcap_scan is None:
        return None
    try:
        with path.open("rb") as f:
            head = f.read(24)
    except OSError:
        return None  # the scapy reader says why
    if len(head) < 24 or head[:4] not in _PCAP_ENDIAN:
        return None
    big, nano = _PCAP_ENDIAN[head[:4]]
    linktype = int.from_bytes(head[20:24], "big" if big else "little")
    return _scan_batches(path, pcap_scan, big, nano, linktype)


def _scan_batches(path: Path, scan: PcapScan, big: bool, nano: bool, linktype: int) -> Iterator[list[tuple[Any, ...]]]:
    offset = 24  # of buf in the file
    buf = b""
    last_t = 0.0
    order: Literal["big", "little"] = "big" if big else "little"
    with path.open("rb") as f:
        f.seek(offset)
        while True:
            block = f.read(_BLOCK)
            buf = buf + block if buf else block
            out: list[tuple[Any, ...]] = []
            pos = scan(buf, 0, big, nano, linktype, out)
            if out:
                last_t = out[-1][0]
                yield out
            offset += pos
            buf = buf[pos:]
            if not block or (len(buf) >= 16 and not 0 < int.from_bytes(buf[8:12], order) <= PCAP_MAX_CAPLEN):
                break  # the end, or a record the scan does not take (empty, or too long)
    if buf:  # a cut-off or over-long record: the Python reader from there on, with its warnings
        yield from _packets(path, offset, last_t)


def read_capture(path: str | Path, profile: Profile) -> Iterator[Record]:
    """Every record of the protocol's connections in a .pcap / .pcapng file, in time order."""
    path = Path(path)
    flows = CaptureFlows(
        profile,
        certainly_json=json_valid,
        cut_frames=cut_frames,
        fill=fill,
    )
    stats = Stats()

    def segment(item: tuple[float, int, bytes]) -> TimedSegment | None:
        """A packet the native scan left whole (t, link type, bytes): its TCP segment, if it is one."""
        t, linktype, data = item
        if linktype not in SUPPORTED_LINKTYPES:
            stats.unsupported_link.add(linktype)
            return None
        seg = tcp_segment(linktype, data, stats)
        return None if seg is None else (t, *seg)

    batches = _scanned(path)
    if batches is None:
        batches = _packets(path)
    for batch in batches:
        stats.packets += len(batch)
        flows.packets(batch, segment)  # the native scan's segments (9 long) as they are, the others parsed
        if flows.ready:  # a batch's records at once (a block of the file read by the native scan)
            yield from flows.drain()
    flows.finish()
    yield from flows.drain()
    for note in flows.notes:
        log.warning("note: %s: %s", path, note)
    if stats.unsupported_link:
        kinds = ", ".join(str(k) for k in sorted(stats.unsupported_link))
        log.warning("note: %s: packets of unsupported link type(s) %s skipped", path, kinds)
    if stats.fragments:
        log.warning("note: %s: %d IP fragments skipped (not reassembled)", path, stats.fragments)
