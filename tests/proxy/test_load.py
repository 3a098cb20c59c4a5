"""The proxy under load and faults, on real sockets: 200 connections at once, byte-exact and recorded
in full; and, while others are served, a controller dying mid-frame, clients resetting, trickling a
byte at a time and never reading.  The proxy survives all of them and the recording stays readable
(docs/reliability/load.md has the figures)."""

from __future__ import annotations

import hashlib
import random
import socket
import threading
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mcap.reader import make_reader

from proto_probe.proxy.thread import RunningProxy, running_proxy
from proto_probe.recording.reader import read_mcap
from proto_probe.trace.records import ConnEvent, Direction
from proto_probe.wire.frame import DecodeError, encode
from tests.helpers.captures import stream_of
from tests.helpers.tcppeers import Peer, mixed_stream, recv_exact, reset, send_chunked, upstream

WAIT = 60.0  #: upper bound for anything to happen on a busy machine (never a synchronisation)
REP = encode(0x4803, b'{"robot":1,"conveyorID":1}')
HALF = REP[: len(REP) // 2]


def sha(data: bytes | bytearray) -> str:
    return hashlib.sha256(data).hexdigest()


def role(name: str) -> bytes:
    """The first frame of a client: tells the upstream how to behave on that connection."""
    return encode(0x4802, f'{{"robot":1,"role":"{name:<8}"}}'.encode())


ROLE_SIZE = len(role("echo"))


def raw_streams(path: Path) -> dict[tuple[int, str], bytes]:
    """Per connection and direction, the raw channels' bytes, read by the mcap library (CRCs checked)."""
    parts: dict[tuple[int, str], list[bytes]] = defaultdict(list)
    with path.open("rb") as f:
        for _, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            if channel.topic.startswith("/raw/"):
                parts[(int(channel.metadata["conn"]), channel.metadata["dir"])].append(message.data)
    return {key: b"".join(chunks) for key, chunks in parts.items()}


class Controller:
    """The upstream: what each connection does is named by its client's first frame (`role`)."""

    def __init__(self) -> None:
        self.flooded = threading.Event()
        self.flood_sent = 0

    def __call__(self, peer: Peer) -> None:
        first = recv_exact(peer.sock, ROLE_SIZE)
        peer.received += first
        name = first[first.index(b'"role":"') + 8 :].split(b'"')[0].strip().decode()
        if name == "echo":
            peer.sock.sendall(first)
            while chunk := peer.sock.recv(1 << 16):
                peer.received += chunk
                peer.sock.sendall(chunk)
            peer.ended.set()
            peer.sock.shutdown(socket.SHUT_WR)
        elif name == "die":  # a controller killed in the middle of writing a frame
            peer.sock.sendall(HALF)
            recv_exact(peer.sock, 1)  # the client has the half frame (so it is not lost to the RST)
            reset(peer.sock)
        elif name == "flood":  # for a client that never reads: as much as the proxy will take
            big = encode(0x4803, b'{"robot":1,"conveyorID":1,"pad":"' + b"x" * 16000 + b'"}')
            block = big * 4  # large frames: the recorder's work is per frame, and the point is the bytes
            peer.sock.settimeout(3.0)  # a send stalled this long: the proxy stopped taking
            try:
                while self.flood_sent < 256 << 20:
                    self.flood_sent += peer.sock.send(block)
            except TimeoutError:
                pass
            finally:
                self.flooded.set()
            peer.read_all()


def echo_client(port: int, data: bytes, seed: int, start: threading.Barrier | None = None) -> Peer:
    """Connect, (wait for the others,) send ``role("echo") + data`` in random chunks while reading,
    half-close, read to the end: what came back."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
    peer = Peer(sock)
    reader = peer.start_reading()
    if start is not None:
        start.wait(WAIT)
    sock.sendall(role("echo"))
    send_chunked(sock, data, random.Random(seed), max_chunk=2048)
    sock.shutdown(socket.SHUT_WR)
    reader.join(WAIT)
    sock.close()
    assert peer.ended.is_set() and peer.error is None, peer.error
    return peer


def check_echoes(proxy: RunningProxy, rec: Path, sent: dict[int, bytes], got: dict[int, Peer]) -> None:
    """Each echo connection byte-exact at both ends and recorded in full (our reader, the mcap library)."""
    for i, data in sent.items():
        assert sha(got[i].received) == sha(role("echo") + data), i
    back = list(read_mcap(rec))
    raw = raw_streams(rec)
    by_c2s: dict[str, int] = {}
    for conn in {r.conn for r in back}:
        c2s = stream_of(back, conn, Direction.C2S)
        assert raw.get((conn, "c2s"), b"") == c2s
        assert raw.get((conn, "s2c"), b"") == stream_of(back, conn, Direction.S2C)
        by_c2s[sha(c2s)] = conn
    for data in sent.values():
        conn = by_c2s[sha(role("echo") + data)]  # its own connection, whole
        assert stream_of(back, conn, Direction.S2C) == role("echo") + data
        kinds = [r.item.kind for r in back if r.conn == conn and isinstance(r.item, ConnEvent)]
        assert kinds[0] == "open" and kinds[-1] == "close" and kinds.count("half_close") == 2


def test_200_connections_at_once_are_relayed_byte_exact_and_recorded_in_full(tmp_path: Path) -> None:
    n = 200
    rng = random.Random(15)
    sent = {i: mixed_stream(rng, rng.randint(8_000, 24_000)) for i in range(n)}
    start = threading.Barrier(n)  # every connection is open before any sends: 200 held at once
    rec = tmp_path / "load.mcap"
    controller = Controller()
    with upstream(controller) as up, running_proxy(up.address, rec) as proxy:
        with ThreadPoolExecutor(n) as pool:
            futures = {i: pool.submit(echo_client, proxy.port, sent[i], i, start) for i in sent}
            got = {i: f.result(WAIT * 2) for i, f in futures.items()}
        assert proxy.stats.connections == n
        assert len(up.peers) == n
        for peer in up.peers:  # what the controller got, hashed at its end
            assert peer.ended.wait(WAIT)
        assert sorted(sha(p.received) for p in up.peers) == sorted(sha(role("echo") + d) for d in sent.values())
    assert proxy.relay.recorder.failed is None
    check_echoes(proxy, rec, sent, got)


def test_faults_on_some_connections_leave_the_others_served_and_the_recording_readable(tmp_path: Path) -> None:
    rng = random.Random(16)
    sent = {i: mixed_stream(rng, rng.randint(20_000, 60_000)) for i in range(40)}
    rec = tmp_path / "faults.mcap"
    controller = Controller()
    with upstream(controller) as up, running_proxy(up.address, rec) as proxy:
        port = proxy.port
        # a client that never reads, with the controller sending all it can: flow control must hold it
        stuck = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
        stuck.sendall(role("flood"))
        # a slowloris client: one frame, a byte at a time (a short interval: the point is the others meanwhile)
        slow = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
        slow_peer = Peer(slow)
        slow_reader = slow_peer.start_reading()
        slow.sendall(role("echo"))
        trickled = encode(0x4805, b'{"robot":1,"conveyorID":2}')

        def trickle() -> None:
            for byte in trickled:
                slow.send(bytes([byte]))
                time.sleep(0.02)  # the trickle's pace, not a synchronisation
            slow.shutdown(socket.SHUT_WR)

        trickler = threading.Thread(target=trickle, daemon=True)
        trickler.start()
        with ThreadPoolExecutor(len(sent) + 4) as pool:
            echoes = {i: pool.submit(echo_client, port, sent[i], i) for i in sent}
            dead: list[Peer] = []
            for _ in range(2):  # the controller dies mid-frame
                sock = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
                sock.sendall(role("die"))
                peer = Peer(sock, bytearray(recv_exact(sock, len(HALF))))
                sock.sendall(b"k")
                peer.read_all()
                sock.close()
                dead.append(peer)
            for _ in range(2):  # the client resets, half a frame sent, a reply coming
                sock = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
                sock.sendall(role("echo") + REP[:7])
                assert recv_exact(sock, ROLE_SIZE) == role("echo")
                reset(sock)
            got = {i: f.result(WAIT * 2) for i, f in echoes.items()}
        assert controller.flooded.wait(WAIT)
        print(f"flood: {controller.flood_sent / 2**20:.1f} MiB taken before the never-reading client stalled it")
        # held, not buffered: what the proxy took is what the sockets' buffers hold, the proxy's own a read or so
        assert controller.flood_sent < 48 << 20, controller.flood_sent
        links = list(proxy.relay.links.values())
        assert links and all(link.client is None or link.client.get_write_buffer_size() <= 1 << 20 for link in links), [
            link.client.get_write_buffer_size() for link in links if link.client is not None
        ]
        trickler.join(WAIT)
        slow_reader.join(WAIT)
        assert bytes(slow_peer.received) == role("echo") + trickled
        after = echo_client(port, b"after the faults", 99)  # and it still serves a new one
        assert bytes(after.received) == role("echo") + b"after the faults"
        reset(stuck)
        deadline = time.monotonic() + WAIT  # (else the proxy's stop may end it first, "proxy stopped")
        while proxy.relay.links and time.monotonic() < deadline:
            time.sleep(0.05)  # polling for the proxy to see the reset, bounded
    assert all(bytes(p.received) == HALF and isinstance(p.error, ConnectionResetError) for p in dead), dead
    assert proxy.relay.recorder.failed is None
    check_echoes(proxy, rec, {**sent, 99: b"after the faults"}, {**got, 99: after})
    back = list(read_mcap(rec))
    closes = [r.item.detail for r in back if isinstance(r.item, ConnEvent) and r.item.kind == "close"]
    assert sum(d.startswith("reset by controller") for d in closes) == 2
    assert sum(d.startswith("reset by client") for d in closes) == 3, closes  # the two resets and the stuck client
    assert len(closes) == proxy.stats.connections == len(sent) + 7
    cut = [(r.dir, r.item.raw) for r in back if isinstance(r.item, DecodeError)]
    # each dead controller's half frame, each resetting client's, recorded as the truncated frames they are
    # (a resetting client's may be echoed before its reset, or not)
    assert cut.count((Direction.S2C, HALF)) == 2 and cut.count((Direction.C2S, REP[:7])) == 2
