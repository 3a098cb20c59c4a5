"""Relay throughput and added latency of the recording proxy, side by side with socat and a direct connection.

Targets (issue: recorder): throughput >= 50 % of socat's relaying the same traffic, and added p99
latency per request/reply under 1 ms at 1,000 requests/s, while recording.

One run measures three paths to the same upstream (an echo server in its own process, so that
a reply is the request's bytes sent back):

    direct   client -> upstream
    socat    client -> socat TCP-LISTEN,fork TCP:upstream -> upstream
    proxy    client -> proto-probe proxy --record bench.mcap -> upstream

Throughput, two ways: (1) the client streams frames of the protocol (valid frames, so that the
proxy decodes and records every one of them; a pool of distinct ones, sent over and over) as
fast as the path takes them and reads the echo back; MB/s is what is carried each way.  The
paths take turns, ``--rounds`` rounds of every case over every path (so that they are measured
close together: this shared machine's speed drifts); a path's figure is the median of its
rounds, the ratio to socat the median of the rounds' ratios.  (2) closed-loop request/reply: ``--clients``
connections each send a request and wait for its reply, requests/s over all of them.
Latency: one request frame every millisecond, each timed from send to its echo; p50/p99 per
path, and the proxy's p99 minus the direct p99.  Loopback only, bounded loops.

The proxy records in a process of its own, which may lag behind the relay by its bounded
backlog (a few MiB): so after each case the bench also waits until the recording on disk
holds every frame relayed (counted from the MCAP's message indexes as the file grows) and
prints that lag (it includes up to the 0.5 s flush interval) and the rate at which the
traffic was recorded.  When the proxy has stopped, the whole recording is read back with
``read_mcap`` and checked against what was sent: every frame, both ways, no decode error.

The proxy runs on uvloop when it is installed (``--asyncio``: on asyncio's own loop).

    python bench/bench_proxy.py [--mb MB] [--rounds N] [--requests N] [--asyncio]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from proto_probe.recording.reader import read_mcap
from proto_probe.trace.records import Direction
from proto_probe.wire.frame import DecodeError, Frame, encode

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


def event_loop(asyncio_only: bool) -> str:
    """The event loop the proxy will run on (uvloop when installed, unless told otherwise)."""
    if asyncio_only:
        return "asyncio"
    try:
        import uvloop
    except ImportError:
        return "asyncio (uvloop not installed)"
    return f"uvloop {uvloop.__version__}"


@contextmanager
def relay(kind: str, upstream: int, workdir: Path, asyncio_only: bool = False) -> Iterator[int]:
    if kind == "direct":
        yield upstream
        return
    port = _free_port()
    if kind == "socat":
        cmd = ["socat", f"TCP-LISTEN:{port},bind=127.0.0.1,reuseaddr,fork", f"TCP:127.0.0.1:{upstream}"]
        env = None
    else:
        cmd = [
            sys.executable,
            "-m",
            "proto_probe",
            "proxy",
            "--listen",
            f"127.0.0.1:{port}",
            "--upstream",
            f"127.0.0.1:{upstream}",
            "--record",
            str(workdir / "bench.mcap"),
        ]
        env = {**os.environ, "PYTHONPATH": str(SRC), "PROTO_PROBE_UVLOOP": "0" if asyncio_only else "1"}
    with (workdir / f"{kind}.out").open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        try:
            _wait_listening(port, proc)
            yield port
        finally:
            proc.terminate()
            proc.wait(60)


class RecordedFrames:
    """Frames on disk in a growing MCAP recording, counted from the message index records that
    follow each chunk (no decompressing, so counting costs the recorder nothing)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 8  # past the magic
        self.frames = 0
        self._frame_channels: set[int] = set()

    def count(self) -> int:
        with self.path.open("rb") as f:
            f.seek(self.offset)
            data = f.read()
        pos = 0
        while len(data) - pos >= 9:
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if len(data) - pos - 9 < length:
                break  # a record still being written
            body = pos + 9
            if opcode == 0x04:  # channel: id, schema id, topic
                channel, _, size = struct.unpack_from("<HHI", data, body)
                if data[body + 8 : body + 8 + size] in (b"/c2s", b"/s2c"):
                    self._frame_channels.add(channel)
            elif opcode == 0x07:  # message index: channel, entries (16 bytes each)
                channel, size = struct.unpack_from("<HI", data, body)
                if channel in self._frame_channels:
                    self.frames += size // 16
            pos = body + length
        self.offset += pos
        return self.frames

    def wait_for(self, frames: int, timeout: float = 120.0) -> float:
        """Seconds until the file holds ``frames`` frames (inf if it never does)."""
        t0 = time.perf_counter()
        while self.count() < frames:
            if time.perf_counter() - t0 > timeout:
                return float("inf")
            time.sleep(0.005)
        return time.perf_counter() - t0


def throughput(port: int, stream: bytes) -> float:
    """Seconds to carry ``stream`` each way: sent, its echo read back in full."""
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
        sock.sendall(view[i : i + (1 << 16)])
    th.join(120)
    dt = time.perf_counter() - t0
    sock.close()
    if got != len(stream):
        raise RuntimeError(f"echo incomplete: {got} of {len(stream)} bytes")
    return dt


