"""The recording proxy on real sockets: byte-exact relay, connection semantics, the CLI and signals."""

from __future__ import annotations

import hashlib
import os
import random
import re
import signal
import socket
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from proto_probe.proxy.thread import RunningProxy, running_proxy
from proto_probe.recording.reader import read_mcap
from proto_probe.trace.records import ConnEvent, Direction, Record, decode_stream
from proto_probe.wire.frame import Frame, encode
from tests.helpers.captures import stream_of
from tests.helpers.cli import CliRunner
from tests.helpers.tcppeers import Peer, echo, mixed_stream, recv_exact, reset, send_chunked, start_proxy_cli, upstream

REQ = encode(0x4802, b'{"robot":1,"conveyorID":1}')
REP = encode(0x4803, b'{"robot":1,"conveyorID":1}')


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def connect(port: int) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=20)
    return sock


def events(records: list[Record], conn: int | None = None) -> list[tuple[str | None, str]]:
    return [
        (None if r.dir is None else str(r.dir), r.item.kind)
        for r in records
        if isinstance(r.item, ConnEvent) and (conn is None or r.conn == conn)
    ]


def set_buffering(monkeypatch: pytest.MonkeyPatch, buffering: str) -> None:
    """How the relay hands the recorder its bytes: through the shared buffer as shipped ("shared");
    through a tiny one ("tiny": it wraps, fills up, and regions pinned by a slow transport hold it,
    so that reads go to the spare buffer too); or with no shared buffer, down the pipe ("pipe")."""
    from proto_probe.proxy import recorder

    if buffering == "tiny":
        monkeypatch.setattr(recorder, "SHARED_SIZE", 96 << 10)
        monkeypatch.setattr(recorder, "READ_MOST", 16 << 10)
        monkeypatch.setattr(recorder, "READ_LEAST", 2 << 10)
        monkeypatch.setattr(recorder, "SEND_NOW", 8 << 10)  # acks come back while the buffer is in use
        monkeypatch.setattr(recorder, "INLINE_BELOW", 0)  # every read kept in it, however small
    monkeypatch.setenv("PROTO_PROBE_SHARED", "0" if buffering == "pipe" else "1")


