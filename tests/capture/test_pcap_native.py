"""The native pcap record scan (`_native.pcap_scan`) against the Python path it stands in for.

- for any packet bytes, the scan's segment tuple is `tcp_segment`'s, with the reader's time; a
  packet it leaves to Python comes back whole;
- a classic pcap read with the scan gives the records, and the warnings, of the scapy reader:
  random sessions (lost, reordered and retransmitted segments, several connections, VLAN and
  IPv6 packets among them, bytes that form no frame), a file cut inside a record, a record longer
  than the scan takes, big- and little-endian, micro- and nanosecond files.
"""

from __future__ import annotations

import logging
import os
import random
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scapy.layers.inet import IP, TCP
from scapy.layers.l2 import Ether

from proto_probe.capture import pcap
from proto_probe.capture.pcap import PCAP_MAX_CAPLEN, Stats, read_capture, tcp_segment
from proto_probe.native import NATIVE
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import record_json
from proto_probe.wire.frame import encode
from tests.helpers.pcapbuild import Capture

if os.environ.get("CI"):
    assert NATIVE is not None, "the native fast path was not built"
pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")

PROFILE = load_profile()
FRAMES = [
    encode(0x4802, b'{"robot":1,"conveyorID":1}'),
    encode(0x4803, b'{"robot":1,"conveyorID":1,"conveyor":{"encoderValue":72361.0}}'),
    encode(0x7266, b'{"time":1765600000000}'),
    encode(0x4815),
    encode(0x4803, b'{"robot":1,"x":1e400,"s":"\\u00e9"}'),
    b"garbage",
]


def _both(
    path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture, scan_name: str = "pcap_scan"
) -> tuple[Any, Any]:
    """(rows, warnings) of ``path`` read with the native scan (``scan_name``: the classic pcap one, or
    ``pcapng_scan``), then with the scapy reader alone."""
    out = []
    for scan in (getattr(pcap, scan_name), None):
        monkeypatch.setattr(pcap, scan_name, scan)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="proto_probe"):
            rows = [record_json(r, PROFILE) for r in read_capture(path, PROFILE)]
        out.append((rows, [r.getMessage() for r in caplog.records if r.name == "proto_probe"]))
    monkeypatch.undo()
    return out[0], out[1]


def _random_capture(rng: random.Random, acks: float = 1.0) -> Capture:
    """Sessions of random frames; each data segment is followed by the peer's pure ACK with
    probability ``acks`` (else the peer's next data segment acknowledges it)."""
    cap = Capture()
    for i in range(rng.randint(1, 3)):
        s = cap.session(
            client=(f"10.0.0.{i + 1}", 40000 + i), isn_c=rng.randrange(1 << 32), isn_s=rng.randrange(1 << 32)
        )
        if rng.random() < 0.8:
            s.handshake()
        for _ in range(rng.randint(1, 12)):
            side = s.c if rng.random() < 0.5 else s.s
            data = b"".join(rng.choice(FRAMES) for _ in range(rng.randint(1, 3)))
            cut = rng.randint(1, len(data))
            lost = rng.random() < 0.1
            pkt = s.send(side, data[:cut], lost=lost)
            if rng.random() < 0.1:  # a retransmission
                cap.packets.append(pkt.copy())
            if cut < len(data):
                s.send(side, data[cut:])
            if rng.random() < acks:
                s.ack(s.s if side is s.c else s.c)
        if rng.random() < 0.5:
            s.fin(s.c)
            s.fin(s.s)
    if rng.random() < 0.3:  # reorder two neighbours
        j = rng.randrange(max(1, len(cap.packets) - 1))
        cap.packets[j : j + 2] = cap.packets[j : j + 2][::-1]
    return cap


