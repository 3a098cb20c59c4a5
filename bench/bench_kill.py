"""What a recording loses when the proxy is killed, and how a full disk ends it: measured and printed.

    python bench/bench_kill.py [--frames N] [--rate R] [--tries K] [--kinds relay,group,disk]

Each try runs ``proto-probe proxy`` as a process (its recorder is a second process, in a session
of its own: proxy/recorder.py) between a client and an echo controller on 127.0.0.1.  The client
sends N request frames at R frames a second (each echoed back: 2N frames relayed), then:

- ``relay``: the relay process alone is SIGKILLed midway (the OOM killer's choice, say).  The
  recorder gets the end of its feed, writes everything it was sent and exits; lost are only the
  frames relayed in the last batch not yet handed to it (recorder.SEND_INTERVAL, 10 ms).
- ``group``: both processes are SIGKILLed midway, the recorder first (a container killed).  What
  the recorder had not written out is lost: at most the chunk in progress (flush_interval, 0.5 s)
  and what it had not read yet (recorder.MAX_LAG, 0.25 s).  Printed as frames and as the time
  between the last frame recorded and the kill.
- ``disk``: the recording goes to a 1 MiB tmpfs (needs root: ``mount -t tmpfs``), which the
  traffic fills: the proxy says once, in one line, that recording stopped, relays on, and the
  file reads back (everything up to the last whole chunk).

"Relayed" counts whole frames that reached the other end (the controller got, the client got
back); "recorded" the frames in the MCAP read back by proto-probe's reader (a file cut short by a
kill has no summary; it is read front to back).  Figures depend on timing; the machine's load is
printed with them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from proto_probe.recording.reader import read_mcap
from proto_probe.wire.frame import Frame, encode

REPO = Path(__file__).resolve().parents[1]
REQ = encode(0x4802, b'{"robot":1,"conveyorID":1}')
PROXY = (sys.executable, "-m", "proto_probe", "proxy", "--listen", "127.0.0.1:0")
WAIT = 60.0  #: upper bound for anything to happen (a busy machine)


@dataclass
class Outcome:
    kind: str
    relayed: int  #: whole frames that reached the other end, both directions
    recorded: int  #: frames in the recording
    gap: float | None  #: seconds between the last frame recorded and the kill (None: no kill)
    lines: list[str]  #: what the proxy printed
    readable: bool
    returncode: int | None  #: the proxy's (killed: -9)

    @property
    def lost(self) -> int:
        return max(0, self.relayed - self.recorded)


class MountFailed(RuntimeError):
    """The tmpfs for the full-disk try could not be mounted (not root, or not permitted here)."""


class Echo:
    """The controller: echoes every connection's bytes, counting what it got."""

    def __init__(self) -> None:
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(16)
        self.port = self.server.getsockname()[1]
        self.got = 0
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        with contextlib.suppress(OSError):
            while True:
                sock, _ = self.server.accept()
                threading.Thread(target=self._echo, args=(sock,), daemon=True).start()

    def _echo(self, sock: socket.socket) -> None:
        with contextlib.suppress(OSError), sock:
            while chunk := sock.recv(1 << 16):
                self.got += len(chunk)
                sock.sendall(chunk)

    def close(self) -> None:
        self.server.close()


def children(pid: int) -> list[int]:
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            out += [int(p) for p in Path(f"/proc/{pid}/task/{task}/children").read_text().split()]
    return out


