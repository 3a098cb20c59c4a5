"""Relay throughput and added latency of the recording proxy, side by side with socat and a direct connection.

Targets (issue: recorder): throughput >= 50 % of socat's relaying the same traffic, and added p99
latency per request/reply under 1 ms at 1,000 requests/s, while recording.

One run measures three paths to the same upstream (an echo server in its own process, so that
a reply is the request's bytes sent back):

    direct   client -> upstream
    socat    client -> socat TCP-LISTEN,fork TCP:upstream -> upstream
    proxy    client -> proto-probe proxy --record bench.mcap -> upstream

Throughput, two ways: (1) the client streams frames of the protocol (valid frames, so that the
proxy decodes and records every one of them) as fast as the path takes them and reads the echo
back; MB/s is what is carried each way; (2) closed-loop request/reply: ``--clients``
connections each send a request and wait for its reply, requests/s over all of them.
Latency: one request frame every millisecond, each timed from send to its echo; p50/p99 per
path, and the proxy's p99 minus the direct p99.  Loopback only, bounded loops.

    python bench/bench_proxy.py [--mb MB] [--requests N]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from proto_probe.frame import encode

SRC = Path(__file__).resolve().parents[1] / "src"


def _echo_server(port_out: multiprocessing.connection.Connection) -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(64)
    port_out.send(srv.getsockname()[1])

    def handle(conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        buf = bytearray(1 << 18)
        view = memoryview(buf)
        while n := conn.recv_into(buf):
            conn.sendall(view[:n])
        conn.shutdown(socket.SHUT_WR)
        conn.close()

    while True:
        conn, _ = srv.accept()
        threading.Thread(target=handle, args=(conn,), daemon=True).start()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_listening(port: int, proc: subprocess.Popen[bytes], timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"relay exited with {proc.returncode}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listening on {port}")


@contextmanager
def relay(kind: str, upstream: int, workdir: Path) -> Iterator[int]:
    if kind == "direct":
        yield upstream
        return
    port = _free_port()
    if kind == "socat":
        cmd = ["socat", f"TCP-LISTEN:{port},bind=127.0.0.1,reuseaddr,fork", f"TCP:127.0.0.1:{upstream}"]
        env = None
    else:
        cmd = [sys.executable, "-m", "proto_probe", "proxy", "--listen", f"127.0.0.1:{port}",
               "--upstream", f"127.0.0.1:{upstream}", "--record", str(workdir / "bench.mcap")]
        env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        _wait_listening(port, proc)
        yield port
    finally:
        proc.terminate()
        proc.wait(30)


def throughput(port: int, stream: bytes) -> float:
    """MB/s of payload carried each way: ``stream`` sent, its echo read back in full."""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    done = threading.Event()
    got = 0

    def reader() -> None:
        nonlocal got
        buf = bytearray(1 << 18)
        while got < len(stream) and (n := sock.recv_into(buf)):
            got += n
        done.set()

    th = threading.Thread(target=reader)
    t0 = time.perf_counter()
    th.start()
    view = memoryview(stream)
    for i in range(0, len(stream), 1 << 16):
        sock.sendall(view[i:i + (1 << 16)])
    th.join(120)
    dt = time.perf_counter() - t0
    sock.close()
    if got != len(stream):
        raise RuntimeError(f"echo incomplete: {got} of {len(stream)} bytes")
    return len(stream) / dt / 1e6


def round_trips(port: int, clients: int, seconds: float) -> float:
    """Requests/s of ``clients`` connections each sending a request and waiting for its reply (closed loop)."""
    frame = encode(0x4807, b'{"robot":1,"conveyorID":1}')
    counts = [0] * clients
    stop = time.perf_counter() + seconds

    def client(i: int) -> None:
        sock = socket.create_connection(("127.0.0.1", port))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while time.perf_counter() < stop:
            sock.sendall(frame)
            _recv_exact(sock, len(frame))
            counts[i] += 1
        sock.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join(seconds + 30)
    return sum(counts) / (time.perf_counter() - t0)


def latency(port: int, requests: int, rate: float) -> list[float]:
    """Round-trip times (s) of ``requests`` request frames sent at ``rate`` per second."""
    frame = encode(0x4807, b'{"robot":1,"conveyorID":1}')
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for _ in range(50):  # warm up
        sock.sendall(frame)
        _recv_exact(sock, len(frame))
    rtts = []
    period = 1.0 / rate
    next_t = time.perf_counter()
    for _ in range(requests):
        now = time.perf_counter()
        if now < next_t:
            time.sleep(next_t - now)
        t0 = time.perf_counter()
        sock.sendall(frame)
        _recv_exact(sock, len(frame))
        rtts.append(time.perf_counter() - t0)
        next_t += period
    sock.close()
    return rtts


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise RuntimeError("connection closed")
        buf += chunk
    return buf


def pct(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(p / 100 * len(s)))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mb", type=float, default=64, help="MB streamed each way per throughput case")
    ap.add_argument("--requests", type=int, default=3000, help="requests per latency case (at 1,000/s)")
    ap.add_argument("--clients", type=int, default=4, help="connections of the closed-loop request/reply case")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of the closed-loop case")
    ap.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    args = ap.parse_args()
    if shutil.which("socat") is None:
        print("socat is not installed (Debian package socat)", file=sys.stderr)
        return 2
    small = encode(0x4803, json.dumps({"robot": 1, "conveyorID": 1, "conveyor": {
        "encoderValue": 72361.0, "userCoord": 1, "encoderDirection": 1, "encoderResolution": 0.0254,
        "maxEncoderValue": 2147483647, "minEncoderValue": -2147483648, "posRecordMode": 0,
        "speed": 120.5}, "detectSrc": {"type": 1, "DINum": 3, "globalVarNum": 0},
        "pad": "x" * 300}).encode())
    large = encode(0x4832, json.dumps({"robot": 1, "conveyorID": 1, "posToMove": [
        [round(i * 0.731 + j, 4) for j in range(7)] for i in range(1000)]}).encode()[:60000].rsplit(b"]", 1)[0]
        + b"]]}")
    cases = {f"small frames ({len(small)} B)": small, f"large frames ({len(large)} B)": large}
    parent, child = multiprocessing.Pipe()
    server = multiprocessing.Process(target=_echo_server, args=(child,), daemon=True)
    server.start()
    upstream = parent.recv()
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("direct", "socat", "proxy"):
            with relay(kind, upstream, Path(tmp)) as port:
                row: dict[str, float] = {}
                for label, frame in cases.items():
                    stream = frame * max(1, int(args.mb * 1e6 / len(frame)))
                    row[label] = max(throughput(port, stream) for _ in range(2))
                row["req/s"] = round_trips(port, args.clients, args.seconds)
                rtts = latency(port, args.requests, 1000.0)
                row["p50_ms"], row["p99_ms"] = pct(rtts, 50) * 1e3, pct(rtts, 99) * 1e3
                results[kind] = row
            if kind == "proxy":
                size = (Path(tmp) / "bench.mcap").stat().st_size
                print(f"proxy recording: {size / 1e6:.1f} MB")
    server.kill()
    print(f"{'path':8} " + "  ".join(f"{label:>24}" for label in cases)
          + f"  {f'{args.clients} clients req/s':>18}  {'p50 ms':>8}  {'p99 ms':>8}")
    for kind, row in results.items():
        print(f"{kind:8} " + "  ".join(f"{row[label]:>19.1f} MB/s" for label in cases)
              + f"  {row['req/s']:>18,.0f}  {row['p50_ms']:8.3f}  {row['p99_ms']:8.3f}")
    for label in [*cases, "req/s"]:
        p, s, d = results["proxy"][label], results["socat"][label], results["direct"][label]
        verdict = "meets" if p >= 0.5 * s else "MISSES"
        name = f"request/reply, {args.clients} clients" if label == "req/s" else label
        print(f"{name}: proxy/socat {p / s:.0%} (target >= 50 %: {verdict}), proxy/direct {p / d:.0%}")
    added = results["proxy"]["p99_ms"] - results["direct"]["p99_ms"]
    verdict = "meets" if added < 1.0 else "MISSES"
    print(f"added p99 latency at 1,000 requests/s: proxy {added:.3f} ms (target < 1 ms: {verdict}), "
          f"socat {results['socat']['p99_ms'] - results['direct']['p99_ms']:.3f} ms")
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