def round_trips(port: int, clients: int, seconds: float) -> tuple[float, int]:
    """Requests/s of ``clients`` connections each sending a request and waiting for its reply (closed loop),
    and how many requests that was."""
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
    return sum(counts) / (time.perf_counter() - t0), sum(counts)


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


@dataclass
class Figures:
    """One path's figures."""

    rates: dict[str, float] = field(default_factory=dict)  #: MB/s each way per case (median of rounds), req/s
    rounds: dict[str, list[float]] = field(default_factory=dict)  #: MB/s each way per case, round by round
    recorded: dict[str, float] = field(default_factory=dict)  #: the same, counted until the recording had it all
    lags: dict[str, float] = field(default_factory=dict)  #: s from the relay done to the recording complete
    p50_ms: float = 0.0
    p99_ms: float = 0.0


class Recorded:
    """Frames sent through the proxy so far, and when the recording on disk held them."""

    def __init__(self, on_disk: RecordedFrames, row: Figures) -> None:
        self.on_disk, self.row, self.sent = on_disk, row, 0

    def after(self, label: str, frames: int, seconds: float, amount: float) -> None:
        self.sent += frames
        lag = self.on_disk.wait_for(2 * self.sent)
        self.row.lags[label] = max(self.row.lags.get(label, 0.0), lag)
        self.row.recorded[label] = max(self.row.recorded.get(label, 0.0), amount / (seconds + lag))


def streamed(
    ports: dict[str, int],
    cases: dict[str, tuple[bytes, int]],
    args: argparse.Namespace,
    results: dict[str, Figures],
    recorded: Recorded,
) -> None:
    """The streamed cases, round after round, each round over every path in turn: the paths are
    measured close together in time (this machine's speed drifts), each case's figure is the
    median of its rounds."""
    for _ in range(args.rounds):
        for label, (pool, count) in cases.items():
            times = max(1, int(args.mb * 1e6 / len(pool)))
            stream = pool * times
            for kind, port in ports.items():
                seconds = throughput(port, stream)
                results[kind].rounds.setdefault(label, []).append(len(stream) / seconds / 1e6)
                if kind == "proxy":
                    recorded.after(label, times * count, seconds, len(stream) / 1e6)
    for row in results.values():
        row.rates.update({label: statistics.median(rates) for label, rates in row.rounds.items()})


def closed_loop(kind: str, port: int, args: argparse.Namespace, row: Figures, recorded: Recorded | None) -> None:
    """Request/reply over one path: closed-loop throughput, then latency at 1,000 requests/s."""
    t0 = time.perf_counter()
    row.rates["req/s"], requests = round_trips(port, args.clients, args.seconds)
    if recorded is not None:
        recorded.after("req/s", requests, time.perf_counter() - t0, requests)
    rtts = latency(port, args.requests, 1000.0)
    if recorded is not None:
        recorded.after("latency", 50 + args.requests, 0.0, 0.0)
    row.p50_ms, row.p99_ms = pct(rtts, 50) * 1e3, pct(rtts, 99) * 1e3


def verify(path: Path, sent: int) -> str:
    """Read the finished recording back: every frame relayed must be in it, both ways, and no error."""
    frames = {Direction.C2S: 0, Direction.S2C: 0}
    errors = 0
    for record in read_mcap(path):
        if isinstance(record.item, Frame):
            assert record.dir is not None
            frames[record.dir] += 1
        elif isinstance(record.item, DecodeError):
            errors += 1
    ok = frames[Direction.C2S] == frames[Direction.S2C] == sent and errors == 0
    return (
        f"recording read back: c2s {frames[Direction.C2S]:,} and s2c {frames[Direction.S2C]:,} frames of "
        f"{sent:,} sent each way, {errors} decode errors: {'complete' if ok else 'INCOMPLETE'}"
    )


