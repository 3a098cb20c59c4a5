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

from ..catalog import hexword
from ..findings import Finding
from ..frame import HEADER_SIZE, SYNC, DecodeError, PayloadError, Truncated
from ..messages import Message
from ..trace import ConnEvent, Direction, Record
from .registry import Rule, RuleConfigError, RuleContext, RuleSpec, rule_kind

#: decode error kinds (DecodeError.kind) a frame rule may name
ERROR_KINDS = frozenset({"garbage", "length", "crc", "truncated", "json", "utf8", "error", "payload"})


def who(direction: Direction | None) -> str:
    """Whose bytes they are, as findings say it (request-side findings are the client's fault)."""
    return "client sent" if direction == Direction.C2S else "controller sent"


def header_command(error: DecodeError) -> int | None:
    """The command word of a failed frame candidate whose header is readable."""
    if isinstance(error, PayloadError):
        return error.command
    raw = error.raw
    if error.kind in ("crc", "length", "truncated") and len(raw) >= HEADER_SIZE and raw[:2] == SYNC:
        return int.from_bytes(raw[4:6], "big")
    return None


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

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        kinds = set(self.params["errors"])
        if not kinds or kinds - ERROR_KINDS:
            raise RuleConfigError(f"errors must name decode error kinds among {sorted(ERROR_KINDS)}")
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
        if not self._deferred or event.kind not in ("close", "half_close"):
            return ()
        out: list[Finding] = []
        keep: list[_Deferred] = []
        for item in self._deferred:
            ended = item.record.conn == record.conn and (record.dir is None or record.dir == item.record.dir)
            if ended:
                out.append(self._finding(item.record, item.error))
            else:
                keep.append(item)
        self._deferred = keep
        return out

    def on_finish(self, now: float) -> Iterable[Finding]:
        self.not_checked(len(self._deferred))
        self._deferred.clear()
        return ()

    def _finding(self, record: Record, error: DecodeError) -> Finding:
        return self.fail(header_command(error), describe(record, error), (record.seq,))


@dataclass(slots=True)
class _Malformed:
    record: Record
    error: DecodeError


@rule_kind("closed-on-malformed")
class ClosedOnMalformed(Rule):
    """The controller should survive a malformed client frame: closing the connection within
    ``window_s`` of it (before the client ended its side) is reported.  The spec documents no
    reaction at all, so this is an observation (warning)."""

    PARAMS: ClassVar[Mapping[str, Any]] = {"window_s": 1.0}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.window = float(self.params["window_s"])
        if self.window <= 0:
            raise RuleConfigError("window_s must be positive")
        self._open: dict[int, _Malformed] = {}

    def on_decode_error(self, record: Record, error: DecodeError) -> Iterable[Finding]:
        if record.dir != Direction.C2S or self.ctx.streams.resyncing(record.conn, Direction.C2S):
            return ()
        self._expire(record.t)
        self._open.setdefault(record.conn, _Malformed(record, error))
        return ()

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        self._expire(record.t)
        bad = self._open.get(record.conn)
        if bad is None:
            return ()
        if event.kind == "half_close" and record.dir == Direction.C2S:
            del self._open[record.conn]  # the client ended first: nothing to observe
            self.not_checked()
            return ()
        by_controller = (event.kind == "half_close" and record.dir == Direction.S2C) or event.kind == "close"
        if not by_controller:
            return ()
        del self._open[record.conn]
        delay = record.t - bad.record.t
        command = header_command(bad.error)
        what = f"{hexword(command)} frame" if command is not None else "bytes"
        return [self.fail(command, f"controller closed the connection {delay:.3f} s after the client's malformed "
                                   f"{what} ({bad.error.message}); expected it to stay open "
                                   "(no reaction is documented)", (bad.record.seq, record.seq))]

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

