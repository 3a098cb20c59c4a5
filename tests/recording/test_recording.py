"""MCAP recordings: round trip, the mcap library's own view of them, crash safety, a live sim session."""

from __future__ import annotations

import io
import json
import logging
import os
import random
import select
import signal
import socket
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Schema
from mcap.records import Message as McapMessage
from mcap.summary import Summary

from proto_probe.protocol.catalog import load_profile
from proto_probe.proxy.thread import running_proxy
from proto_probe.recording.layout import to_ns
from proto_probe.recording.reader import mcap_metadata, read_mcap
from proto_probe.recording.writer import McapWriter
from proto_probe.sim.server import running_sim
from proto_probe.trace.records import ConnEvent, Direction, Item, Record, decode_stream
from proto_probe.wire.frame import (
    CrcMismatch,
    Frame,
    GarbageSkipped,
    LengthExceeded,
    PayloadNotJson,
    PayloadNotUtf8,
    Truncated,
    encode,
)
from tests.helpers.cli import CliRunner, run_cli
from tests.helpers.simclient import SimClient, ids
from tests.helpers.tcppeers import echo, recv_exact, start_proxy_cli, upstream

PROFILE = load_profile()
T0 = 1765600000.123456
C2S, S2C = Direction.C2S, Direction.S2C


def sample_records() -> list[Record]:
    """One of every kind of record, on two connections, with realistic receive times."""
    req = encode(0x4802, b'{"robot":1,"conveyorID":1}')
    stream = b"\x00\x01" + req + encode(0x4815) + encode(0x4802, b"{oops") + encode(0x4805, b"\xff") + b"Nf\x00"
    bad = bytearray(req)
    bad[-2] ^= 1
    items: list[tuple[int, Direction | None, Item]] = [(1, None, ConnEvent("open", "127.0.0.1:5000 -> 10.0.0.2:6001"))]
    items += [(1, C2S, r.item) for r in decode_stream(stream)]
    items += [
        (2, None, ConnEvent("open", "127.0.0.1:5001 -> 10.0.0.2:6001")),
        (1, S2C, Frame(0x4803, b'{"robot":1,"conveyorID":1}\n', 0)),
        (2, C2S, CrcMismatch(0, bytes(bad), "0x12345678", "0x9abcdef0")),
        (2, C2S, LengthExceeded(len(bad), b"Nf\xff\xff\x48\x02", "length <= 2000", "65535")),
        (1, S2C, Frame(0x9999, b'{"unknown":true}', len(encode(0x4803, b'{"robot":1,"conveyorID":1}\n')))),
        (1, C2S, ConnEvent("half_close", "FIN")),
        (1, S2C, ConnEvent("half_close", "FIN")),
        (1, None, ConnEvent("close", "closed")),
        (2, C2S, ConnEvent("gap", "", 1234)),
        (2, C2S, Frame(0x7266, b'{"time":1}', len(bad) + 6 + 1234)),
        (2, None, ConnEvent("close", "reset by client: [Errno 104] Connection reset by peer")),
        (3, None, ConnEvent("open", "x")),
        (3, None, ConnEvent("refused", "upstream unreachable")),
    ]
    return [Record(seq, T0 + seq * 0.000_731, conn, d, item) for seq, (conn, d, item) in enumerate(items)]


def write(path: Path, records: list[Record], **kw: Any) -> Path:
    with McapWriter(path, PROFILE, {"listen": "127.0.0.1:6001", "upstream": "10.0.0.2:6001"}, **kw) as w:
        for r in records:
            w.add(r)
    return path


def test_records_written_are_the_records_read_back(tmp_path: Path) -> None:
    records = sample_records()
    kinds = {type(r.item) for r in records}
    assert {
        Frame,
        GarbageSkipped,
        Truncated,
        PayloadNotJson,
        PayloadNotUtf8,
        CrcMismatch,
        LengthExceeded,
        ConnEvent,
    } <= kinds
    back = list(read_mcap(write(tmp_path / "x.mcap", records)))
    assert back == records
    # Frame offsets are not part of equality: check them too
    assert [getattr(r.item, "offset", None) for r in back] == [getattr(r.item, "offset", None) for r in records]
    assert [r.t for r in back] == [r.t for r in records]