@pytest.mark.parametrize("seed", range(12))
def test_random_captures_read_the_same(
    seed: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    rng = random.Random(seed)
    link = ("ethernet", "ethernet", "vlan", "raw")[seed % 4]
    path = _random_capture(rng).write(tmp_path / "c.pcap", link)
    native, python = _both(path, monkeypatch, caplog)
    assert native == python
    assert native[0]  # the capture held records


@pytest.mark.parametrize("block", [1, 97, 1500])
@pytest.mark.parametrize("kind", ["pcap", "pcapng"])
def test_records_across_the_scans_blocks_read_the_same(
    block: int, kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """The scan reads `pcap._BLOCK` bytes at a time: records cut by a block's end (every one, with
    blocks this small) read as with one block of the whole file, and as the scapy reader reads them."""
    rng = random.Random(block)
    cap = _random_capture(rng)
    path = cap.write(tmp_path / f"c.{kind}", "ethernet", pcapng=kind == "pcapng")
    whole = [record_json(r, PROFILE) for r in read_capture(path, PROFILE)]
    monkeypatch.setattr(pcap, "_BLOCK", block)
    native, python = _both(path, monkeypatch, caplog, "pcap_scan" if kind == "pcap" else "pcapng_scan")
    assert native == python
    assert native[0] == whole and whole


@pytest.mark.parametrize("empties", [3, 65, 200])
def test_empty_records_are_read_as_the_python_reader_reads_them(
    empties: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An empty record is left to the Python reader, which counts a run of more than 64 as damage:
    both paths give the same records, or the same one-line error (the native scan once took any run)."""
    from proto_probe.errors import InputError

    path = _random_capture(random.Random(empties)).write(tmp_path / "c.pcap", "ethernet")
    data = path.read_bytes()
    first_end = 24 + 16 + struct.unpack_from("<I", data, 24 + 8)[0]
    empty = struct.pack("<IIII", *struct.unpack_from("<II", data, 24), 0, 0)
    path.write_bytes(data[:first_end] + empty * empties + data[first_end:])
    results: list[Any] = []
    for scan in (pcap.pcap_scan, None):
        monkeypatch.setattr(pcap, "pcap_scan", scan)
        try:
            results.append([record_json(r, PROFILE) for r in read_capture(path, PROFILE)])
        except InputError as exc:
            results.append(str(exc))
    assert results[0] == results[1]
    assert (empties > 64) == isinstance(results[0], str)


def _rewrite(path: Path, *, big: bool, nano: bool) -> Path:
    """The same little-endian microsecond pcap in another byte order / time resolution."""
    data = path.read_bytes()
    order = ">" if big else "<"
    magic = 0xA1B23C4D if nano else 0xA1B2C3D4
    out = [struct.pack(order + "IHHiIII", magic, *struct.unpack_from("<HHiIII", data, 4))]
    pos = 24
    while pos < len(data):
        sec, usec, caplen, wirelen = struct.unpack_from("<IIII", data, pos)
        out.append(struct.pack(order + "IIII", sec, usec * 1000 if nano else usec, caplen, wirelen))
        out.append(data[pos + 16 : pos + 16 + caplen])
        pos += 16 + caplen
    path.write_bytes(b"".join(out))
    return path


@pytest.mark.parametrize(("big", "nano"), [(True, False), (False, True), (True, True)])
def test_byte_orders_and_resolutions_read_the_same(
    big: bool, nano: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    path = _rewrite(_random_capture(random.Random(7)).write(tmp_path / "c.pcap"), big=big, nano=nano)
    native, python = _both(path, monkeypatch, caplog)
    assert native == python and native[0]


def test_a_file_cut_inside_a_record_warns_the_same(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    whole = _random_capture(random.Random(3)).write(tmp_path / "c.pcap").read_bytes()
    for cut in (len(whole) - 1, len(whole) - 20, len(whole) - 70, 24 + 8):
        path = tmp_path / f"cut{cut}.pcap"
        path.write_bytes(whole[:cut])
        native, python = _both(path, monkeypatch, caplog)
        assert native == python


def test_a_record_longer_than_the_scan_takes_hands_over_to_the_python_reader(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    path = _random_capture(random.Random(5)).write(tmp_path / "c.pcap")
    data = path.read_bytes()
    size = PCAP_MAX_CAPLEN + 1
    huge = struct.pack("<IIII", 1765600100, 0, size, size) + b"\0" * size
    first = 24 + 16 + struct.unpack_from("<I", data, 24 + 8)[0]  # after the first record
    for where in (first, len(data)):
        path.write_bytes(data[:where] + huge + data[where:])
        native, python = _both(path, monkeypatch, caplog)
        assert native == python
        assert any("ends inside a packet" in w for w in native[1])


packet_bytes = st.builds(
    lambda eth, vihl, total, frag, proto, doff, flags, tail: (
        eth
        + bytes([vihl, 0])
        + struct.pack(">HHHBBH", total, 0, frag, 64, proto, 0)
        + bytes(range(10, 18))
        + struct.pack(">HHIIBBHHH", 40000, 6001, 1 << 31, 7, doff, flags, 1, 0, 0)
        + tail
    ),
    st.sampled_from([bytes(12) + b"\x08\x00", bytes(12) + b"\x86\xdd", bytes(12) + b"\x81\x00", b""]),
    st.sampled_from([0x45, 0x46, 0x44, 0x40, 0x4F, 0x65, 0x35]),
    st.integers(0, 0xFFFF) | st.sampled_from([0, 40, 50, 60]),
    st.sampled_from([0, 0x4000, 0x2000, 0x0001, 0x1FFF]),
    st.sampled_from([6, 17]),
    st.sampled_from([0x50, 0x60, 0xF0, 0x00]),
    st.integers(0, 255),
    st.binary(max_size=80),
)


@settings(max_examples=300, deadline=None)
@given(packet=packet_bytes, cut=st.integers(0, 200), sec=st.integers(0, 0xFFFFFFFF), usec=st.integers(0, 999_999))
def test_the_scan_makes_tcp_segments_segment(packet: bytes, cut: int, sec: int, usec: int) -> None:
    assert NATIVE is not None
    packet = packet[:cut] if cut < len(packet) else packet
    record = struct.pack("<IIII", sec, usec, len(packet), len(packet)) + packet
    out: list[tuple[Any, ...]] = []
    if not packet:  # an empty record is left to the Python reader (it counts a run of them as damage)
        assert NATIVE.pcap_scan(record, 0, False, False, 1, out) == 0 and out == []
        return
    assert NATIVE.pcap_scan(record, 0, False, False, 1, out) == len(record)
    (item,) = out
    t = sec + usec * 1e-6
    if len(item) == 9:
        assert item == (t, *(tcp_segment(1, packet, Stats()) or ()))
    else:
        assert item == (t, 1, packet)


def test_the_scan_stops_before_a_record_it_does_not_hold_whole() -> None:
    assert NATIVE is not None
    rec = struct.pack("<IIII", 1, 2, 3, 3) + b"abc"
    out: list[tuple[Any, ...]] = []
    assert NATIVE.pcap_scan(rec + rec[:-1], 0, False, False, 1, out) == len(rec)
    assert out == [(1 + 2e-6, 1, b"abc")]
    assert NATIVE.pcap_scan(rec[:15], 0, False, False, 1, out) == 0
    with pytest.raises(ValueError, match="pos out of range"):
        NATIVE.pcap_scan(rec, len(rec) + 1, False, False, 1, out)


def test_the_sample_capture_as_classic_pcap_reads_the_same(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    from scapy.utils import RawPcapNgReader, RawPcapWriter

    sample = Path(__file__).parents[2] / "captures" / "sim-calc-early.pcapng"
    path = tmp_path / "sample.pcap"
    reader: Any = RawPcapNgReader(str(sample))
    writer: Any = RawPcapWriter(str(path), linktype=1)
    writer.write_header(None)
    with reader, writer:
        while True:
            try:
                data, meta = reader._read_packet()
            except EOFError:
                break
            usec = ((meta.tshigh << 32) | meta.tslow) * 1_000_000 // meta.tsresol
            writer.write_packet(data, sec=usec // 1_000_000, usec=usec % 1_000_000)
    native, python = _both(path, monkeypatch, caplog)
    assert native == python
    assert sum(1 for row in native[0] if row["command"] is not None) > 100


def _rows(path: Path) -> list[dict[str, Any]]:
    return [record_json(r, PROFILE) for r in read_capture(path, PROFILE)]


@pytest.mark.parametrize("seed", range(40))
def test_random_captures_read_the_same_with_every_fast_path_and_without(
    seed: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The native scan, frame cutter and payload check, and the flows' shortcuts (`CaptureFlows.packets`:
    a pure ACK acknowledging nothing new, the next bytes of a direction handed straight to its decoder)
    against the plain Python path of every packet (`CaptureFlows.packet`)."""
    from proto_probe.capture.flows import CaptureFlows

    rng = random.Random(1000 + seed)
    path = _random_capture(rng, acks=0.5).write(tmp_path / "c.pcap", ("ethernet", "vlan")[seed % 2])
    fast = _rows(path)
    monkeypatch.setattr(pcap, "pcap_scan", None)
    for name in ("json_valid", "cut_frames", "fill"):
        monkeypatch.setattr(pcap, name, None)

    def general(flows: CaptureFlows, batch: Any, other: Any = None) -> None:
        for item in batch:  # every packet through `CaptureFlows.packet`, none of `packets`' shortcuts
            segment = item if len(item) == 9 else other(item)
            if segment is not None:
                flows.packet(*segment)

    monkeypatch.setattr(CaptureFlows, "packets", general)
    assert fast == _rows(path)
    assert fast


@pytest.mark.parametrize("native", [False, True])
def test_the_in_order_path_is_taken(native: bool) -> None:
    """It can fail: a session of in-order segments goes through `Reassembler.in_order`, and with the
    native cutter and ``fill`` its records are made by the cutter (`StreamDecoder.feed_into`)."""
    from proto_probe.capture.flows import CaptureFlows
    from proto_probe.capture.reassembly import ACK, SYN, Reassembler
    from proto_probe.wire.streams import StreamDecoder

    assert NATIVE is not None
    taken: list[int] = []
    made: list[int] = []
    real, real_into = Reassembler.in_order, StreamDecoder.feed_into

    def counting(self: Reassembler, seq: int, size: int) -> bool:
        ok = real(self, seq, size)
        taken.append(ok)
        return ok

    def counting_into(self: StreamDecoder, data: bytes, out: list[Any], record: Any) -> Any:
        before = len(out)
        rest = real_into(self, data, out, record)
        if record is not None:  # records made (`feed` makes its frames through it too, with none)
            made.append(len(out) - before)
        return rest

    flows = (
        CaptureFlows(PROFILE, certainly_json=NATIVE.json_valid, cut_frames=NATIVE.cut_frames, fill=NATIVE.fill)
        if native
        else CaptureFlows(PROFILE)
    )
    c, s = (b"\x0a\x00\x00\x01", 40000), (b"\x0a\x00\x00\x02", 6001)
    mp = pytest.MonkeyPatch()
    mp.setattr(Reassembler, "in_order", counting)
    mp.setattr(StreamDecoder, "feed_into", counting_into)
    try:
        batch = [(0.0, *c, *s, 99, 0, SYN, b""), (0.1, *s, *c, 499, 100, SYN | ACK, b"")]
        seq = 100
        for i in range(3):
            batch.append((1.0 + i, *c, *s, seq, 500, ACK | 0x08, FRAMES[0]))
            seq += len(FRAMES[0])
        flows.packets(batch)
    finally:
        mp.undo()
    flows.finish()
    assert sum(taken) >= 2
    assert sum(made) == (2 if native else 0)  # the first frame comes before the connection is known as ours
    assert sum(1 for r in flows.drain() if r.command == 0x4802) == 3


# -- pcapng: plain packet blocks scanned natively, every other block by scapy's reader --------------


def _pcapng(blocks: list[tuple[int, bytes]], big: bool = False) -> bytes:
    """A pcapng file of (block type, body) blocks after a section header, in either byte order."""
    e = ">" if big else "<"

    def block(kind: int, body: bytes) -> bytes:
        body += b"\0" * (-len(body) % 4)
        return struct.pack(e + "II", kind, len(body) + 12) + body + struct.pack(e + "I", len(body) + 12)

    shb = block(0x0A0D0D0A, struct.pack(e + "IHHq", 0x1A2B3C4D, 1, 0, -1))
    return shb + b"".join(block(k, b) for k, b in blocks)


def _idb(linktype: int, tsresol: int | None, big: bool = False) -> tuple[int, bytes]:
    e = ">" if big else "<"
    options = b""
    if tsresol is not None:
        options = struct.pack(e + "HH", 9, 1) + bytes([tsresol]) + b"\0\0\0" + struct.pack(e + "HH", 0, 0)
    return 1, struct.pack(e + "HxxI", linktype, 262144) + options


def _epb(iface: int, ts: int, data: bytes, big: bool = False, comment: bytes = b"") -> tuple[int, bytes]:
    e = ">" if big else "<"
    body = struct.pack(e + "5I", iface, ts >> 32, ts & 0xFFFFFFFF, len(data), len(data)) + data
    body += b"\0" * (-len(body) % 4)
    if comment:
        body += struct.pack(e + "HH", 1, len(comment)) + comment + b"\0" * (-len(comment) % 4)
        body += struct.pack(e + "HH", 0, 0)
    return 6, body


@pytest.mark.parametrize("seed", range(12))
def test_random_pcapng_captures_read_the_same_with_the_native_block_scan(
    seed: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    rng = random.Random(2000 + seed)
    path = _random_capture(rng, acks=0.7).write(
        tmp_path / "c.pcapng", ("ethernet", "vlan", "raw")[seed % 3], pcapng=True
    )
    native, python = _both(path, monkeypatch, caplog, "pcapng_scan")
    assert native == python
    assert native[0]


@pytest.mark.parametrize("big", [False, True])
def test_pcapng_blocks_the_scan_leaves_to_scapy_read_the_same(
    big: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Four interfaces (microseconds; nanoseconds, times beyond 2**53 units; 2**-10 s; milliseconds),
    packets with a comment option, an empty packet, an unknown interface, a block of another type, a
    second section, and a cut-off last block: the native scan takes the plain blocks, scapy the
    others, in order."""
    cap = Capture()
    s = cap.session(client=("10.0.0.1", 40000), isn_c=1000, isn_s=5000).handshake()
    for frame in FRAMES[:3]:
        s.send(s.c, frame)
        s.send(s.s, frame)
    eth = [bytes(p) for p in (Ether(src="02:00:00:00:00:01", dst="02:00:00:00:00:02") / p for p in cap.packets)]
    ns = 1765600000_123456789
    blocks = [_idb(1, None, big), _idb(1, 9, big), _idb(1, 0x80 | 10, big), _idb(1, 3, big)]
    for i, data in enumerate(eth):
        iface = i % 4
        ts = [1765600000_000000 + i * 37, ns + i * 1_000_003, 1765600000 * 1024 + i * 7, 1765600000_123 + i][iface]
        blocks.append(_epb(iface, ts, data, big, comment=b"note" if i == 3 else b""))
        if i == 4:
            blocks.append(_epb(0, ts, b"", big))  # empty
            blocks.append(_epb(7, ts, data, big))  # no such interface
            blocks.append((5, b"\0" * 12))  # an interface statistics block
    raw = _pcapng(blocks, big)
    raw += _pcapng([_idb(1, None, big), _epb(0, 1765600001_000000, eth[-1], big)], big)
    path = tmp_path / "mixed.pcapng"
    last = int.from_bytes(raw[-4:], "big" if big else "little")  # the length of the file's last block
    path.write_bytes(raw + raw[-last:][: last // 2])  # and a copy of it cut off in the middle
    native, python = _both(path, monkeypatch, caplog, "pcapng_scan")
    assert native == python
    assert sum(1 for row in native[0] if row["command"]) >= 5


def test_the_pcapng_scan_takes_plain_blocks_and_stops_at_others() -> None:
    assert NATIVE is not None
    frame = bytes(
        Ether() / IP(src="10.0.0.1", dst="10.0.0.2") / TCP(sport=1, dport=6001, seq=5, flags="PA") / FRAMES[0]
    )
    data = _pcapng([_idb(1, None), _epb(0, 1_500_000, frame), _epb(0, 2_500_000, frame), (5, b"\0" * 12)])
    start = 28 + 20  # after the section header and the interface block
    out: list[Any] = []
    end = NATIVE.pcapng_scan(data, start, False, [(1, 1_000_000)], out)
    assert [round(o[0], 6) for o in out] == [1.5, 2.5] and len(out[0]) == 9
    assert data[end : end + 4] == struct.pack("<I", 5)  # stopped at the statistics block
    assert NATIVE.pcapng_scan(data, start, False, [], []) == start  # no interface described: scapy's
