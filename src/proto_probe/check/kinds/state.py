"""State consistency: what a set stored, a copy copied and a clear reset is what the next
inquiry returns; angles in radians and their degree twins agree.

State is one controller's, keyed by (robot, conveyorID) and shared by every connection of the
capture.  An inquiry whose group was never set (nor copied, nor cleared) in the capture is "not
checked": a capture that starts mid-session proves nothing either way; so is one after a set
with a value outside the profile's domain of valid input (domain.yaml: the controller may have
stored, clamped or ignored it, undocumented).  Each inquiry's valid
reply then becomes the known state, so one defect is reported once, at the first inquiry
after the request that should have changed it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from ...protocol.catalog import hexword
from ...protocol.domain import load_domain
from ...protocol.numeric import (
    Tolerance,
    as_float,
    degrees_agree,
    differences,
    format_path,
    render,
    summarize,
    to_degrees,
    value_at,
)
from ...trace.messages import Message
from ...trace.pairing import Answered, PairEvent
from ...trace.records import ConnEvent, Direction, Record
from ..findings import Finding
from ..parameters import Group, Key, Known, ParameterModel, compared, parameter_groups
from ..registry import Hook, Rule, RuleConfigError, RuleContext, RuleSpec, _command, rule_kind

_NOT_ASKED: Any = object()


def where(key: Key) -> str:
    return f"robot {key[0]} conveyor {key[1]}"


class _ModelRule(Rule):
    """A rule judging inquiry replies against a `ParameterModel` of its own."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PARAMS: ClassVar[Mapping[str, Any]] = {"groups": None}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        if "parameters" in ctx.definitions:  # a rules file of old, whose groups would be ignored
            raise RuleConfigError(
                "parameter groups are the profile's data (profile.yaml parameters), not a rules file's"
            )
        only = self.params["groups"]
        self.config = parameter_groups(ctx.profile).parameters(None if only is None else list(only))
        self.model = ParameterModel(self.config, load_domain(ctx.profile))
        self.by_inquiry = self.config.by_inquiry()
        self.require_listed(self.config.commands)
        #: inquiry seq -> what the model knew when it was sent (replies are judged against it)
        self._asked: dict[int, Known | None] = {}

    def on_message(self, msg: Message) -> Iterable[Finding]:
        group = self.by_inquiry.get(msg.command)
        if group is not None:
            key = msg.key
            if key is not None and msg.valid:
                # the reply tells the state when the controller read the request, not when
                # the reply arrives: a set sent meanwhile does not apply to it
                self._asked[msg.seq] = self.model.get(key, group.name)
            return ()
        self.model.request(msg)
        return ()

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        if self.ctx.streams.lost_client_bytes(record, event):
            self.model.forget_all()
            self.reset()
        return ()

    def reset(self) -> None:
        """The capture lost client bytes (subclasses drop what they inferred)."""

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        request = getattr(event, "request", None)
        asked = _NOT_ASKED if request is None else self._asked.pop(request.seq, _NOT_ASKED)
        if not isinstance(event, Answered):
            return ()
        group = self.by_inquiry.get(event.request.command)
        if group is None or event.reply.command != group.reply:
            return ()
        key = event.request.key
        if key is None or not event.request.valid:
            return ()
        current = self.model.get(key, group.name)
        known = current if asked is _NOT_ASKED else asked
        if not event.reply.valid or event.doubtful:
            # REPLY-SCHEMA's finding, or maybe an older inquiry's late reply: the state is unknown from here on
            if known is current:
                self.model.unknown(key, group)
            return ()
        found = self.judge(key, group, known, event)
        if known is current:  # nothing changed it since the request was sent
            self.model.observe(key, group, event.reply)
        return found

    def judge(self, key: Key, group: Group, known: Known | None, event: Answered) -> Iterable[Finding]:
        raise NotImplementedError

    def frames(self, known: Known, event: Answered) -> tuple[int, ...]:
        return (*known.frames, event.request.seq, event.reply.seq)