@pytest.fixture
def sample_file(tmp_path: Path) -> Path:
    """`sample_records` written by the recorder's writer."""
    return write(tmp_path / "x.mcap", sample_records())


def summary_of(path: Path) -> Summary:
    with path.open("rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None
    return summary


def messages_of(path: Path) -> list[tuple[Schema | None, Channel, McapMessage]]:
    with path.open("rb") as f:
        return list(make_reader(f, validate_crcs=True).iter_messages())


def test_a_frame_or_error_is_a_message_and_its_raw_bytes_an_event_one_message(sample_file: Path) -> None:
    records = sample_records()
    frames = [r for r in records if isinstance(r.item, Frame)]
    errors = [r for r in records if not isinstance(r.item, Frame | ConnEvent)]
    events = [r for r in records if isinstance(r.item, ConnEvent)]
    statistics = summary_of(sample_file).statistics
    assert statistics is not None
    assert statistics.message_count == 2 * len(frames) + 2 * len(errors) + len(events)


def test_messages_are_on_their_topics(sample_file: Path) -> None:
    summary = summary_of(sample_file)
    assert summary.statistics is not None
    topics: dict[str, int] = {}
    for channel in summary.channels.values():
        count = summary.statistics.channel_message_counts.get(channel.id, 0)
        topics[channel.topic] = topics.get(channel.topic, 0) + count
    assert topics == {"/c2s": 3, "/s2c": 2, "/raw/c2s": 9, "/raw/s2c": 2, "/errors": 6, "/connections": 9}


def test_frame_topics_are_json_and_raw_topics_octet_streams(sample_file: Path) -> None:
    by_topic = {c.topic: c for c in summary_of(sample_file).channels.values()}
    assert by_topic["/c2s"].message_encoding == "json"
    assert by_topic["/raw/c2s"].message_encoding == "application/octet-stream"


def test_a_commands_channel_has_its_catalog_json_schema(sample_file: Path) -> None:
    schemas = {s.name: s for s in summary_of(sample_file).schemas.values()}
    inquire = schemas["TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE"]
    assert inquire.encoding == "jsonschema"
    assert json.loads(inquire.data) == PROFILE.messages[0x4802].schema


def test_a_command_not_in_the_catalog_has_a_channel_without_schema(sample_file: Path) -> None:
    channels = summary_of(sample_file).channels.values()
    unknown = next(c for c in channels if c.metadata.get("command") == "0x9999")
    assert unknown.schema_id == 0 and unknown.topic == "/s2c"


def test_the_metadata_record_names_the_tool_profile_and_addresses(sample_file: Path) -> None:
    with sample_file.open("rb") as f:
        (meta,) = list(make_reader(f, validate_crcs=True).iter_metadata())
    assert meta.name == "proto-probe" and meta.metadata["profile"] == "rtl-22.07" and meta.metadata["version"]
    assert meta.metadata["listen"] == "127.0.0.1:6001"
    assert mcap_metadata(sample_file)["upstream"] == "10.0.0.2:6001"


def test_a_message_is_logged_and_published_at_its_records_time(sample_file: Path) -> None:
    records = sample_records()
    for _, _, message in messages_of(sample_file):
        assert message.log_time == message.publish_time == to_ns(records[message.sequence].t)


def test_frame_messages_are_their_payloads_as_json(sample_file: Path) -> None:
    """Foxglove shows them as JSON; an empty payload is ``{}``."""
    records = sample_records()
    seen = 0
    for schema, channel, message in messages_of(sample_file):
        if schema is not None and schema.encoding == "jsonschema" and channel.topic in ("/c2s", "/s2c"):
            item = records[message.sequence].item
            assert isinstance(item, Frame)
            assert json.loads(message.data) == (json.loads(item.payload) if item.payload else {})
            seen += 1
    assert seen == sum(1 for r in records if isinstance(r.item, Frame) and r.item.command in PROFILE)


def test_every_message_on_a_json_topic_is_json(sample_file: Path) -> None:
    json_topics = [(c.topic, m.data) for _, c, m in messages_of(sample_file) if c.message_encoding == "json"]
    assert {topic for topic, _ in json_topics} == {"/c2s", "/s2c", "/errors", "/connections"}
    for _, data in json_topics:
        json.loads(data)


def test_error_messages_follow_their_schema(sample_file: Path) -> None:
    errors = [(s, m) for s, c, m in messages_of(sample_file) if c.topic == "/errors"]
    assert errors
    for schema, message in errors:
        assert schema is not None
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))