def gone(pid: int, timeout: float) -> bool:
    """Wait (polling, bounded) until process ``pid`` no longer exists (it may not be our child)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0]
        except OSError:
            return True
        if state in "ZX":
            return True
        time.sleep(0.05)
    return False


@contextlib.contextmanager
def proxy(record: Path, upstream: int) -> Iterator[tuple[subprocess.Popen[str], int]]:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.Popen(
        [*PROXY, "--upstream", f"127.0.0.1:{upstream}", "--record", str(record)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        start_new_session=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
    if not match:
        proc.kill()
        raise RuntimeError(f"the proxy did not start: {line}{proc.communicate()[0]}")
    try:
        yield proc, int(match.group(1))
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=WAIT)


def measure(kind: str, frames: int = 4000, rate: float = 4000.0, folder: Path | None = None) -> Outcome:
    """One try of ``kind`` (relay, group, disk); the recording goes to ``folder`` (disk: a tmpfs in it)."""
    with contextlib.ExitStack() as stack:
        root = folder or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-kill-")))
        where = root / kind
        where.mkdir(parents=True, exist_ok=True)
        if kind == "disk":
            mounted = subprocess.run(
                ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(where)], capture_output=True, text=True
            )
            if mounted.returncode != 0:
                raise MountFailed(f"cannot mount a tmpfs: {(mounted.stderr or mounted.stdout).strip()}")
            stack.callback(subprocess.run, ["umount", "-l", str(where)], check=False)
        record = where / "rec.mcap"
        echo = Echo()
        stack.callback(echo.close)
        proc, port = stack.enter_context(proxy(record, echo.port))
        recorder = children(proc.pid)
        client = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
        got = bytearray()

        def read() -> None:
            with contextlib.suppress(OSError):
                while chunk := client.recv(1 << 16):
                    got.extend(chunk)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        frame = len(REQ)
        killed_at: float | None = None
        start = time.monotonic()
        for i in range(frames):
            if i == frames // 2 and kind in ("relay", "group"):
                if kind == "group":
                    for pid in recorder:
                        os.kill(pid, signal.SIGKILL)
                os.kill(proc.pid, signal.SIGKILL)
                killed_at = time.time()
                break
            # disk: frames of 1 KiB that compress little, to fill it soon
            data = REQ if kind != "disk" else encode(0x4802, f'{{"robot":1,"pad":"{os.urandom(500).hex()}"}}')
            frame = len(data)
            try:
                client.sendall(data)
            except OSError:
                break
            wait = start + (i + 1) / rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)  # the client's pace
        if killed_at is None:
            client.shutdown(socket.SHUT_WR)
            reader.join(WAIT)
            proc.send_signal(signal.SIGTERM)
        for pid in recorder:  # the recorder finishes (or is dead) before the file is read
            gone(pid, WAIT)
        proc.wait(WAIT)
        reader.join(WAIT)
        client.close()
        lines = (proc.stdout.read() if proc.stdout else "").splitlines()
        relayed = echo.got // frame + len(got) // frame
        recorded, last = 0, None
        readable = True
        try:
            for r in read_mcap(record):
                if isinstance(r.item, Frame):
                    recorded += 1
                    last = r.t
        except Exception as exc:
            lines.append(f"(reading the recording failed: {type(exc).__name__}: {exc})")
            readable = False
        gap = None if killed_at is None or last is None else killed_at - last
        return Outcome(kind, relayed, recorded, gap, lines, readable, proc.returncode)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=4000, help="request frames the client sends (default 4000)")
    parser.add_argument("--rate", type=float, default=4000.0, help="frames a second (default 4000)")
    parser.add_argument("--tries", type=int, default=3)
    parser.add_argument("--kinds", default="relay,group,disk")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.frames} frames at {args.rate:g}/s")
    for kind in args.kinds.split(","):
        for _ in range(args.tries):
            try:
                o = measure(kind, args.frames, args.rate)
            except MountFailed as exc:
                print(f"disk: skipped ({exc})")
                break
            gap = "" if o.gap is None else f", last frame recorded {o.gap * 1000:.0f} ms before the kill"
            if kind != "disk":
                print(f"{kind:<6} relayed {o.relayed:>6} frames, recorded {o.recorded:>6}, lost {o.lost:>5}{gap}")
            else:
                print(f"{kind:<6} relayed {o.relayed:>6} frames, recorded {o.recorded:>6} before the disk was full")
                stopped = [line for line in o.lines if "recording stopped" in line]
                print(f"       {stopped[0] if stopped else 'no recording-stopped line'}; readable: {o.readable}")
                print(f"       {o.lines[-1] if o.lines else ''} (exit status {o.returncode})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