@rule_kind("set-inquire")
class SetInquire(_ModelRule):
    """After a set, the group's next inquiry returns what was stored (masked fields aside).

    ``partial: false`` judges sets that carried every documented field; ``partial: true`` judges
    only partial sets (documented fields left out), whose storing the spec leaves open: a
    controller may store the fields carried or ignore the set, so that rule is a warning.
    """

    PARAMS: ClassVar[Mapping[str, Any]] = {"groups": None, "partial": False}

    def judge(self, key: Key, group: Group, known: Known | None, event: Answered) -> Iterable[Finding]:
        if group.set is None:
            return ()
        judged = "partial" if self.params["partial"] else "set"
        if known is None or known.origin == "reply":
            if judged == "set":
                self.not_checked()
            return ()
        if known.origin == "partial" and judged == "set":  # the partial rule's, at warning level
            self.not_checked()
            return ()
        if known.origin != judged or known.value is None:
            return ()
        diffs = differences(known.value, compared(group, event.reply.payload), self.config.tolerance)
        if not diffs:
            self.passed()
            return ()
        if judged == "partial":
            return [
                self.fail(
                    group.set,
                    f"{event.reply.hex} answering {event.request.hex} for {where(key)} does not "
                    f"return what the partial {hexword(group.set)} (frame {known.frames[0]}) "
                    f"carried: {summarize(diffs)}; the spec does not say whether a set that "
                    "leaves fields out is stored or ignored",
                    self.frames(known, event),
                )
            ]
        return [
            self.fail(
                group.set,
                f"{event.reply.hex} answering {event.request.hex} for {where(key)} does not "
                f"return what {hexword(group.set)} (frame {known.frames[0]}) stored: "
                f"{summarize(diffs)}",
                self.frames(known, event),
            )
        ]


@rule_kind("copy")
class Copy(_ModelRule):
    """After a copy src -> dst, dst's next inquiry of each group returns src's values."""

    def judge(self, key: Key, group: Group, known: Known | None, event: Answered) -> Iterable[Finding]:
        if known is None or known.origin != "copy":
            return ()
        if known.value is None:
            self.not_checked()  # the source's values were not known at the time of the copy
            return ()
        diffs = differences(known.value, compared(group, event.reply.payload), self.config.tolerance)
        if not diffs:
            self.passed()
            return ()
        copy = self.config.copy_command
        return [
            self.fail(
                copy,
                f"{event.reply.hex} for {where(key)} after {hexword(copy or 0)} (frame "
                f"{known.frames[0]}) does not return the copied source's values: "
                f"{summarize(diffs)}",
                self.frames(known, event),
            )
        ]


@dataclass(frozen=True, slots=True)
class Defaults:
    """What a group held right after a clear: its defaults, if the controller resets at all."""

    value: dict[str, Any]
    frames: tuple[int, ...]  #: the clear and the reply that showed them
    #: the clear visibly changed the values (they were not merely left as they were)
    proven: bool


@rule_kind("clear")
class Clear(_ModelRule):
    """After a clear, the next inquiry returns the defaults.

    Defaults are not documented, and a set or a copy may store exactly them (an HMI saving a
    fresh form; a copy of a conveyor still at its defaults), so values that come back unchanged
    prove nothing by themselves.  What a conformant controller returns after every clear is the
    same defaults (the same for every conveyor of the group), so the first clear's inquiry of a
    group in the capture shows them, and every later clear must return the same: values held
    before it that differ from them must not come back unchanged.  The first clear itself is
    not checked unless it visibly changed the values (a pass).
    """

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.defaults: dict[str, Defaults] = {}

    def reset(self) -> None:
        self.defaults.clear()

    def judge(self, key: Key, group: Group, known: Known | None, event: Answered) -> Iterable[Finding]:
        if known is None or known.origin != "clear":
            return ()
        now = compared(group, event.reply.payload)
        tol = self.config.tolerance
        before = known.before
        held = None if before is None else before.value
        changed = held is not None and bool(differences(held, now, tol))
        shown = Defaults(now, (known.frames[0], event.reply.seq), changed)
        learned = self.defaults.get(group.name)
        if learned is None:
            self.defaults[group.name] = shown
            if changed:
                self.passed()
            else:
                self.not_checked()  # the values before may have been the defaults already
            return ()
        diffs = differences(learned.value, now, tol)
        if not diffs:
            self.passed()
            return ()
        clear = hexword(self.config.clear or 0)
        head = f"{event.reply.hex} for {where(key)} after {clear} (frame {known.frames[0]})"
        if before is not None and not changed:
            text = (
                f"{head} still returns the values held before the clear (frame {before.frames[0]}), not the "
                f"defaults the clear of frame {learned.frames[0]} gave: {summarize(diffs)}"
            )
        elif learned.proven:
            text = f"{head} differs from the defaults the clear of frame {learned.frames[0]} gave: {summarize(diffs)}"
        else:
            text = (
                f"{head} differs from what the clear of frame {learned.frames[0]} left: {summarize(diffs)}; "
                f"{'that clear left its values as they were' if changed else 'one of them did not reset'}"
            )
        if changed and not learned.proven:  # this clear's values are the better evidence of the defaults
            self.defaults[group.name] = shown
        frames = (*(before.frames if before is not None else ()), *self.frames(known, event), *learned.frames)
        return [self.fail(self.config.clear, text, tuple(dict.fromkeys(frames)))]