def traffic() -> dict[str, tuple[bytes, int]]:
    """Per streamed case, a pool of distinct frames (label -> (their bytes, how many)), sent over and
    over: every payload differs from the ones around it, as in real traffic (one frame repeated
    would flatter the recorder's compression), and a pool is larger than zstd's window."""
    rng = random.Random(2026)
    small = [
        encode(
            0x4803,
            json.dumps(
                {
                    "robot": 1,
                    "conveyorID": rng.randint(1, 9),
                    "conveyor": {
                        "encoderValue": round(rng.uniform(0, 1e6), 1),
                        "userCoord": rng.randint(0, 9),
                        "encoderDirection": 1,
                        "encoderResolution": round(rng.uniform(0, 1), 4),
                        "maxEncoderValue": 2147483647,
                        "minEncoderValue": -2147483648,
                        "posRecordMode": 0,
                        "speed": round(rng.uniform(0, 500), 2),
                    },
                    "detectSrc": {"type": 1, "DINum": rng.randint(0, 15), "globalVarNum": 0},
                    "pad": "x" * rng.randint(250, 350),
                }
            ).encode(),
        )
        for _ in range(4096)
    ]

    def positions() -> bytes:
        text = json.dumps(
            {
                "robot": 1,
                "conveyorID": 1,
                "posToMove": [[round(rng.uniform(-2000, 2000), 3) for _ in range(7)] for _ in range(1100)],
            }
        ).encode()
        return encode(0x4832, text[:60000].rsplit(b"]", 1)[0] + b"]]}")

    large = [positions() for _ in range(64)]
    return {
        f"{name} frames ({sum(map(len, pool)) // len(pool)} B)": (b"".join(pool), len(pool))
        for name, pool in (("small", small), ("large", large))
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mb", type=float, default=64, help="MB streamed each way per throughput case")
    ap.add_argument("--requests", type=int, default=3000, help="requests per latency case (at 1,000/s)")
    ap.add_argument("--clients", type=int, default=4, help="connections of the closed-loop request/reply case")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of the closed-loop case")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the streamed cases (each over every path)")
    ap.add_argument("--asyncio", action="store_true", help="run the proxy on asyncio's loop even if uvloop is there")
    ap.add_argument("--json", action="store_true", help="also print the figures as one JSON line")
    args = ap.parse_args()
    if shutil.which("socat") is None:
        print("socat is not installed (Debian package socat)", file=sys.stderr)
        return 2
    cases = traffic()
    parent, child = multiprocessing.Pipe()
    server = multiprocessing.Process(target=_echo_server, args=(child,), daemon=True)
    server.start()
    upstream = parent.recv()
    results = {kind: Figures() for kind in ("direct", "socat", "proxy")}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        with relay("socat", upstream, work) as socat, relay("proxy", upstream, work, args.asyncio) as proxy:
            ports = {"direct": upstream, "socat": socat, "proxy": proxy}
            recorded = Recorded(RecordedFrames(work / "bench.mcap"), results["proxy"])
            streamed(ports, cases, args, results, recorded)
            for kind, port in ports.items():
                closed_loop(kind, port, args, results[kind], recorded if kind == "proxy" else None)
        size = (work / "bench.mcap").stat().st_size
        summary = (work / "proxy.out").read_text().strip().splitlines()[-1]
        check = verify(work / "bench.mcap", recorded.sent)
    server.kill()
    report(results, cases, args, size, summary, check)
    if args.json:
        print(json.dumps({k: vars(v) for k, v in results.items()}))
    return 0


def report(
    results: dict[str, Figures],
    cases: dict[str, tuple[bytes, int]],
    args: argparse.Namespace,
    size: int,
    summary: str,
    check: str,
) -> None:
    print(
        f"{'path':8} "
        + "  ".join(f"{label:>24}" for label in cases)
        + f"  {f'{args.clients} clients req/s':>18}  {'p50 ms':>8}  {'p99 ms':>8}"
    )
    for kind, row in results.items():
        print(
            f"{kind:8} "
            + "  ".join(f"{row.rates[label]:>19.1f} MB/s" for label in cases)
            + f"  {row.rates['req/s']:>18,.0f}  {row.p50_ms:8.3f}  {row.p99_ms:8.3f}"
        )
    proxy, socat, direct = results["proxy"], results["socat"], results["direct"]
    print(
        f"{'recorded':8} "
        + "  ".join(f"{proxy.recorded[label]:>19.1f} MB/s" for label in cases)
        + f"  {proxy.recorded['req/s']:>18,.0f}   (proxy, counted until the recording on disk had every frame)"
    )
    print(
        "recording complete on disk after the relay: "
        + ", ".join(f"{label} +{lag:.2f} s" for label, lag in proxy.lags.items())
        + f" (flushed every 0.5 s); file {size / 1e6:.1f} MB"
    )
    print(f"proxy on {event_loop(args.asyncio)}: {summary}")
    print(check)
    for label in [*cases, "req/s"]:
        p, s, d, r = proxy.rates[label], socat.rates[label], direct.rates[label], proxy.recorded[label]
        per_round = [a / b for a, b in zip(proxy.rounds.get(label, []), socat.rounds.get(label, []), strict=True)]
        ratio = statistics.median(per_round) if per_round else p / s
        verdict = "met" if ratio >= 0.5 else "MISSED"
        name = f"request/reply, {args.clients} clients" if label == "req/s" else label
        rounds = f" (rounds: {', '.join(f'{x:.0%}' for x in per_round)})" if per_round else ""
        print(
            f"{name}: proxy/socat {ratio:.0%}{rounds} (target >= 50 %: {verdict}), proxy/direct {p / d:.0%}; "
            f"recorded/socat {r / s:.0%}"
        )
    added = proxy.p99_ms - direct.p99_ms
    verdict = "met" if added < 1.0 else "MISSED"
    print(
        f"added p99 latency at 1,000 requests/s: proxy {added:.3f} ms (target < 1 ms: {verdict}), "
        f"socat {socat.p99_ms - direct.p99_ms:.3f} ms"
    )


if __name__ == "__main__":
    sys.exit(main())
