"""Frame-level rules: sync, length, CRC and JSON of every frame in both directions, and how the
controller reacts to a malformed frame.

Bytes in a stream the capture joined mid-way (after a gap, or a connection whose opening is
not in the capture) are "not checked" until the first whole frame: a capture that starts in
the middle of a frame is not the peer's fault.  A frame truncated by the end of its stream is a
failure only once the stream is known to have ended (a close); cut off by the end of the
capture, it is not checked.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ...protocol.catalog import hexword
from ...trace.messages import Message
from ...trace.records import ConnEvent, Direction, Record
from ...wire.frame import ERROR_CLASSES, DecodeError, Truncated, header_command
from ..findings import Finding
from ..registry import Hook, Rule, RuleConfigError, RuleContext, RuleSpec, rule_kind

#: decode error kinds (DecodeError.kind) a rule's ``errors`` may name: every kind there is
RULE_ERROR_KINDS = frozenset(ERROR_CLASSES)


def who(direction: Direction | None) -> str:
    """Whose bytes they are, as findings say it (request-side findings are the client's fault)."""
    return "client sent" if direction == Direction.C2S else "controller sent"


def describe(record: Record, error: DecodeError) -> str:
    size = len(error.raw)
    command = header_command(error)
    what = f"a {hexword(command)} frame" if command is not None else f"{size} bytes"
    return f"{who(record.dir)} {what} that failed: {error.message} (offset {error.offset}, {size} bytes)"


@dataclass(slots=True)
class _Deferred:
    record: Record
    error: DecodeError


@rule_kind("decode-error")
class DecodeErrorRule(Rule):
    """Every decode error of the named kinds is a finding."""

    PARAMS: ClassVar[Mapping[str, Any]] = {"errors": []}
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message"})  # a whole frame's count

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        kinds = set(self.params["errors"])
        if not kinds or kinds - RULE_ERROR_KINDS:
            raise RuleConfigError(f"errors must name decode error kinds among {sorted(RULE_ERROR_KINDS)}")
        self.kinds = frozenset(kinds)
        self.counts_payloads = bool(self.kinds & {"json", "utf8", "payload"})
        self.counts_frames = not self.counts_payloads
        #: truncated frames waiting to learn whether their stream really ended
        self._deferred: list[_Deferred] = []

    def on_message(self, msg: Message) -> Iterable[Finding]:
        # every whole frame is a check passed (a payload one only when there is a payload)
        if msg.error is None and (self.counts_frames or (self.counts_payloads and msg.payload is not None)):
            self.counts["checked"] += 1
        return ()

    def on_decode_error(self, record: Record, error: DecodeError) -> Iterable[Finding]:
        if error.kind not in self.kinds:
            return ()
        d = record.dir or Direction.C2S
        if self.ctx.streams.resyncing(record.conn, d):
            self.not_checked()
            return ()
        if isinstance(error, Truncated) and not self.ctx.streams.closed(record.conn, d):
            self._deferred.append(_Deferred(record, error))
            return ()
        return [self._finding(record, error)]

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        if not self._deferred or event.kind not in ("close", "half_close", "gap"):
            return ()
        out: list[Finding] = []
        keep: list[_Deferred] = []
        for item in self._deferred:
            if item.record.conn != record.conn or (record.dir is not None and record.dir != item.record.dir):
                keep.append(item)
            elif event.kind == "gap":
                self.not_checked()  # cut off by bytes the capture lost, not by the peer
            else:
                out.append(self._finding(item.record, item.error))
        self._deferred = keep
        return out

    def on_finish(self, now: float) -> Iterable[Finding]:
        self.not_checked(len(self._deferred))
        self._deferred.clear()
        return ()

    def _finding(self, record: Record, error: DecodeError) -> Finding:
        return self.fail(header_command(error), describe(record, error), (record.seq,), direction=record.dir)


@dataclass(slots=True)
class _Malformed:
    record: Record
    error: DecodeError


@rule_kind("closed-on-malformed")
class ClosedOnMalformed(Rule):
    """The controller should survive a malformed client frame: closing the connection within
    ``window_s`` of it (before the client ended its side) is reported.  The spec documents no
    reaction at all, so this is an observation (warning).

    A decoder learns that a frame candidate failed only when the bytes after it arrive (or the
    stream ends), so the error may be recorded after the controller's close: then the close is
    attributed to it when it came within ``window_s`` of the client's last whole frame.
    """

    PARAMS: ClassVar[Mapping[str, Any]] = {"window_s": 1.0}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.window = float(self.params["window_s"])
        if self.window <= 0:
            raise RuleConfigError("window_s must be positive")
        self._open: dict[int, _Malformed] = {}
        #: conn -> the controller's close, and the client's last frame time before it
        self._closed: dict[int, tuple[Record, float | None]] = {}
        self._client_ended: set[int] = set()

    def on_decode_error(self, record: Record, error: DecodeError) -> Iterable[Finding]:
        conn = record.conn
        if record.dir != Direction.C2S or self.ctx.streams.resyncing(conn, Direction.C2S):
            return ()
        closed = self._closed.pop(conn, None)
        if closed is not None:  # learnt only now, at the end of the client's stream
            close, last = closed
            if last is not None and close.t - last <= self.window:
                return [self._finding(record, error, close, None)]
            self.not_checked()
            return ()
        if conn in self._client_ended:
            return ()
        self._expire(record.t)
        self._open.setdefault(conn, _Malformed(record, error))
        return ()

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        self._expire(record.t)
        conn = record.conn
        if event.kind == "half_close" and record.dir == Direction.C2S:
            self._client_ended.add(conn)
            bad = self._open.pop(conn, None)
            if bad is not None:
                answered = self.ctx.streams.last_frame_time(conn, Direction.S2C)
                if answered is not None and answered > bad.record.t:
                    self.passed()  # the controller went on talking after the malformed frame
                else:
                    self.not_checked()  # the client ended first: nothing to observe
            return ()
        by_controller = (event.kind == "half_close" and record.dir == Direction.S2C) or event.kind == "close"
        if not by_controller or conn in self._client_ended:
            return ()
        bad = self._open.pop(conn, None)
        if bad is None:
            if conn not in self._closed:
                self._closed[conn] = (record, self.ctx.streams.last_frame_time(conn, Direction.C2S))
            return ()
        return [self._finding(bad.record, bad.error, record, record.t - bad.record.t)]

    def _finding(self, bad: Record, error: DecodeError, close: Record, delay: float | None) -> Finding:
        command = header_command(error)
        what = f"{hexword(command)} frame" if command is not None else "bytes"
        when = f"{delay:.3f} s after" if delay is not None else "after"
        return self.fail(
            command,
            f"controller closed the connection {when} the client's malformed {what} "
            f"({error.message}); expected it to stay open (no reaction is documented)",
            (bad.seq, close.seq),
        )

    def on_finish(self, now: float) -> Iterable[Finding]:
        self._expire(now)
        self.not_checked(len(self._open))
        self._open.clear()
        return ()

    def _expire(self, now: float) -> None:
        if not self._open:
            return
        for conn, bad in list(self._open.items()):
            if now - bad.record.t > self.window:
                del self._open[conn]
                self.passed()