@pytest.fixture(params=["shared", "tiny", "pipe"])
def buffering(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Each way the relay hands the recorder its bytes (`set_buffering`)."""
    set_buffering(monkeypatch, request.param)
    return str(request.param)


def check_buffering(proxy: RunningProxy, buffering: str) -> None:
    """The configured path was the one exercised (so that each path is tested).  Which path a
    given read takes depends on timing (a busy machine fills the shared buffer, and reads then
    go to the spare one), so only what the configuration guarantees is asserted."""
    counts = proxy.relay.recorder.reads
    if buffering == "pipe":
        assert counts["shared"] == 0 and counts["spare"] > 0
    elif buffering == "tiny":  # more went through than it holds: it was used again, or it was full
        assert counts["shared"] > 0 and (counts["shared_bytes"] > 96 << 10 or counts["spare"] > 0)
    else:  # the shared buffer carried reads (small ones are copied out of it)
        assert counts["shared"] + counts["small"] > 0


def run_exchange(port: int, c2s: bytes, s2c_expected_len: int, rng: random.Random) -> Peer:
    """Client side: send c2s in random chunks, half-close, read everything the proxy relays back."""
    sock = connect(port)
    peer = Peer(sock)
    reader = peer.start_reading()
    send_chunked(sock, c2s, rng)
    sock.shutdown(socket.SHUT_WR)
    reader.join(30)
    sock.close()
    assert peer.ended.is_set() and peer.error is None
    assert len(peer.received) == s2c_expected_len
    return peer


@dataclass(frozen=True)
class Exchange:
    """One connection through the proxy: what each end sent and got, and what the proxy observed
    (live, through a record sink) and recorded."""

    c2s: bytes
    s2c: bytes
    controller_got: bytes
    client_got: bytes
    live: list[Record]
    back: list[Record]
    recording: Path


@pytest.fixture(scope="module", params=[("shared", 1), ("tiny", 2), ("pipe", 3)], ids=lambda p: f"{p[0]}-{p[1]}")
def exchange(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Exchange:
    """A stream of frames and everything a broken peer sends, each way at once, each end in its own
    random chunking; once for each way the relay hands the recorder its bytes (with its own seed)."""
    buffering, seed = request.param
    rng = random.Random(seed)
    c2s, s2c = mixed_stream(rng, 150_000), mixed_stream(rng, 150_000)

    def script(peer: Peer) -> None:  # the upstream talks on its own, in its own chunking
        reader = peer.start_reading()
        send_chunked(peer.sock, s2c, random.Random(seed + 100))
        peer.sock.shutdown(socket.SHUT_WR)
        reader.join(30)

    live: list[Record] = []
    rec = tmp_path_factory.mktemp("exchange") / "x.mcap"
    with pytest.MonkeyPatch.context() as monkeypatch:
        set_buffering(monkeypatch, buffering)
        with upstream(script) as up, running_proxy(up.address, rec, sinks=[live.append]) as proxy:
            client = run_exchange(proxy.port, c2s, len(s2c), rng)
            assert up.accepted.acquire(timeout=10)
            assert up.peers[0].ended.wait(10)
            check_buffering(proxy, buffering)
    controller_got = bytes(up.peers[0].received)
    return Exchange(c2s, s2c, controller_got, bytes(client.received), live, list(read_mcap(rec)), rec)


def test_relay_is_byte_exact_both_ways(exchange: Exchange) -> None:
    assert sha(exchange.controller_got) == sha(exchange.c2s)  # what the controller got is what the client sent
    assert sha(exchange.client_got) == sha(exchange.s2c)  # and the other way


def test_the_recording_holds_exactly_what_was_observed_numbered_in_order(exchange: Exchange) -> None:
    assert exchange.back == exchange.live  # seq numbers included
    assert [r.seq for r in exchange.back] == list(range(len(exchange.back)))


def test_the_recording_rebuilds_each_directions_bytes(exchange: Exchange) -> None:
    assert stream_of(exchange.back, 1, Direction.C2S) == exchange.c2s
    assert stream_of(exchange.back, 1, Direction.S2C) == exchange.s2c


def test_recorded_frames_and_errors_are_those_of_each_stream_decoded_in_one_piece(exchange: Exchange) -> None:
    for direction, data in ((Direction.C2S, exchange.c2s), (Direction.S2C, exchange.s2c)):
        direct = [r.item for r in decode_stream(data)]
        assert [r.item for r in exchange.back if r.dir == direction and not isinstance(r.item, ConnEvent)] == direct
    kinds = {type(r.item).__name__ for r in exchange.back}  # the streams held all of these
    assert {"Frame", "GarbageSkipped", "CrcMismatch", "PayloadNotJson", "PayloadNotUtf8"} <= kinds


def test_raw_channels_hold_each_directions_bytes_as_received(exchange: Exchange) -> None:
    """For any MCAP tool: a raw channel's messages, concatenated, are that direction's bytes; the
    proxy writes them as received (far fewer messages than frames)."""
    raw: dict[str, list[bytes]] = {"c2s": [], "s2c": []}
    with exchange.recording.open("rb") as f:
        for _, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            if channel.topic.startswith("/raw/"):
                assert channel.metadata["conn"] == "1"
                raw[channel.metadata["dir"]].append(message.data)
    assert b"".join(raw["c2s"]) == exchange.c2s and b"".join(raw["s2c"]) == exchange.s2c
    c2s_records = sum(1 for r in exchange.back if r.dir == Direction.C2S and not isinstance(r.item, ConnEvent))
    assert len(raw["c2s"]) < c2s_records


def test_a_connection_is_open_then_half_closed_both_ways_then_closed(exchange: Exchange) -> None:
    first, *half_closes, last = events(exchange.back)
    assert first == (None, "open") and last == (None, "close")
    assert sorted(half_closes, key=str) == [("c2s", "half_close"), ("s2c", "half_close")]


@pytest.mark.parametrize("loop", ["asyncio", "uvloop"])
def test_first_bytes_and_fin_before_the_upstream_is_connected(
    tmp_path: Path, loop: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A client that sends and half-closes at once: asyncio holds its bytes in the kernel until the
    upstream is connected; uvloop reads them anyway, and the relay must keep them, in order."""
    if loop == "uvloop":
        pytest.importorskip("uvloop")
    monkeypatch.setenv("PROTO_PROBE_UVLOOP", "1" if loop == "uvloop" else "0")
    rec = tmp_path / "x.mcap"
    with upstream(echo) as up, running_proxy(up.address, rec) as proxy:
        for _ in range(5):
            sock = connect(proxy.port)
            sock.sendall(REQ + b"junk" + REP)
            sock.shutdown(socket.SHUT_WR)
            peer = Peer(sock)
            peer.read_all()
            sock.close()
            assert bytes(peer.received) == REQ + b"junk" + REP and peer.error is None
    back = list(read_mcap(rec))
    for conn in range(1, 6):
        assert stream_of(back, conn, Direction.C2S) == REQ + b"junk" + REP == stream_of(back, conn, Direction.S2C)
        assert events(back, conn) == [(None, "open"), ("c2s", "half_close"), ("s2c", "half_close"), (None, "close")]


@pytest.mark.parametrize("loop", ["asyncio", "uvloop"])
def test_an_upstream_that_speaks_and_ends_at_once_has_its_end_recorded(
    tmp_path: Path, loop: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A controller that sends and half-closes as soon as it accepts: its bytes and its FIN can reach
    the relay before the relay has finished connecting to it; both are relayed and recorded, in order."""
    if loop == "uvloop":
        pytest.importorskip("uvloop")
    monkeypatch.setenv("PROTO_PROBE_UVLOOP", "1" if loop == "uvloop" else "0")

    def greet_and_end(peer: Peer) -> None:
        peer.sock.sendall(REP)
        peer.sock.shutdown(socket.SHUT_WR)
        peer.read_all()

    rec = tmp_path / "x.mcap"
    with upstream(greet_and_end) as up, running_proxy(up.address, rec) as proxy:
        for _ in range(20):
            sock = connect(proxy.port)
            peer = Peer(sock)
            peer.read_all()  # the greeting, then the FIN passed on
            sock.sendall(REQ)
            sock.shutdown(socket.SHUT_WR)
            sock.close()
            assert bytes(peer.received) == REP and peer.error is None
        for n in range(20):  # every upstream read the client's bytes to their end before the proxy stops
            assert up.accepted.acquire(timeout=10)
            assert up.peers[n].ended.wait(10)
    back = list(read_mcap(rec))
    for conn in range(1, 21):
        assert stream_of(back, conn, Direction.S2C) == REP and stream_of(back, conn, Direction.C2S) == REQ
        assert events(back, conn) == [(None, "open"), ("s2c", "half_close"), ("c2s", "half_close"), (None, "close")]


def test_many_parallel_connections(tmp_path: Path, buffering: str) -> None:
    n = 40
    rng = random.Random(7)
    streams = [mixed_stream(rng, rng.randint(1000, 30_000)) for _ in range(n)]

    def client(i: int) -> Peer:
        return run_exchange(proxy.port, streams[i], len(streams[i]), random.Random(i))

    rec = tmp_path / "x.mcap"
    with upstream(echo) as up, running_proxy(up.address, rec) as proxy:
        with ThreadPoolExecutor(n) as pool:  # a client's failed assert is raised here
            results = list(pool.map(client, range(n), timeout=60))
        assert proxy.stats.connections == n
        check_buffering(proxy, buffering)
    assert all(results[i].digest == sha(streams[i]) for i in range(n))
    back = list(read_mcap(rec))
    conns = sorted({r.conn for r in back})
    assert conns == list(range(1, n + 1))
    by_c2s = sorted(sha(stream_of(back, c, Direction.C2S)) for c in conns)
    assert by_c2s == sorted(sha(s) for s in streams)  # every connection's bytes, in its own conn
    for c in conns:
        assert stream_of(back, c, Direction.C2S) == stream_of(back, c, Direction.S2C)  # an echo
        assert events(back, c)[0] == (None, "open") and events(back, c)[-1] == (None, "close")


def test_half_close_from_the_client_reaches_the_controller_and_the_reply_still_comes(tmp_path: Path) -> None:
    def script(peer: Peer) -> None:
        peer.read_all()  # until the client's FIN arrives through the proxy
        assert bytes(peer.received) == REQ
        peer.sock.sendall(REP)  # the controller answers after the client half-closed
        peer.sock.shutdown(socket.SHUT_WR)

    rec = tmp_path / "x.mcap"
    with upstream(script) as up, running_proxy(up.address, rec) as proxy:
        sock = connect(proxy.port)
        sock.sendall(REQ)
        sock.shutdown(socket.SHUT_WR)
        got = Peer(sock)
        got.read_all()
        sock.close()
        assert bytes(got.received) == REP and got.error is None
    back = list(read_mcap(rec))
    assert [
        (None if r.dir is None else str(r.dir), r.item.kind if isinstance(r.item, ConnEvent) else f"{r.command:#06x}")
        for r in back
    ] == [
        (None, "open"),
        ("c2s", "0x4802"),
        ("c2s", "half_close"),
        ("s2c", "0x4803"),
        ("s2c", "half_close"),
        (None, "close"),
    ]


def test_half_close_from_the_controller_leaves_the_client_sending(tmp_path: Path) -> None:
    done = threading.Event()

    def script(peer: Peer) -> None:
        peer.sock.sendall(REP)
        peer.sock.shutdown(socket.SHUT_WR)  # the controller is done talking ...
        peer.read_all()  # ... but still listens
        done.set()

    with upstream(script) as up, running_proxy(up.address, tmp_path / "x.mcap") as proxy:
        sock = connect(proxy.port)
        got = Peer(sock)
        got.read_all()  # the controller's FIN arrives as EOF
        assert bytes(got.received) == REP
        sock.sendall(REQ * 3)  # the client may still send
        sock.shutdown(socket.SHUT_WR)
        assert done.wait(10)
        assert bytes(up.peers[0].received) == REQ * 3
        sock.close()


def closed_as(rec: Path) -> str:
    """The detail of the recording's last record, the connection's close."""
    close = list(read_mcap(rec))[-1]
    assert isinstance(close.item, ConnEvent) and close.item.kind == "close"
    return close.item.detail


def test_a_client_reset_reaches_the_controller_as_a_reset(tmp_path: Path) -> None:
    saw = threading.Event()
    upstream_saw: list[BaseException | None] = []

    def script(peer: Peer) -> None:
        peer.read_all()
        upstream_saw.append(peer.error)
        saw.set()

    rec = tmp_path / "x.mcap"
    with upstream(script) as up, running_proxy(up.address, rec) as proxy:
        sock = connect(proxy.port)
        sock.sendall(REQ)
        assert up.accepted.acquire(timeout=10)
        reset(sock)
        assert saw.wait(10)
    assert isinstance(upstream_saw[0], ConnectionResetError)
    assert closed_as(rec).startswith("reset by client")


def test_a_controller_reset_reaches_the_client_as_a_reset(tmp_path: Path) -> None:
    def script(peer: Peer) -> None:
        peer.sock.sendall(REP)
        recv_exact(peer.sock, len(REQ))
        reset(peer.sock)

    rec = tmp_path / "x.mcap"
    with upstream(script) as up, running_proxy(up.address, rec) as proxy:
        sock = connect(proxy.port)
        assert recv_exact(sock, len(REP)) == REP
        sock.sendall(REQ)
        peer = Peer(sock)
        peer.read_all()
        sock.close()
    assert isinstance(peer.error, ConnectionResetError)
    assert closed_as(rec).startswith("reset by controller")


def test_unreachable_upstream_closes_the_client_and_the_proxy_keeps_serving(tmp_path: Path) -> None:
    dead = socket.socket()
    dead.bind(("127.0.0.1", 0))
    address = dead.getsockname()[:2]
    dead.close()  # nothing listens there any more
    rec = tmp_path / "x.mcap"
    lines: list[str] = []
    with running_proxy(address, rec, log=lines.append) as proxy:
        for _ in range(3):
            sock = connect(proxy.port)
            peer = Peer(sock)
            peer.read_all()  # the proxy closes the client's connection
            assert bytes(peer.received) == b""
            sock.close()
        assert proxy.stats.refused == 3
    back = list(read_mcap(rec))
    assert events(back) == [(None, "open"), (None, "refused")] * 3
    refused = back[1].item
    assert isinstance(refused, ConnEvent) and "unreachable" in refused.detail and str(address[1]) in refused.detail
    assert sum("refused" in line for line in lines) == 3


def test_a_slow_reader_is_relayed_with_flow_control_and_no_loss(tmp_path: Path, buffering: str) -> None:
    """Also: regions of the shared buffer the slow side's transport still holds are not reused."""
    big = mixed_stream(random.Random(11), 200_000) * 80  # 16 MB: more than the kernel buffers hold

    def script(peer: Peer) -> None:
        peer.sock.sendall(big)  # far more than the proxy's buffers: it must pause reading, not drop
        peer.sock.shutdown(socket.SHUT_WR)
        peer.read_all()

    with upstream(script) as up, running_proxy(up.address, tmp_path / "x.mcap") as proxy:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
        sock.connect((proxy.host, proxy.port))
        # the client reads nothing until the proxy has had to stop reading the upstream
        deadline = time.monotonic() + 20
        while proxy.stats.pauses == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proxy.stats.pauses > 0
        got = bytearray()
        while chunk := sock.recv(997):  # then a slow reader: small reads
            got += chunk
        sock.close()
        check_buffering(proxy, buffering)
    assert sha(bytes(got)) == sha(big)
    back = list(read_mcap(tmp_path / "x.mcap"))
    assert stream_of(back, 1, Direction.S2C) == big


@pytest.mark.parametrize("loop", ["asyncio", "uvloop"])
def test_bytes_a_transport_still_holds_are_not_overwritten_by_other_traffic(
    tmp_path: Path, loop: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A client that reads nothing: the relay's transport to it keeps part of what it was given (uvloop
    keeps a view of the shared buffer itself).  Meanwhile a second connection streams more than the
    shared buffer holds through it; the first client must still get its bytes exactly."""
    from proto_probe.proxy import recorder

    if loop == "uvloop":
        pytest.importorskip("uvloop")
    monkeypatch.setenv("PROTO_PROBE_UVLOOP", "1" if loop == "uvloop" else "0")
    monkeypatch.setenv("PROTO_PROBE_SHARED", "1")
    slow_data = mixed_stream(random.Random(21), 200_000) * 80  # 16 MB: more than the kernel buffers hold
    fast_data = mixed_stream(random.Random(22), 200_000) * (recorder.SHARED_SIZE // 200_000 + 2)

    def script(peer: Peer) -> None:
        role = recv_exact(peer.sock, 1)
        if role == b"S":  # stream to a client that does not read yet
            peer.sock.sendall(slow_data)
            peer.sock.shutdown(socket.SHUT_WR)
            peer.read_all()
        else:
            echo(peer)

    with upstream(script) as up, running_proxy(up.address, tmp_path / "x.mcap") as proxy:
        slow = socket.socket()
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
        slow.connect((proxy.host, proxy.port))
        slow.sendall(b"S")
        deadline = time.monotonic() + 20
        while proxy.stats.pauses == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proxy.stats.pauses > 0  # the transport to the slow client holds bytes it could not write
        fast = run_exchange(proxy.port, b"E" + fast_data, len(fast_data), random.Random(5))  # the role is not echoed
        assert fast.digest == sha(fast_data)
        got = bytearray()
        while chunk := slow.recv(1 << 16):
            got += chunk
        slow.close()
        assert proxy.relay.recorder.reads["shared_bytes"] > recorder.SHARED_SIZE  # the buffer was used over again
    assert got == slow_data
    back = list(read_mcap(tmp_path / "x.mcap"))
    assert stream_of(back, 1, Direction.S2C) == slow_data and stream_of(back, 2, Direction.S2C) == fast_data


def test_a_recorder_behind_pauses_the_relay_and_nothing_is_lost(tmp_path: Path) -> None:
    """The recording goes to a FIFO nobody reads yet: the recorder stalls, the relay must stop reading
    (bounded memory) rather than drop anything, and go on once the recorder catches up."""
    from proto_probe.proxy.recorder import HIGH_WATER, PIPE_SIZE

    fifo = tmp_path / "rec.mcap"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # so that the proxy can open it for writing
    frames = [encode(0x4803, b'{"conveyorID":%d,"pad":"%s"}' % (i, b"x" * (i % 200))) for i in range(60_000)]
    big = b"".join(frames)  # ~9 MB each way: more than the feed's pipe, its buffer and the FIFO hold together
    assert len(big) > HIGH_WATER + PIPE_SIZE

    def send_all(sock: socket.socket) -> None:
        sock.sendall(big)
        sock.shutdown(socket.SHUT_WR)

    def drain() -> bytes:
        saved = bytearray()
        while chunk := os.read(reader, 1 << 16):
            saved += chunk
        return bytes(saved)

    with ThreadPoolExecutor(2) as pool, upstream(echo) as up:  # the threads' errors are raised in result()
        with running_proxy(up.address, fifo) as proxy:
            sock = connect(proxy.port)
            peer = Peer(sock)
            reading = peer.start_reading()
            sent = pool.submit(send_all, sock)
            deadline = time.monotonic() + 30
            while proxy.stats.waits == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert proxy.stats.waits > 0  # the relay stopped reading: the recorder is behind
            assert len(peer.received) < len(big)  # and so the echo stalled too
            os.set_blocking(reader, True)
            drained = pool.submit(drain)
            reading.join(60)
            sent.result(timeout=10)
            assert peer.error is None and sha(bytes(peer.received)) == sha(big)
        saved = drained.result(timeout=30)  # the proxy is stopped: the recording is finished
    os.close(reader)
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(saved)
    back = list(read_mcap(copy))
    for direction in (Direction.C2S, Direction.S2C):
        assert stream_of(back, 1, direction) == big
        assert sum(1 for r in back if r.dir == direction and isinstance(r.item, Frame)) == len(frames)


def test_a_lower_payload_limit_reports_long_frames_and_still_relays_them(tmp_path: Path) -> None:
    long_frame = encode(0x4803, b'{"pad":"' + b"x" * 3000 + b'"}')
    rec = tmp_path / "x.mcap"
    with upstream(echo) as up, running_proxy(up.address, rec, max_payload=2000) as proxy:
        done = run_exchange(proxy.port, long_frame + REQ, len(long_frame + REQ), random.Random(3))
        assert bytes(done.received) == long_frame + REQ
    items = [r.item for r in read_mcap(rec) if r.dir == Direction.C2S and not isinstance(r.item, ConnEvent)]
    assert [type(i).__name__ for i in items] == ["LengthExceeded", "Frame"]
    assert items[0].raw == long_frame and "length <= 2000" in str(items[0])


# -- the command line ----------------------------------------------------------------------


@pytest.fixture
def echo_upstream() -> Iterator[tuple[str, int]]:
    with upstream(echo) as up:
        yield up.address


@pytest.mark.parametrize(("sig", "group"), [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)])
def test_cli_stops_on_a_signal_and_finishes_the_recording(
    tmp_path: Path, echo_upstream: tuple[str, int], sig: int, group: bool
) -> None:
    """SIGTERM, SIGINT, and a terminal's Ctrl-C (SIGINT to the whole process group)."""
    rec = tmp_path / "cli.mcap"
    proc, port = start_proxy_cli("--upstream", f"127.0.0.1:{echo_upstream[1]}", "--record", str(rec), session=group)
    try:
        done = run_exchange(port, REQ + b"junk" + REQ, 2 * len(REQ) + 4, random.Random(1))
        assert bytes(done.received) == REQ + b"junk" + REQ
        open_sock = connect(port)  # still open when the proxy stops
        open_sock.sendall(REQ)
        assert recv_exact(open_sock, len(REQ)) == REQ
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert "conn 1 open: 127.0.0.1:" in out and re.search(r"conn 1 closed: .*c2s 2 frames, s2c 2 frames, 2 errors", out)
    assert "conn 2 closed (proxy stopped)" in out
    assert re.search(r"stopped: 2 connection\(s\); c2s 3 frames, s2c 3 frames; 2 decode error\(s\)", out)
    with rec.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes
    back = list(read_mcap(rec))
    assert events(back, 2) == [(None, "open"), (None, "close")]
    assert back[-1].item == ConnEvent("close", "proxy stopped")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--record", "{dir}/x.mcap"), "--upstream"),
        (("--upstream", "nowhere", "--record", "{dir}/x.mcap"), "bad --upstream address 'nowhere'"),
        (("--upstream", "127.0.0.1:70000", "--record", "{dir}/x.mcap"), "port must be 0-65535"),
        (("--upstream", "127.0.0.1:1", "--record", "{dir}/no/such/dir.mcap"), "cannot write recording"),
        (("--listen", "127.0.0.1:{busy}", "--upstream", "127.0.0.1:1", "--record", "{dir}/x.mcap"), "cannot listen on"),
    ],
    ids=["no-upstream", "bad-address", "bad-port", "unwritable-recording", "busy-port"],
)
def test_cli_usage_errors_exit_2_with_one_line(
    tmp_path: Path, cli: CliRunner, args: tuple[str, ...], needle: str
) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        proc = cli("proxy", *(a.format(dir=tmp_path, busy=busy.getsockname()[1]) for a in args))
    assert proc.returncode == 2 and needle in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_a_full_disk_stops_the_recording_not_the_relay(tmp_path: Path) -> None:
    lines: list[str] = []
    with upstream(echo) as up, running_proxy(up.address, "/dev/full", log=lines.append) as proxy:  # ENOSPC
        done = run_exchange(proxy.port, REQ * 50, len(REQ) * 50, random.Random(2))
        assert bytes(done.received) == REQ * 50
        again = run_exchange(proxy.port, REQ, len(REQ), random.Random(3))  # and it goes on serving
        assert bytes(again.received) == REQ
    assert proxy.relay.recorder.failed is not None and "No space left on device" in proxy.relay.recorder.failed
    assert (
        sum(
            "recording stopped (OSError: [Errno 28] No space left on device); relaying goes on" in line
            for line in lines
        )
        == 1
    )


