"""Tracking-range teaching: values taught by 0x4833 show in 0x4832 only after a 0x4830
(the spec: 注:需要用0x4830写入保持), and then they do.

Like every workflow rule it follows (robot, conveyorID) across the connections of the capture,
judges a reply against the state when its request was sent, and decides only what the capture
shows (see the rule's description in rules.yaml).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

from ...protocol.catalog import hexword
from ...protocol.numeric import Tolerance, as_float, as_int, dotted, render, value_at
from ...trace.messages import Message
from ...trace.pairing import Answered, PairEvent
from ...trace.records import Direction
from ..findings import Finding
from ..parameters import Key, stored_group
from ..registry import RuleConfigError, RuleContext, RuleSpec, rule_kind
from .state import where
from .workflow import _KeyedRule


@rule_kind("persist-after-write")
class PersistAfterWrite(_KeyedRule):
    """Values taught by ``teach`` show in a parameter ``group``'s taught poses (profile.yaml: the
    group's ``taught`` path of its inquiry's reply) only after the group's set (the write).

    (a) A reply after a teach with no write since must show the taught type's entry unchanged
    from the previous reply (not checked when there was no previous reply in the capture).
    (b) A reply after a write must show, for each type taught before that write, the taught
    value (from ``taught_reply``'s ``value``) at that type's ``axis`` (within ``tolerance``).
    """

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    #: the facts are the profile's (``workflow: teach``); the tolerance is the rule's
    PARAMS: ClassVar[Mapping[str, Any]] = {
        "forget_on": {},
        "teach": None,
        "taught_reply": None,
        "group": None,
        "field": None,
        "value": None,
        "axis": {},
        "tolerance": 0.001,
    }

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.teach = self.command_param("teach")
        self.taught_reply = self.command_param("taught_reply")
        group = stored_group(ctx.profile, self.params["group"])
        if group.set is None or len(group.taught) != 1:
            raise RuleConfigError(f"group {group.name} needs a set request and one taught path")
        self.write, self.inquire, self.reply = group.set, group.inquire, group.reply
        self.field = group.taught[0]
        self.type_field = str(self.params["field"])
        self.value_field = str(self.params["value"])
        self.axis: dict[int, int] = {int(k): int(v) for k, v in dict(self.params["axis"]).items()}
        if not self.axis:
            raise RuleConfigError("axis must map each taught type to the coordinate index its value is")
        self.tol = Tolerance(float(self.params["tolerance"]), 1e-9)
        self.require_listed((self.teach, self.taught_reply, self.write, self.inquire, self.reply, *self.forget_on))
        self.snapshot: dict[Key, tuple[list[Any], int]] = {}
        #: key -> type -> (taught value or None, frames)
        self.taught: dict[Key, dict[int, tuple[float | None, tuple[int, ...]]]] = {}
        self.written: dict[Key, dict[int, tuple[float | None, tuple[int, ...]]]] = {}
        #: 0x4831 seq -> (taught, written) when it was sent (its reply reflects that moment)
        self._asked: dict[int, tuple[dict[int, Any], dict[int, Any]]] = {}

    def forget(self, key: Key) -> None:
        for d in (self.snapshot, self.taught, self.written):
            d.pop(key, None)

    def forget_all(self) -> None:
        for d in (self.snapshot, self.taught, self.written):
            d.clear()
        self._asked.clear()

    def on_message(self, msg: Message) -> Iterable[Finding]:
        key = self.key_of(msg)
        if key is None:
            return ()
        if msg.command == self.inquire:
            if msg.valid:
                self._asked[msg.seq] = (dict(self.taught.get(key, {})), dict(self.written.get(key, {})))
        elif msg.command == self.teach:
            kind = as_int(msg.get(self.type_field))
            if msg.valid and kind is not None and kind in self.axis:
                self.taught.setdefault(key, {})[kind] = (None, (msg.seq,))
        elif msg.command == self.write:
            if not msg.valid:
                self.forget(key)
                return ()
            taught = self.taught.pop(key, {})
            written = self.written.setdefault(key, {})
            for kind, (value, frames) in taught.items():
                written[kind] = (value, (*frames, msg.seq))
        return ()

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        request = getattr(event, "request", None)
        asked = None if request is None else self._asked.pop(request.seq, None)
        if not isinstance(event, Answered) or event.doubtful:  # (doubtful: maybe an older request's late reply)
            return ()
        reply = event.reply
        key = event.request.key
        if key is None or not event.request.valid or not reply.valid:
            return ()
        if event.request.command == self.teach and reply.command == self.taught_reply:
            kind, value = as_int(event.request.get(self.type_field)), as_float(reply.get(self.value_field))
            pending = self.taught.get(key, {})
            if kind in pending and value is not None:
                pending[kind] = (value, (*pending[kind][1], reply.seq))
            return ()
        if event.request.command != self.inquire or reply.command != self.reply or asked is None:
            return ()
        poses = value_at(reply.payload, self.field)
        if not isinstance(poses, list):
            return ()
        taught, written = asked
        out = [*self._unchanged(key, poses, event, taught), *self._persisted(key, poses, event, written)]
        now = self.written.get(key, {})
        for kind, entry in written.items():  # verified: no longer waiting for a reply
            if now.get(kind) is entry:
                del now[kind]
        self.snapshot[key] = (poses, reply.seq)
        return out

    def _unchanged(self, key: Key, poses: list[Any], event: Answered, taught: dict[int, Any]) -> Iterable[Finding]:
        if not taught:
            return
        before = self.snapshot.get(key)
        for kind, (_, frames) in sorted(taught.items()):
            if before is None:
                self.not_checked()
                continue
            old, new = _entry(before[0], kind), _entry(poses, kind)
            if old is None or new is None:
                continue
            if all(self.tol.close(a, b) for a, b in zip(old, new, strict=False)) and len(old) == len(new):
                self.passed()
                continue
            yield self.fail(
                self.teach,
                f"{event.reply.hex} for {where(key)} shows {dotted(self.field)}[{kind - 1}] "
                f"changed to {render(new)} (was {render(old)} in frame {before[1]}) after "
                f"{hexword(self.teach)} type {kind} (frame {frames[0]}) with no "
                f"{hexword(self.write)} since; expected taught values to show only after "
                f"a {hexword(self.write)}",
                (*frames, before[1], event.request.seq, event.reply.seq),
            )

    def _persisted(self, key: Key, poses: list[Any], event: Answered, written: dict[int, Any]) -> Iterable[Finding]:
        if not written:
            return
        for kind, (value, frames) in sorted(written.items()):
            entry = _entry(poses, kind)
            axis = self.axis[kind]
            if value is None or entry is None or axis >= len(entry):
                self.not_checked()
                continue
            if self.tol.close(entry[axis], value):
                self.passed()
                continue
            yield self.fail(
                self.teach,
                f"{event.reply.hex} for {where(key)} shows {dotted(self.field)}[{kind - 1}]"
                f"[{axis}] {render(entry[axis])}, but {hexword(self.teach)} type {kind} "
                f"taught {render(value)} (frame {frames[0]}) and {hexword(self.write)} "
                f"wrote it (frame {frames[-1]})",
                (*frames, event.request.seq, event.reply.seq),
            )


def _entry(poses: list[Any], kind: int) -> list[float] | None:
    if not 1 <= kind <= len(poses) or not isinstance(poses[kind - 1], list):
        return None
    values = [as_float(v) for v in poses[kind - 1]]
    return None if any(v is None for v in values) else [v for v in values if v is not None]