@dataclass(frozen=True, slots=True)
class Twin:
    rad: str
    deg: str
    linear: tuple[str | int, ...]
    angular: tuple[str | int, ...]


def _twin(entry: Mapping[str, Any]) -> Twin:
    return Twin(str(entry["rad"]), str(entry["deg"]), tuple(entry.get("linear", ())), tuple(entry.get("angular", ())))


@rule_kind("deg-rad-twins")
class DegRadTwins(Rule):
    """A field without ``Deg`` is in radians and its ``...Deg`` twin is the same quantity in
    degrees: angles agree by either standard conversion within ``rel`` of their magnitude, or
    (below `numeric.MODULO_LIMIT` degrees) within ``angle_deg`` modulo 360; lengths are equal
    within ``linear`` (or ``rel`` of their magnitude).  See `numeric.degrees_agree`."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.S2C})
    PARAMS: ClassVar[Mapping[str, Any]] = {"twins": {}, "angle_deg": 0.01, "linear": 0.001, "rel": 1e-6}
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message"})

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.twins: dict[int, tuple[Twin, ...]] = {
            _command(word, "twins"): tuple(_twin(t) for t in entries)
            for word, entries in dict(self.params["twins"]).items()
        }
        if not self.twins:
            raise RuleConfigError("twins must map reply command words to radian/degree field pairs")
        self.require_listed(self.twins)
        self.angle_tol = float(self.params["angle_deg"])
        self.rel = float(self.params["rel"])
        self.linear_tol = Tolerance(float(self.params["linear"]), self.rel)

    def on_message(self, msg: Message) -> Iterable[Finding]:
        twins = self.twins.get(msg.command)
        if twins is None or not msg.valid:
            return ()
        wrong: list[str] = []
        for twin in twins:
            wrong.extend(self._compare(msg.payload, twin))
        if not wrong:
            self.passed()
            return ()
        return [
            self.fail(
                msg.command,
                f"{msg.hex} radians and degrees disagree: {'; '.join(wrong[:4])}"
                + (f"; and {len(wrong) - 4} more" if len(wrong) > 4 else ""),
                (msg.seq,),
            )
        ]

    def _compare(self, payload: Any, twin: Twin) -> Sequence[str]:
        out: list[str] = []
        for index in twin.linear:
            rad, deg = (twin.rad, index), (twin.deg, index)
            a, b = value_at(payload, rad), value_at(payload, deg)
            if as_float(a) is not None and as_float(b) is not None and not self.linear_tol.close(a, b):
                out.append(f"{format_path(deg)} is {render(b)}, {format_path(rad)} is {render(a)} (expected equal)")
        for index in twin.angular:
            rad, deg = (twin.rad, index), (twin.deg, index)
            x, y = as_float(value_at(payload, rad)), as_float(value_at(payload, deg))
            if x is None or y is None or degrees_agree(x, y, self.angle_tol, self.rel):
                continue
            out.append(
                f"{format_path(deg)} is {render(y)} deg, {format_path(rad)} {render(x)} rad is "
                f"{render(to_degrees(x))} deg"
            )
        return out
