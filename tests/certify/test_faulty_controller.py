"""``proto-probe certify`` against a controller that misbehaves mid-run: it resets the connection, stops
answering, or answers with garbage for a while.  A front on 127.0.0.1 between certify and the real
sim does the misbehaving (by the bytes the sim has sent, so that each run is the same); whatever it
does, the run ends in bounded time with a report written (the reason in it) and the exit code of
docs/INTERFACE.md, never a traceback or a hang."""

from __future__ import annotations

import contextlib
import json
import random
import socket
import struct
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from proto_probe.sim.server import running_sim
from tests.helpers.processes import certify_proc

#: a short run: few examples, short timeouts, and a time budget as an upper bound
ARGS = ("--seed", "3", "--phases", "scenarios", "--idle", "0.2", "--timeout", "1", "--max-time", "15")
MISBEHAVE_AFTER = 3_000  #: bytes the sim has sent before the front starts misbehaving
GARBAGE = 1_500  #: bytes of replies replaced by garbage


class Front:
    """A TCP front for ``target``: relays both ways, but from `MISBEHAVE_AFTER` bytes from the sim on,
    ``reset``: resets the connection (three times, then relays again); ``silent``: drops all the sim
    sends, for good (the connection stays open); ``garbage``: replaces the next `GARBAGE` bytes of replies by
    random bytes, then relays again."""

    def __init__(self, target: tuple[str, int], mode: str) -> None:
        self.target, self.mode = target, mode
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(8)
        self.address = f"127.0.0.1:{self.server.getsockname()[1]}"
        self.sent = 0  #: bytes from the sim, over every connection
        self.resets = 0
        self.garbled = 0
        self.rng = random.Random(5)
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        with contextlib.suppress(OSError):
            while True:
                client, _ = self.server.accept()
                upstream = socket.create_connection(self.target)
                threading.Thread(target=self._c2s, args=(client, upstream), daemon=True).start()
                threading.Thread(target=self._s2c, args=(upstream, client), daemon=True).start()

    @staticmethod
    def _c2s(client: socket.socket, upstream: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := client.recv(65536):
                upstream.sendall(data)
        with contextlib.suppress(OSError):
            upstream.shutdown(socket.SHUT_WR)

    def _s2c(self, upstream: socket.socket, client: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := upstream.recv(65536):
                with self.lock:
                    misbehaving = self.sent >= MISBEHAVE_AFTER
                    self.sent += len(data)
                    if misbehaving and self.mode == "reset" and self.resets < 3:
                        self.resets += 1
                        client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                        client.close()
                        upstream.close()
                        return
                    if misbehaving and self.mode == "silent":
                        continue
                    if misbehaving and self.mode == "garbage" and self.garbled < GARBAGE:
                        self.garbled += len(data)
                        data = self.rng.randbytes(len(data))
                client.sendall(data)
        with contextlib.suppress(OSError):
            client.shutdown(socket.SHUT_WR)

    def close(self) -> None:
        self.server.close()


@contextlib.contextmanager
def front(mode: str) -> Iterator[Front]:
    with running_sim() as sim:
        f = Front((sim.host, sim.port), mode)
        try:
            yield f
        finally:
            f.close()


def certify_through(mode: str, tmp: Path, suffix: str) -> tuple[Front, int, str, Path]:
    report = tmp / f"{mode}.{suffix}"
    with front(mode) as f:
        record, junit = str(tmp / f"{mode}.mcap"), f"{report}.xml"
        proc = certify_proc(f.address, *ARGS, "--record", record, "--report", str(report), "--junit", junit, timeout=99)
    assert "Traceback" not in proc.stderr, proc.stderr
    return f, proc.returncode, proc.stdout + proc.stderr, report


def rules(doc: dict[str, Any]) -> set[str]:
    return {f["rule"] for f in doc["findings"] if f["severity"] == "error"}


def test_a_controller_that_resets_stops_answering_or_answers_garbage_gets_a_report_with_the_reason(
    tmp_path: Path,
) -> None:
    runs = {"reset": "md", "silent": "json", "garbage": "html"}  # each report format once
    with ThreadPoolExecutor(len(runs)) as pool:  # the runs mostly wait on timeouts: side by side
        futures = {mode: pool.submit(certify_through, mode, tmp_path, suffix) for mode, suffix in runs.items()}
        done = {mode: f.result() for mode, f in futures.items()}
    for mode, (f, code, out, report) in done.items():
        assert code == 1 and "verdict: FAIL" in out, (mode, code, out[-2000:])  # findings: not conformant
        junit = Path(f"{report}.xml").read_text("utf-8")
        assert "PAIR-REPLY" in junit and "<failure" in junit, mode
        text = report.read_text("utf-8")
        if mode == "reset":  # Markdown, with the reason
            assert f.resets == 3 and "PAIR-REPLY" in text and "closed the connection" in text, text[:2000]
        elif mode == "silent":  # every command not answered, then quarantined
            doc = json.loads(text)
            assert doc["verdict"] == "fail" and {"PAIR-REPLY", "MODEL-REPLY"} <= rules(doc), rules(doc)
            assert "quarantined" in out, out[-2000:]
        else:  # HTML; the garbage is over, and the controller is answered again
            assert f.garbled >= GARBAGE and "PAIR-REPLY" in text and "not answered" not in out[-200:], out[-2000:]
