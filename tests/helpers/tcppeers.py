"""Real TCP peers for the proxy tests: a scripted upstream server and a client, on 127.0.0.1."""

from __future__ import annotations

import contextlib
import hashlib
import os
import random
import re
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from proto_probe.wire.frame import encode


@dataclass
class Peer:
    """What one end of a connection received, and how its stream ended."""

    sock: socket.socket
    received: bytearray = field(default_factory=bytearray)
    ended: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.received).hexdigest()

    def read_all(self) -> None:
        """Read until EOF or an error (kept in ``error``); sets ``ended``."""
        try:
            while chunk := self.sock.recv(1 << 16):
                self.received += chunk
        except OSError as exc:
            self.error = exc
        finally:
            self.ended.set()

    def start_reading(self) -> threading.Thread:
        th = threading.Thread(target=self.read_all, daemon=True)
        th.start()
        return th


def recv_exact(sock: socket.socket, n: int) -> bytes:
    """Exactly ``n`` bytes (TCP may deliver them in pieces); fewer only if the stream ends."""
    buf = b""
    while len(buf) < n and (chunk := sock.recv(n - len(buf))):
        buf += chunk
    return buf


def send_chunked(sock: socket.socket, data: bytes, rng: random.Random, max_chunk: int = 4096) -> None:
    """Send ``data`` in random-sized writes (1 .. max_chunk bytes)."""
    view = memoryview(data)
    pos = 0
    while pos < len(data):
        n = rng.randint(1, max_chunk)
        sock.sendall(view[pos : pos + n])
        pos += n


def reset(sock: socket.socket) -> None:
    """Close with an RST instead of a FIN."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


Script = Callable[[Peer], None]


class Upstream:
    """A TCP server; each accepted connection gets a `Peer` and runs ``script(peer)`` in a thread.

    A script's socket errors end it quietly (a peer may reset the connection: the tests assert what
    each end saw); anything else it raises (a failed assert) is kept in ``failures`` and raised
    in the test's thread by `upstream` when the test's own body is done."""

    def __init__(self, script: Script) -> None:
        self.script = script
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(128)
        self.address: tuple[str, int] = self.server.getsockname()[:2]
        self.peers: list[Peer] = []
        self.accepted = threading.Semaphore(0)
        self.failures: list[BaseException] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._acceptor = threading.Thread(target=self._accept, daemon=True)
        self._acceptor.start()

    def _accept(self) -> None:
        while True:
            try:
                sock, _ = self.server.accept()
            except OSError:
                return
            peer = Peer(sock)
            with self._lock:
                self.peers.append(peer)
            th = threading.Thread(target=self._run, args=(peer,), daemon=True)
            self._threads.append(th)
            th.start()
            self.accepted.release()

    def _run(self, peer: Peer) -> None:
        try:
            self.script(peer)
        except OSError:
            pass
        except BaseException as exc:  # raised in the test's thread (`upstream`)
            with self._lock:
                self.failures.append(exc)

    def close(self) -> None:
        self.server.close()
        for th in self._threads:
            th.join(10)
        for peer in self.peers:
            peer.sock.close()


@contextlib.contextmanager
def upstream(script: Script) -> Iterator[Upstream]:
    server = Upstream(script)
    try:
        yield server
    finally:
        server.close()
    if server.failures:  # the body passed: a script's failure is the test's
        raise server.failures[0]


def echo(peer: Peer) -> None:
    """Send back everything received; half-close after the client's EOF."""
    while chunk := peer.sock.recv(1 << 16):
        peer.received += chunk
        peer.sock.sendall(chunk)
    peer.ended.set()
    peer.sock.shutdown(socket.SHUT_WR)


def mixed_stream(rng: random.Random, size: int) -> bytes:
    """Frames of the protocol with everything a broken peer sends mixed in."""
    out = bytearray()
    while len(out) < size:
        kind = rng.random()
        if kind < 0.6:
            pad = "x" * rng.randint(0, 300)
            payload = f'{{"robot":{rng.randint(1, 4)},"conveyorID":{rng.randint(1, 9)},"pad":"{pad}"}}'.encode()
            out += encode(rng.choice([0x4802, 0x4803, 0x4807, 0x4808, 0x7266, 0x9999]), payload)
        elif kind < 0.7:
            out += rng.randbytes(rng.randint(1, 50))  # garbage (may hold stray sync bytes)
        elif kind < 0.78:
            bad = bytearray(encode(0x4802, b'{"robot":1}'))
            bad[-1] ^= 0x55
            out += bad  # CRC mismatch
        elif kind < 0.84:
            out += encode(0x4802, b"{not json")  # valid envelope, payload not JSON
        elif kind < 0.88:
            out += encode(0x4805, b"\xff\xfe")  # payload not UTF-8
        elif kind < 0.92:
            out += b"Nf\xff\xff\x48\x02"  # a header declaring more than a smaller limit allows
        elif kind < 0.96:
            out += encode(0x4815)  # empty payload
        else:
            out += encode(0x4802, b'{"robot":1}')[: rng.randint(1, 10)]  # a partial frame
    return bytes(out)


def start_proxy_cli(*args: str, session: bool = False) -> tuple[subprocess.Popen[str], int]:
    """``proto-probe proxy --listen 127.0.0.1:0 ARGS...`` as a process on this checkout's sources,
    and the port it says it listens on."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "proto_probe", "proxy", "--listen", "127.0.0.1:0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=session,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    assert match, (line, proc.stderr.read() if proc.poll() is not None and proc.stderr else "")
    return proc, int(match.group(1))