def test_a_killed_recorder_stops_the_recording_not_the_relay(tmp_path: Path) -> None:
    lines: list[str] = []
    with upstream(echo) as up, running_proxy(up.address, tmp_path / "x.mcap", log=lines.append) as proxy:
        before = run_exchange(proxy.port, REQ * 5, len(REQ) * 5, random.Random(1))
        assert bytes(before.received) == REQ * 5
        pid = proxy.relay.recorder.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)  # the OOM killer's choice, say
        for seed in range(3):
            after = run_exchange(proxy.port, REQ * 50, len(REQ) * 50, random.Random(seed))
            assert bytes(after.received) == REQ * 50
    assert (
        sum(
            "recording stopped (the recorder process ended unexpectedly (exit status -9)); relaying goes on" in line
            for line in lines
        )
        == 1
    )
    assert any(re.search(r"conn \d closed: .*\(not recorded\)", line) for line in lines)
    recorded = [r.conn for r in read_mcap(tmp_path / "x.mcap") if isinstance(r.item, Frame)]
    assert set(recorded) <= {1} and len(recorded) <= 10  # what the recorder had written before it died


def test_a_failing_record_sink_does_not_break_the_relay(tmp_path: Path) -> None:
    def broken(record: Record) -> None:
        if isinstance(record.item, Frame):
            raise OSError(28, "No space left on device")

    lines: list[str] = []
    with upstream(echo) as up, running_proxy(up.address, None, sinks=[broken], log=lines.append) as proxy:
        done = run_exchange(proxy.port, REQ * 50, len(REQ) * 50, random.Random(2))
        assert bytes(done.received) == REQ * 50
    assert proxy.relay.recorder.failed == "OSError: [Errno 28] No space left on device"
    assert any("recording stopped (OSError" in line for line in lines)


def test_running_proxy_on_a_busy_port_is_a_usage_error(tmp_path: Path) -> None:
    from proto_probe.errors import UsageError

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with (
            pytest.raises(UsageError, match=r"cannot listen on 127\.0\.0\.1"),
            running_proxy(("127.0.0.1", 1), tmp_path / "x.mcap", listen=busy.getsockname()[:2]),
        ):
            pass
    finally:
        busy.close()
