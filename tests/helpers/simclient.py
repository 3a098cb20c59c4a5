"""A test client of the sim over a real socket: every frame it receives is checked.

Each frame read is decoded with `FrameDecoder`; a reply is validated against its catalog
schema and the test fails on any violation, unless the caller says it expects a broken reply
(a fault test) and inspects `Received.issues` itself.  So the sim and the schemas can never
drift apart unnoticed.
"""

from __future__ import annotations

import itertools
import socket
import time
from dataclasses import dataclass
from typing import Any

from proto_probe.protocol.catalog import Profile, SchemaIssue, hexword, load_profile
from proto_probe.wire.frame import DecodeError, Frame, FrameDecoder, encode, parse_payload

HEARTBEAT, HEARTBEAT_REPLY = 0x7266, 0x7267
_probe_times = itertools.count(1_765_600_000_000)


@dataclass(frozen=True)
class Received:
    frame: Frame
    payload: Any
    issues: tuple[SchemaIssue, ...]
    chunk: int  #: which recv() call completed this frame (1, 2, ...)

    @property
    def command(self) -> int:
        return self.frame.command


class SimClient:
    """One TCP connection to a sim, reading and validating what comes back."""

    def __init__(self, address: tuple[str, int] | str, *, profile: Profile | None = None, timeout: float = 5.0) -> None:
        if isinstance(address, str):
            host, _, port = address.rpartition(":")
            address = (host, int(port))
        self.profile = profile or load_profile()
        self.sock = socket.create_connection(address, timeout=timeout)
        self.sock.settimeout(timeout)
        self.decoder = FrameDecoder(check_payload=True)
        self.pending: list[Frame | DecodeError] = []
        self.chunks: list[bytes] = []  #: every recv() result, to observe segmentation
        self.errors: list[DecodeError] = []  #: decode errors seen in the sim's output

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> SimClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- sending ---------------------------------------------------------------------------

    def send(self, command: int, payload: Any = None) -> None:
        """Send one frame; payload is a JSON-able value, raw bytes, or None (empty)."""
        if payload is None:
            body = b""
        elif isinstance(payload, bytes):
            body = payload
        else:
            import json

            body = json.dumps(payload, separators=(",", ":")).encode()
        self.sock.sendall(encode(command, body))

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    # -- receiving -------------------------------------------------------------------------

    def _fill(self) -> bool:
        data = self.sock.recv(65536)
        if not data:
            self.pending.extend(self.decoder.close())
            return False
        self.chunks.append(data)
        self.pending.extend(self.decoder.feed(data))
        return True

    def read(self, *, allow_invalid: bool = False) -> Received:
        """The next frame from the sim (decode errors are collected in `errors`)."""
        while True:
            while self.pending:
                item = self.pending.pop(0)
                if isinstance(item, Frame):
                    return self._check(item, allow_invalid)
                self.errors.append(item)
                if not allow_invalid:
                    raise AssertionError(f"the sim sent bytes that are no frame: {item}")
            if not self._fill():
                raise EOFError("the sim closed the connection")

    def _check(self, frame: Frame, allow_invalid: bool) -> Received:
        payload, problem = parse_payload(frame)
        spec = self.profile.get(frame.command)
        issues: list[SchemaIssue] = []
        if problem is not None:
            issues.append(SchemaIssue("", str(problem)))
        elif spec is None or spec.kind == "request":
            issues.append(SchemaIssue("", f"{hexword(frame.command)} is not a reply of the profile"))
        else:
            issues.extend(spec.validate(payload))
        if issues and not allow_invalid:
            raise AssertionError(
                f"invalid reply {hexword(frame.command)} {frame.payload!r}: " + "; ".join(map(str, issues))
            )
        return Received(frame, payload, tuple(issues), len(self.chunks))

    def request(self, command: int, payload: Any, reply: int, *, allow_invalid: bool = False) -> Any:
        """Send a request and return the payload of its reply, which must be ``reply``."""
        self.send(command, payload)
        got = self.read(allow_invalid=allow_invalid)
        assert got.command == reply, f"{hexword(command)} answered by {hexword(got.command)}, expected {hexword(reply)}"
        return got.payload

    def probe(self) -> None:
        """A round trip that proves every earlier request was processed: a heartbeat whose
        answer must be the very next frame (so nothing else was sent in between)."""
        stamp = next(_probe_times)
        self.send(HEARTBEAT, {"time": stamp})
        got = self.read()
        assert (got.command, got.payload) == (HEARTBEAT_REPLY, {"time": stamp}), (
            f"expected the probe's 0x7267, got {hexword(got.command)} {got.payload!r}"
        )

    def assert_unanswered(self, command: int, payload: Any) -> None:
        """Send a request; the next frame must be the probe's answer (no reply, in order)."""
        self.send(command, payload)
        self.probe()

    def wait_closed(self, timeout: float = 5.0) -> float:
        """Block until the sim closes the connection; returns the seconds it took."""
        start = time.monotonic()
        self.sock.settimeout(timeout)
        while True:
            try:
                if not self._fill():
                    return time.monotonic() - start
            except ConnectionResetError:
                return time.monotonic() - start


def ids(robot: int = 1, conveyor: int = 1, **extra: Any) -> dict[str, Any]:
    return {"robot": robot, "conveyorID": conveyor, **extra}
