"""Captures built with scapy, decoded: link types, IPv4/IPv6, reassembly cases, detection, the CLI."""

from __future__ import annotations

import json
import logging
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto_probe.capture.flows import CaptureFlows
from proto_probe.capture.pcap import SUPPORTED_LINKTYPES, Stats, read_capture, tcp_segment
from proto_probe.capture.sources import read_records
from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import CrcMismatch, Frame, GarbageSkipped, encode
from tests.helpers.cli import CliRunner, run_cli
from tests.helpers.pcapbuild import LINKS, T0, Capture, Session, write

PROFILE = load_profile()
REQ = encode(0x4802, b'{"robot":1,"conveyorID":1}')
REP = encode(0x4803, b'{"robot":1,"conveyorID":1,"conveyor":{"encoderValue":72361.0}}')
HB = encode(0x7266, b'{"time":1765600000000}')
HB_REPLY = encode(0x7267, b'{"time":1765600000000}')
CANCEL = encode(0x4815)


def records(path: Path) -> list[Record]:
    return list(read_capture(path, PROFILE))


def summary(recs: list[Record]) -> list[tuple[int, str | None, str]]:
    """(conn, dir, what) per record: a command word, an error kind or an event kind."""
    out = []
    for r in recs:
        item = r.item
        what = (
            f"{item.command:#06x}"
            if isinstance(item, Frame)
            else f"!{item.kind}"
            if isinstance(item, ConnEvent)
            else f"?{item.kind}"
        )
        out.append((r.conn, None if r.dir is None else str(r.dir), what))
    return out


def request_reply_session(**kw: Any) -> Session:
    s = Session(**kw).handshake()
    s.send(s.c, REQ)
    s.send(s.s, REP)
    s.send(s.c, HB + CANCEL)  # two frames in one segment
    s.send(s.s, HB_REPLY[:5])  # one frame over two segments
    s.send(s.s, HB_REPLY[5:])
    s.fin(s.c)
    s.fin(s.s)
    return s


EXPECTED = [
    (1, None, "!open"),
    (1, "c2s", "0x4802"),
    (1, "s2c", "0x4803"),
    (1, "c2s", "0x7266"),
    (1, "c2s", "0x4815"),
    (1, "s2c", "0x7267"),
    (1, "c2s", "!half_close"),
    (1, "s2c", "!half_close"),
    (1, None, "!close"),
]


@pytest.mark.parametrize("pcapng", [False, True], ids=["pcap", "pcapng"])
@pytest.mark.parametrize("ipv6", [False, True], ids=["ipv4", "ipv6"])
@pytest.mark.parametrize("link", sorted(LINKS))
def test_every_link_type_and_ip_version(tmp_path: Path, link: str, ipv6: bool, pcapng: bool) -> None:
    addrs = {"client": ("fd00::1", 40000), "server": ("fd00::2", 6001)} if ipv6 else {}
    s = request_reply_session(**addrs)
    recs = records(write(tmp_path / "x.pcap", s.packets, link, pcapng=pcapng))
    assert summary(recs) == EXPECTED
    assert [r.seq for r in recs] == list(range(len(recs)))
    assert recs[0].item == ConnEvent(
        "open", "[fd00::1]:40000 -> [fd00::2]:6001" if ipv6 else "10.0.0.1:40000 -> 10.0.0.2:6001"
    )
    assert recs[1].item == Frame(0x4802, REQ[6:-4]) and recs[1].t == pytest.approx(T0 + 0.004, abs=1e-6)
    assert [r.t for r in recs] == sorted(r.t for r in recs)