@pytest.mark.parametrize("payload_size", [40, 20_000])
def test_chunks_are_zstd_and_read_back_whatever_the_size_of_their_messages(tmp_path: Path, payload_size: int) -> None:
    """Chunks of small and of large messages (compressed at different zstd levels) read back exactly,
    by us and by the mcap library."""
    rng = random.Random(payload_size)
    payloads = [
        json.dumps([round(rng.uniform(-2000, 2000), 3) for _ in range(payload_size // 9)]).encode()
        for _ in range(3_000_000 // payload_size)
    ]
    records = [Record(i, T0 + i * 1e-4, 1, C2S, Frame(0x4832, p, 0)) for i, p in enumerate(payloads)]
    path = write(tmp_path / "x.mcap", records)
    assert [r.item for r in read_mcap(path)] == [r.item for r in records]
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_zstd_finds_the_payload_repeated_beyond_lz4s_window(tmp_path: Path) -> None:
    """The proxy's layout: a raw message of what one read brought (four 60 kB frames), then the four
    frames' JSON messages.  Each payload is repeated some 240 kB later, out of lz4's 64 KiB window,
    within zstd's: the file is about two thirds of lz4's."""
    from proto_probe.recording.chunked import McapFile

    rng = random.Random(3)
    payloads = [
        json.dumps([[round(rng.uniform(-2000, 2000), 3) for _ in range(7)] for _ in range(800)]).encode()
        for _ in range(40)
    ]
    sizes = {}
    for compression in ("zstd", "lz4"):
        path = tmp_path / f"{compression}.mcap"
        with path.open("wb") as f:
            mcap = McapFile(f, library="test", compression=compression)
            raw = mcap.register_channel("/raw/c2s", "application/octet-stream")
            frames = mcap.register_channel("/c2s", "json")
            for i in range(0, len(payloads), 4):
                mcap.add_message(raw, i, b"".join(encode(0x4832, p) for p in payloads[i : i + 4]), i)
                for j, p in enumerate(payloads[i : i + 4]):
                    mcap.add_message(frames, i + j, p, i + j)
            mcap.finish()
        with path.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)
            back = [m.data for _, c, m in reader.iter_messages(log_time_order=False) if c.topic == "/c2s"]
        assert back == payloads
        sizes[compression] = path.stat().st_size
    assert sizes["zstd"] < 0.75 * sizes["lz4"]


def long_payloads() -> list[bytes]:
    """Incompressible payloads, enough for the writer to let go of the page cache three times."""
    from proto_probe.recording.chunked import KEEP_CACHED, LET_GO_EVERY

    rng = random.Random(5)
    return [rng.randbytes(60_000) for _ in range((KEEP_CACHED + 3 * LET_GO_EVERY) // 60_000)]


def write_raw(stream: IO[bytes], payloads: list[bytes]) -> int:
    """``payloads`` as one raw channel's messages; how many times the file let go of what it wrote."""
    from proto_probe.recording.chunked import McapFile

    mcap = McapFile(stream, library="test")
    channel = mcap.register_channel("/raw/c2s", "application/octet-stream")
    for i, p in enumerate(payloads):
        mcap.add_message(channel, i, p, i)
    mcap.finish()
    return mcap.let_go


def raw_messages(stream: IO[bytes]) -> list[bytes]:
    return [m.data for _, _, m in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False)]


def test_a_long_recording_lets_the_page_cache_go_and_reads_back_whole(tmp_path: Path) -> None:
    """Past `LET_GO_EVERY` bytes the written part is handed back to the kernel (written back, not
    cached): nothing of it may be lost."""
    payloads = long_payloads()
    path = tmp_path / "long.mcap"
    with path.open("wb") as f:
        let_go = write_raw(f, payloads)
    assert let_go >= 3
    with path.open("rb") as f:
        assert raw_messages(f) == payloads


def test_a_recording_to_a_pipe_does_not_try_to_let_go_and_reads_back_whole() -> None:
    """On a pipe the page cache cannot be let go of: the call fails once and is not tried again."""
    payloads = long_payloads()
    read_end, write_end = os.pipe()
    with ThreadPoolExecutor(1) as pool, os.fdopen(read_end, "rb") as r:
        drained = pool.submit(r.read)  # its error, if any, is raised by result()
        with os.fdopen(write_end, "wb") as w:
            let_go = write_raw(w, payloads)
        data = drained.result(timeout=30)
    assert let_go == 0
    assert raw_messages(io.BytesIO(data)) == payloads


def test_a_cut_recording_reads_a_prefix_with_a_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    records = sample_records() * 1
    rng = random.Random(5)
    more = [
        Record(len(records) + i, T0 + 1 + i * 0.01, 9, C2S, Frame(0x4802, b'{"robot":%d}' % i, i * 21))
        for i in range(400)
    ]
    path = tmp_path / "x.mcap"
    with McapWriter(path, PROFILE, chunk_size=2000) as w:  # many small chunks
        for r in records + more:
            w.add(r)
    full = list(read_mcap(path))
    data = path.read_bytes()
    for cut in sorted(rng.sample(range(1, len(data) - 1), 25)):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="proto_probe"):
            try:
                got = list(read_mcap(part))
            except Exception as exc:  # only a file cut inside the magic bytes may be refused
                assert cut < 16, exc
                continue
        assert got == full[: len(got)]
        assert any("truncated" in r.getMessage() for r in caplog.records)


@dataclass(frozen=True)
class LiveSession:
    """A session of the simulated HMI with the sim through the recording proxy, and its decode."""

    recording: Path
    live: list[Record]  #: what the proxy observed, through a record sink
    params: dict[str, Any]  #: the 0x4803 reply the client got
    rows: list[dict[str, Any]]  #: ``decode --format jsonl``
    decode: subprocess.CompletedProcess[str]  #: the jsonl decode's process


@pytest.fixture(scope="module")
def live_session(tmp_path_factory: pytest.TempPathFactory) -> LiveSession:
    rec = tmp_path_factory.mktemp("live") / "session.mcap"
    live: list[Record] = []
    with (
        running_sim() as sim,
        running_proxy((sim.host, sim.port), rec, sinks=[live.append]) as proxy,
        SimClient((proxy.host, proxy.port)) as client,
    ):
        params = client.request(0x4802, ids(), 0x4803)
        client.request(0x4807, ids(), 0x4808)
        for pos in (1, 2, 3):
            client.send(0x4811, ids(posNum=pos))
        calc = client.request(0x4810, ids(), 0x3C02)
        client.send_raw(b"\xde\xad")  # garbage on the way to the controller: relayed and recorded
        client.probe()
    assert calc["result"] is True
    proc = run_cli("decode", str(rec), "--format", "jsonl")
    return LiveSession(rec, live, params, [json.loads(line) for line in proc.stdout.splitlines()], proc)


def test_a_live_session_through_the_proxy_is_recorded_frame_by_frame(live_session: LiveSession) -> None:
    frames = [(r["dir"], r["command"]) for r in live_session.rows if r["command"] is not None]
    assert frames == [
        ("c2s", "0x4802"),
        ("s2c", "0x4803"),
        ("c2s", "0x4807"),
        ("s2c", "0x4808"),
        ("c2s", "0x4811"),
        ("c2s", "0x4811"),
        ("c2s", "0x4811"),
        ("c2s", "0x4810"),
        ("s2c", "0x3C02"),
        ("c2s", "0x7266"),
        ("s2c", "0x7267"),
    ]


def test_a_recorded_reply_is_what_the_client_got_named_by_the_catalog(live_session: LiveSession) -> None:
    reply = live_session.rows[2]
    assert reply["payload"] == live_session.params and reply["name"] == "TRACK_CONVEYOR_CONVEYORPARAM_RESPOND"


def test_garbage_on_the_wire_is_recorded_and_decode_exits_1(live_session: LiveSession) -> None:
    assert live_session.decode.returncode == 1
    garbage = next(r for r in live_session.rows if r["command"] is None and r.get("raw"))
    assert garbage["raw"] == "dead" and garbage["dir"] == "c2s"


def test_a_live_sessions_records_are_numbered_in_order(live_session: LiveSession) -> None:
    assert [r["seq"] for r in live_session.rows] == list(range(len(live_session.rows)))


def test_a_live_session_reads_back_as_the_proxy_observed_it(live_session: LiveSession) -> None:
    assert list(read_mcap(live_session.recording)) == live_session.live


def test_decode_text_names_a_command_by_the_catalog(live_session: LiveSession, cli: CliRunner) -> None:
    text = cli("decode", str(live_session.recording))
    assert f"0x3C02 {PROFILE.name_of(0x3C02)} " in text.stdout


def test_sigkilled_recording_keeps_all_but_the_last_second(
    tmp_path: Path, cli: CliRunner, caplog: pytest.LogCaptureFixture
) -> None:
    rec = tmp_path / "killed.mcap"
    with upstream(echo) as up:
        proc, port = start_proxy_cli("--upstream", f"127.0.0.1:{up.address[1]}", "--record", str(rec))
        try:
            sock = socket.create_connection(("127.0.0.1", port), timeout=10)
            sent = [encode(0x7266, b'{"time":%d}' % i) for i in range(20)]
            for frame in sent:
                sock.sendall(frame)
                assert recv_exact(sock, len(frame)) == frame  # through the proxy and back
            echoed = time.monotonic()
            # the recording must hold them within the flush bound, without any further traffic
            deadline = echoed + 1.0
            while True:
                with caplog.at_level(logging.ERROR, logger="proto_probe"):
                    got = [r for r in read_mcap(rec) if isinstance(r.item, Frame)]
                if len(got) == 2 * len(sent) or time.monotonic() > deadline:
                    break
                time.sleep(0.02)
            assert len(got) == 2 * len(sent), f"only {len(got)} frames on disk 1 s after they passed"
            sock.sendall(encode(0x7266, b'{"time":999}'))  # the last moment: may be lost
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            proc.kill()
            proc.wait(10)
    with rec.open("rb") as f:
        assert f.read()[-8:] != b"\x89MCAP0\r\n"  # no footer: it really was cut short
    out = cli("decode", str(rec), "--format", "jsonl")
    assert out.returncode == 0, out.stderr
    assert "truncated" in out.stderr and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    payloads = [json.dumps(r["payload"]) for r in rows if r["command"] == "0x7266" and r["dir"] == "c2s"]
    assert payloads[:20] == [json.dumps({"time": i}) for i in range(20)]


def children(pid: int) -> list[int]:
    """The processes ``pid`` started (Linux /proc)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(p) for p in (task / "children").read_text().split()]
    return out


def test_a_killed_relay_leaves_its_recorder_to_save_everything(tmp_path: Path, cli: CliRunner) -> None:
    """SIGKILL of the relay alone: the recorder process writes out every byte the relay relayed."""
    rec = tmp_path / "killed.mcap"
    with upstream(echo) as up:
        proc, port = start_proxy_cli("--upstream", f"127.0.0.1:{up.address[1]}", "--record", str(rec))
        try:
            (recorder,) = children(proc.pid)
            watch = os.pidfd_open(recorder)
            sock = socket.create_connection(("127.0.0.1", port), timeout=10)
            sent = b"".join(encode(0x7266, b'{"time":%d}' % i) for i in range(500))
            sock.sendall(sent)
            assert recv_exact(sock, len(sent)) == sent  # all of it relayed, both ways
            sock.shutdown(socket.SHUT_WR)
            assert sock.recv(1) == b""  # the controller's FIN came through: the relay has handed over all
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            ready, _, _ = select.select([watch], [], [], 20)  # the recorder ends once it has saved it all
            assert ready, "the recorder process did not end after its relay was killed"
            os.close(watch)
            sock.close()
        finally:
            proc.kill()
            proc.wait(10)
    with rec.open("rb") as f:
        assert f.read()[-8:] != b"\x89MCAP0\r\n"  # no summary: the file says the session did not end cleanly
    out = cli("decode", str(rec), "--format", "jsonl")
    assert out.returncode == 0, out.stderr
    assert "truncated" in out.stderr and out.stderr.count("\n") == 1
    rows = [json.loads(line) for line in out.stdout.splitlines()]
    for direction in ("c2s", "s2c"):
        assert [r["payload"] for r in rows if r["command"] == "0x7266" and r["dir"] == direction] == [
            {"time": i} for i in range(500)
        ]
