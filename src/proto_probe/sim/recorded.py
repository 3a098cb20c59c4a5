"""A mock controller answering from recordings: ``proto-probe sim --from FILE...``.

Each recorded request with a documented reply is indexed by its command word and its payload
(parsed, so spelling and key order do not matter; ``1.0`` is 1).  A request is answered with

1. the reply recorded for the same command and the same payload: the n-th time it is asked,
   the n-th reply recorded for it (the last one again beyond that), so a stateful session
   (set, inquire, clear, inquire) replays as it was recorded;
2. else the next reply of the recorded request of the same command with the closest payload
   (fewest differing fields), its identity fields (robot, conveyor ids, posNum, type) set to
   the request's, as the controller would echo them;
3. else nothing: logged and counted in the summary printed at exit.

Replies go out as the recorded bytes (byte for byte).  Heartbeats (0x7266) are answered as the
spec says, by 0x7267 echoing the request's time, whatever the recording holds.  A request whose
reply the recording did not hold (it timed out) is not answered either, as recorded.  Pure: the
asyncio shell is sim/server.py's, with this in place of `state.Controller`.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from ..check.outcomes import Pairer
from ..protocol.catalog import Profile, hexword
from ..protocol.numeric import as_int
from ..trace.pairing import IDENTITY_FIELDS
from ..trace.records import Direction, Record
from ..wire.frame import HEADER_SIZE, OVERHEAD, Frame, parse_payload
from .reply import Reply
from .state import Controller, Outcome
from .variation import DEFAULT, Variation

CRC_SIZE = OVERHEAD - HEADER_SIZE  #: the CRC-32 after the payload


@dataclass(frozen=True, slots=True)
class RecordedReply(Reply):
    """A reply sent as the recorded payload bytes (the payload dict serves the identity patch)."""

    body: bytes = b""

    def text(self, variation: Variation = DEFAULT) -> bytes:
        return self.body


def canonical(value: Any) -> Any:
    """A payload as a comparable key: integral numbers as ints, objects with sorted keys."""
    if isinstance(value, dict):
        return {k: canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list):
        return [canonical(v) for v in value]
    if isinstance(value, float) and (n := as_int(value)) is not None:
        return n
    return value


def _leaves(value: Any, path: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_leaves(v, f"{path}.{k}"))
        return out
    if isinstance(value, list):
        out = {}
        for i, v in enumerate(value):
            out.update(_leaves(v, f"{path}[{i}]"))
        return out
    return {path: value}


def distance(a: Any, b: Any) -> int:
    """How many leaf fields differ between two payloads (either side's missing ones included)."""
    la, lb = _leaves(canonical(a)), _leaves(canonical(b))
    return sum(1 for k in la.keys() | lb.keys() if la.get(k, la) != lb.get(k, lb))


@dataclass
class _Answers:
    payload: Any
    replies: list[RecordedReply | None]  #: None: recorded without a reply
    cursor: int = 0

    def next(self) -> RecordedReply | None:
        reply = self.replies[min(self.cursor, len(self.replies) - 1)]
        self.cursor += 1
        return reply


class RecordedController(Controller):
    """Answers as the recordings did (see the module docstring); `summary()` says how often."""

    def __init__(self, profile: Profile, records: Iterable[Record], variation: Variation | None = None) -> None:
        super().__init__(profile, variation=variation)

        hb = profile.heartbeat
        self.heartbeat = (int(hb.get("request", 0x7266)), int(hb.get("reply", 0x7267)), str(hb.get("field", "time")))
        self._index: dict[int, dict[str, _Answers]] = {}
        self.counts: Counter[str] = Counter()
        self.unanswered: Counter[int] = Counter()
        pairer = Pairer(profile, profile.reply_timeout)
        requests: list[Record] = []
        for r in records:
            pairer.feed(r)
            if r.dir == Direction.C2S and type(r.item) is Frame:
                requests.append(r)
        pairer.finish()
        for r in requests:
            if r.seq not in pairer.awaited or r.command == self.heartbeat[0]:
                continue
            assert isinstance(r.item, Frame)
            payload = parse_payload(r.item)[0]
            seen = pairer.seen.get(r.seq)
            reply = None
            if seen is not None and seen.kind == "reply" and seen.command is not None:
                body = seen.raw[HEADER_SIZE:-CRC_SIZE] if len(seen.raw) >= HEADER_SIZE + CRC_SIZE else b""
                reply = RecordedReply(seen.command, seen.payload if isinstance(seen.payload, dict) else {}, body)
            elif seen is None or seen.kind == "unknown":
                continue  # the capture ended before the reply was due: nothing known
            key = json.dumps(canonical(payload))
            by_payload = self._index.setdefault(r.item.command, {})
            by_payload.setdefault(key, _Answers(payload, [])).replies.append(reply)

    @property
    def requests(self) -> int:
        return sum(len(a.replies) for by in self._index.values() for a in by.values())

    def receive(self, command: int, payload: Any, now: float) -> Outcome:
        request, reply_word, field = self.heartbeat
        if command == request:
            self.counts["heartbeat"] += 1
            value = payload.get(field) if isinstance(payload, dict) else None
            return Outcome((Reply(reply_word, {field: value}),))
        spec = self.profile.messages.get(command)
        if spec is not None and spec.kind == "request" and not spec.replies_for(payload):
            self.counts["no reply documented"] += 1
            return Outcome()
        by_payload = self._index.get(command)
        if not by_payload:
            return self._none(command, "no recorded request of this command")
        answers = by_payload.get(json.dumps(canonical(payload)))
        how = "exact"
        if answers is None:
            answers = min(by_payload.values(), key=lambda a: distance(a.payload, payload))
            how = "closest"
        reply = answers.next()
        if reply is None:
            self.counts["recorded without reply"] += 1
            return Outcome(note=f"{hexword(command)}: recorded without a reply")
        self.counts[how] += 1
        if how == "closest":
            reply = _echo(reply, payload)
            return Outcome((reply,), note=f"{hexword(command)} answered with the closest recorded payload's reply")
        return Outcome((reply,))

    def _none(self, command: int, why: str) -> Outcome:
        self.unanswered[command] += 1
        return Outcome(note=f"{hexword(command)} not answered: {why}")

    def summary(self) -> str:
        """One line: how requests were answered, and which went unanswered."""
        parts = [f"{n} {how}" for how, n in sorted(self.counts.items())]
        text = "answered: " + (", ".join(parts) or "nothing")
        if self.unanswered:
            text += "; not answered: " + ", ".join(f"{hexword(c)} x{n}" for c, n in sorted(self.unanswered.items()))
        return text


def _echo(reply: RecordedReply, request: Any) -> RecordedReply:
    """The reply with the request's identity fields where the reply carries them."""
    if not isinstance(request, dict) or not reply.payload:
        return reply
    ids = (*IDENTITY_FIELDS, "srcConveyorID", "dstConveyorID")
    changes = {k: request[k] for k in ids if k in request and k in reply.payload and reply.payload[k] != request[k]}
    if not changes or IDENTITY_FIELDS[-1] in changes:  # never rewrite a heartbeat's time
        return reply
    payload = {**reply.payload, **changes}
    return RecordedReply(reply.command, payload, json.dumps(payload, separators=(",", ":")).encode())