@pytest.fixture(scope="module")
def session_pcapng(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A request/reply session on a port not the protocol's, as pcapng."""
    path = tmp_path_factory.mktemp("pcapng") / "session.pcapng"
    return write(path, request_reply_session(server=("10.0.0.2", 23456)).packets, pcapng=True)


@pytest.fixture(scope="module")
def jsonl_rows(session_pcapng: Path) -> list[dict[str, Any]]:
    """``decode --format jsonl`` of `session_pcapng`, one dict a line."""
    proc = run_cli("decode", str(session_pcapng), "--format", "jsonl")
    assert proc.returncode == 0, proc.stderr
    return [json.loads(line) for line in proc.stdout.splitlines()]


def test_decode_jsonl_a_connection_event_row_field_by_field(jsonl_rows: list[dict[str, Any]]) -> None:
    assert jsonl_rows[0] == {
        "t": pytest.approx(T0 + 0.001),
        "conn": 1,
        "dir": None,
        "command": None,
        "name": None,
        "payload": None,
        "error": None,
        "event": "open",
        "detail": "10.0.0.1:40000 -> 10.0.0.2:23456",
        "seq": 0,
    }


def test_decode_jsonl_a_frame_row_field_by_field(jsonl_rows: list[dict[str, Any]]) -> None:
    assert jsonl_rows[1] == {
        "t": pytest.approx(T0 + 0.004),
        "conn": 1,
        "dir": "c2s",
        "command": "0x4802",
        "name": "TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE",
        "payload": {"robot": 1, "conveyorID": 1},
        "error": None,
        "seq": 1,
    }


def test_decode_jsonl_keeps_a_payloads_numbers_as_sent(jsonl_rows: list[dict[str, Any]]) -> None:
    assert jsonl_rows[2]["payload"] == {"robot": 1, "conveyorID": 1, "conveyor": {"encoderValue": 72361.0}}


def test_decode_jsonl_an_empty_payload_is_null_and_no_error(jsonl_rows: list[dict[str, Any]]) -> None:
    row = jsonl_rows[4]
    assert row["command"] == "0x4815" and row["payload"] is None and row["error"] is None


def test_decode_jsonl_rows_are_numbered_in_order(jsonl_rows: list[dict[str, Any]]) -> None:
    assert [r["seq"] for r in jsonl_rows] == list(range(len(jsonl_rows)))


def test_decode_text_line_is_utc_time_conn_seq_dir_command_name_payload(session_pcapng: Path, cli: CliRunner) -> None:
    text = cli("decode", str(session_pcapng))
    assert text.returncode == 0
    line = text.stdout.splitlines()[1]
    when, *rest = line.split()
    assert rest == ["1", "#1", "c2s", "0x4802", "TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE", '{"robot":1,"conveyorID":1}']
    assert re.fullmatch(r"2025-12-13T04:26:40\.00\d{4}Z", when)  # UTC; pcapng keeps microseconds


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark not installed")
def test_tshark_reads_our_captures_as_valid_tcp(tmp_path: Path) -> None:
    for name, pcapng, link in (("a.pcap", False, "sll2"), ("b.pcapng", True, "ethernet")):
        path = write(
            tmp_path / name,
            request_reply_session(client=("fd00::1", 40000), server=("fd00::2", 6001)).packets,
            link,
            pcapng=pcapng,
        )
        proc = subprocess.run(
            ["tshark", "-r", str(path), "-Y", "tcp.len > 0", "-T", "fields", "-e", "tcp.srcport", "-e", "tcp.payload"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
        rows = [line.split("\t") for line in proc.stdout.splitlines()]
        assert rows == [
            ["40000", REQ.hex()],
            ["6001", REP.hex()],
            ["40000", (HB + CANCEL).hex()],
            ["6001", HB_REPLY[:5].hex()],
            ["6001", HB_REPLY[5:].hex()],
        ]


def test_out_of_order_and_retransmitted_segments(tmp_path: Path) -> None:
    s = Session().handshake()
    data = REQ + HB + CANCEL
    pieces = [s.send(s.c, data[i : i + 7]) for i in range(0, len(data), 7)]
    n = len(s.packets) - len(pieces)
    reordered = s.packets[:n] + pieces[::-1] + [pieces[2], pieces[0]]  # reversed, then two retransmissions
    recs = records(write(tmp_path / "x.pcap", reordered))
    assert summary(recs) == [(1, None, "!open"), (1, "c2s", "0x4802"), (1, "c2s", "0x7266"), (1, "c2s", "0x4815")]


def test_a_lost_segment_is_a_gap_and_decoding_resumes_at_the_next_sync(tmp_path: Path) -> None:
    s = Session().handshake()
    s.send(s.c, REQ)
    s.send(s.c, HB[:10], lost=True)  # the capture never saw these bytes
    s.send(s.c, HB[10:] + CANCEL)
    s.ack(s.s)  # the controller acknowledges everything: the loss is the capture's
    s.send(s.c, REQ)
    recs = records(write(tmp_path / "x.pcap", s.packets))
    assert summary(recs) == [
        (1, None, "!open"),
        (1, "c2s", "0x4802"),
        (1, "c2s", "!gap"),
        (1, "c2s", "?garbage"),
        (1, "c2s", "0x4815"),
        (1, "c2s", "0x4802"),
    ]
    gap, garbage, cancel = recs[2].item, recs[3].item, recs[4].item
    assert gap == ConnEvent("gap", "", 10)
    assert isinstance(garbage, GarbageSkipped) and garbage.raw == HB[10:]
    assert garbage.offset == len(REQ) + 10  # stream offsets count the missing bytes
    assert isinstance(cancel, Frame) and cancel.offset == len(REQ) + len(HB)


def test_capture_starting_mid_stream_on_an_unknown_port(tmp_path: Path) -> None:
    """No handshake, no known port: the controller is the side sending replies."""
    s = Session(client=("10.0.0.1", 40000), server=("10.0.0.2", 50000))
    s.c.sent = s.s.sent = 77_000
    s.send(s.s, REP[20:])  # the tail of a reply whose start was not captured
    s.send(s.s, REP)
    s.send(s.c, REQ)
    recs = records(write(tmp_path / "x.pcap", s.packets))
    assert summary(recs) == [
        (1, None, "!open"),
        (1, "s2c", "!gap"),
        (1, "s2c", "?garbage"),
        (1, "s2c", "0x4803"),
        (1, "c2s", "!gap"),
        (1, "c2s", "0x4802"),
    ]
    assert isinstance(recs[0].item, ConnEvent)
    assert recs[0].item.detail == (
        "10.0.0.1:40000 -> 10.0.0.2:50000 (no handshake captured: controller side chosen by reply 0x4803)"
    )
    assert recs[1].item == ConnEvent("gap", "capture starts mid-stream", 0)


@pytest.mark.parametrize(
    ("client", "server", "first", "rule"),
    [
        (("10.0.0.1", 6001), ("10.0.0.2", 40000), "c2s", "port 6001"),  # the port beats the framing
        (("10.0.0.1", 40000), ("10.0.0.2", 50000), "c2s", "request 0x4802"),
        (("10.0.0.1", 40000), ("10.0.0.2", 50000), "s2c", "reply 0x4803"),
        (("10.0.0.1", 50000), ("10.0.0.2", 40000), "unknown", "lower port"),
    ],
)
def test_orientation_without_handshake(
    tmp_path: Path, client: tuple[str, int], server: tuple[str, int], first: str, rule: str
) -> None:
    s = Session(client=client, server=server)
    frame = {"c2s": REQ, "s2c": REP, "unknown": encode(0x1234, b"{}")}[first]
    s.send(s.s if first == "s2c" else s.c, frame)
    (open_, *_rest) = records(write(tmp_path / "x.pcap", s.packets))
    assert isinstance(open_.item, ConnEvent) and open_.item.detail.endswith(f"chosen by {rule})")
    if rule == "port 6001":
        assert open_.item.detail.startswith("10.0.0.2:40000 -> 10.0.0.1:6001")
    if rule == "lower port":
        assert open_.item.detail.startswith("10.0.0.1:50000 -> 10.0.0.2:40000")


def test_sequence_numbers_wrapping_around(tmp_path: Path) -> None:
    s = Session(isn_c=0xFFFFFFF0, isn_s=0xFFFFFFFE).handshake()
    for _ in range(3):
        s.send(s.c, REQ)
        s.send(s.s, REP)
    recs = records(write(tmp_path / "x.pcap", s.packets))
    assert [w for _, _, w in summary(recs)] == ["!open"] + ["0x4802", "0x4803"] * 3


def test_streams_that_are_not_ours_are_skipped_with_a_note(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cap = Capture()
    web = cap.session(client=("10.0.0.1", 41000), server=("10.0.0.3", 80)).handshake()
    ours = cap.session(client=("10.0.0.1", 42000), server=("10.0.0.2", 9999), t=T0 + 0.0005).handshake()
    web.send(web.c, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
    ours.send(ours.c, REQ)
    web.send(web.s, b"HTTP/1.1 200 OK\r\n\r\n" + b"N" * 3000 + b"Nf" + b"\x00" * 100)
    ours.send(ours.s, REP)
    web.fin(web.c)
    web.fin(web.s)
    cap.packets.sort(key=lambda p: float(p.time))
    with caplog.at_level(logging.WARNING, logger="proto_probe"):
        recs = records(cap.write(tmp_path / "x.pcap"))
    assert summary(recs) == [(1, None, "!open"), (1, "c2s", "0x4802"), (1, "s2c", "0x4803")]
    notes = [r.getMessage() for r in caplog.records]
    assert len(notes) == 1 and "10.0.0.1:41000 <-> 10.0.0.3:80" in notes[0] and "no frame of the protocol" in notes[0]


def interleaved_connections(tmp_path: Path) -> list[Record]:
    """Two connections whose packets interleave; the second shows a frame first, the first only
    after some garbage."""
    cap = Capture()
    first = cap.session(client=("10.0.0.1", 41000), server=("10.0.0.2", 7777), step=0.01).handshake()
    second = cap.session(client=("10.0.0.1", 42000), server=("10.0.0.2", 7777), t=T0 + 0.001, step=0.01).handshake()
    second.send(second.c, REQ)
    first.send(first.c, b"\x00" * 5 + HB)
    first.send(first.s, HB_REPLY)
    second.send(second.s, REP)
    cap.packets.sort(key=lambda p: float(p.time))
    return records(cap.write(tmp_path / "x.pcap"))


def test_records_of_interleaved_connections_come_in_time_order(tmp_path: Path) -> None:
    recs = interleaved_connections(tmp_path)
    assert [r.t for r in recs] == sorted(r.t for r in recs)


def test_connections_are_numbered_by_first_appearance(tmp_path: Path) -> None:
    recs = interleaved_connections(tmp_path)
    assert [r.conn for r in recs if isinstance(r.item, ConnEvent) and r.item.kind == "open"] == [1, 2]
    assert isinstance(recs[0].item, ConnEvent)
    assert recs[0].item.detail.startswith("10.0.0.1:41000")


def test_each_connection_keeps_its_own_records(tmp_path: Path) -> None:
    recs = interleaved_connections(tmp_path)
    assert sorted(summary(recs), key=str) == sorted(
        [
            (1, None, "!open"),
            (2, None, "!open"),
            (2, "c2s", "0x4802"),
            (1, "c2s", "?garbage"),
            (1, "c2s", "0x7266"),
            (1, "s2c", "0x7267"),
            (2, "s2c", "0x4803"),
        ],
        key=str,
    )


BAD_CRC = REQ[:-1] + bytes([REQ[-1] ^ 0xFF])


def bad_crc_then_reset(tmp_path: Path) -> Path:
    """A frame with a bad CRC and a good one after it, then the controller resets the connection."""
    s = Session().handshake()
    s.send(s.c, BAD_CRC + CANCEL)
    s.rst(s.s)
    return write(tmp_path / "x.pcap", s.packets)


def test_a_bad_crc_is_an_error_record_and_decoding_goes_on(tmp_path: Path) -> None:
    recs = records(bad_crc_then_reset(tmp_path))
    assert summary(recs) == [(1, None, "!open"), (1, "c2s", "?crc"), (1, "c2s", "0x4815"), (1, None, "!close")]
    assert isinstance(recs[1].item, CrcMismatch) and recs[1].item.raw == BAD_CRC


def test_a_reset_closes_the_connection_as_reset_by_its_sender(tmp_path: Path) -> None:
    recs = records(bad_crc_then_reset(tmp_path))
    assert summary(recs)[-1] == (1, None, "!close")
    assert recs[-1].item == ConnEvent("close", "reset by controller")


def test_decode_of_a_capture_with_a_bad_frame_exits_1_and_shows_it(tmp_path: Path, cli: CliRunner) -> None:
    proc = cli("decode", str(bad_crc_then_reset(tmp_path)), "--format", "jsonl")
    assert proc.returncode == 1
    row = json.loads(proc.stdout.splitlines()[1])
    assert row["command"] is None and row["raw"] == BAD_CRC.hex() and row["error"].startswith("CRC mismatch")


def test_refused_connection_on_a_controller_port(tmp_path: Path) -> None:
    s = Session()
    s.packet(s.c, s.s, "S", seq=s.c.isn, ack=0)
    s.packet(s.s, s.c, "RA", seq=0)
    recs = records(write(tmp_path / "x.pcap", s.packets))
    assert summary(recs) == [(1, None, "!open"), (1, None, "!refused")]


def test_a_cut_off_capture_decodes_up_to_the_cut(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = write(tmp_path / "x.pcap", request_reply_session().packets)
    data = path.read_bytes()
    path.write_bytes(data[:-30])  # into the last packet
    with caplog.at_level(logging.WARNING, logger="proto_probe"):
        recs = records(path)
    assert [w for _, _, w in summary(recs)][:6] == [w for _, _, w in EXPECTED][:6]
    assert any("cut off" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"", "it is empty"),
        (b"hello world, not a capture", "not an MCAP recording, pcap or pcapng capture (it starts with 68 65"),
    ],
)
def test_unknown_files_are_usage_errors(tmp_path: Path, cli: CliRunner, content: bytes, needle: str) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(content)
    with pytest.raises(UsageError, match=r"not an MCAP|empty"):
        list(read_records(path, PROFILE))
    proc = cli("decode", str(path))
    assert proc.returncode == 2 and needle in proc.stderr and proc.stderr.count("\n") == 1
    proc = cli("decode", str(tmp_path / "missing.pcap"))
    assert proc.returncode == 2 and "No such file" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("decode", str(tmp_path))
    assert proc.returncode == 2 and "directory" in proc.stderr


def test_direction_enum_values() -> None:
    assert [str(d) for d in Direction] == ["c2s", "s2c"]


# -- robustness: whatever a capture holds, decoding goes on ----------------------------------


@given(st.sampled_from(sorted(SUPPORTED_LINKTYPES)), st.binary(max_size=120))
def test_header_parsing_never_raises(linktype: int, data: bytes) -> None:
    seg = tcp_segment(linktype, data, Stats())
    assert seg is None or len(seg) == 8


ENDPOINTS = [(b"\x0a\x00\x00\x01", 40000), (b"\x0a\x00\x00\x02", 6001), (b"\x0a\x00\x00\x03", 50000)]
segments = st.lists(
    st.tuples(
        st.sampled_from(ENDPOINTS),
        st.sampled_from(ENDPOINTS),
        st.integers(0, 3000) | st.integers(0, 0xFFFFFFFF),
        st.integers(0, 0xFFFFFFFF),
        st.sampled_from([0x02, 0x12, 0x10, 0x18, 0x11, 0x04, 0x14, 0x19]),
        st.sampled_from([b"", REQ, REP[:7], REP[7:], b"\xff" * 9, HB + CANCEL]),
    ),
    max_size=40,
)


@settings(max_examples=200)
@given(segments)
def test_flows_take_any_segment_sequence(
    segs: list[tuple[tuple[bytes, int], tuple[bytes, int], int, int, int, bytes]],
) -> None:
    flows = CaptureFlows(PROFILE, max_hold=0.5)
    out: list[Record] = []
    for i, (src, dst, seq, ack, flags, payload) in enumerate(segs):
        if src == dst:
            continue
        flows.packet(T0 + i * 0.1, src[0], src[1], dst[0], dst[1], seq, ack, flags, payload)
        out += flows.drain()
    flows.finish()
    out += flows.drain()
    assert [r.seq for r in out] == list(range(len(out)))
    assert all(r.dir is not None or isinstance(r.item, ConnEvent) for r in out)


@settings(max_examples=30)
@given(st.binary(min_size=1, max_size=400))
def test_a_damaged_capture_never_raises(tmp_path_factory: pytest.TempPathFactory, junk: bytes) -> None:
    path = write(tmp_path_factory.mktemp("junk") / "x.pcap", request_reply_session().packets)
    data = path.read_bytes()
    path.write_bytes(data[:60] + junk + data[60:])  # a damaged record after the first packet
    recs = records(path)
    assert isinstance(recs, list)


def test_nanosecond_and_gzipped_captures(tmp_path: Path) -> None:
    import gzip

    from scapy.utils import RawPcapWriter

    s = request_reply_session()
    path = tmp_path / "nano.pcap"
    with RawPcapWriter(str(path), linktype=1, nano=True) as w:
        w.write_header(None)
        for p in s.packets:
            t = float(p.time)
            w.write_packet(bytes(LINKS["ethernet"][0](p)), sec=int(t), usec=round((t - int(t)) * 1e9))
    recs = records(path)
    assert summary(recs) == EXPECTED and recs[1].t == pytest.approx(T0 + 0.004, abs=1e-6)
    zipped = tmp_path / "capture.pcap.gz"
    zipped.write_bytes(gzip.compress(write(tmp_path / "x.pcap", s.packets).read_bytes()))
    assert summary(list(read_records(zipped, PROFILE))) == EXPECTED


def test_decode_several_files_of_both_kinds(tmp_path: Path, cli: CliRunner) -> None:
    from proto_probe.recording.writer import McapWriter

    pcap = write(tmp_path / "a.pcap", request_reply_session().packets)
    mcap = tmp_path / "b.mcap"
    with McapWriter(mcap, PROFILE) as w:
        for r in records(pcap):
            w.add(r)
    proc = cli("decode", str(pcap), str(mcap), "--format", "jsonl")
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(rows) == 2 * len(EXPECTED)
    assert rows[: len(EXPECTED)] == rows[len(EXPECTED) :]  # the recording of a capture decodes as the capture
    bad = tmp_path / "c.txt"
    bad.write_text("not a capture")
    proc = cli("decode", str(pcap), str(bad))
    assert proc.returncode == 2 and proc.stdout == ""  # every file is checked before anything is printed
