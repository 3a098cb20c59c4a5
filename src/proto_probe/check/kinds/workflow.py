"""Workflow ordering: the sequences the spec names (user-frame calibration, tracking-range
teaching, move after inquire, sensor calibration under sensor identification).

Every workflow rule follows the state of (robot, conveyorID) across the connections of the
capture and decides only what the capture shows: a step whose prerequisite may simply lie before
the start of the capture is "not checked".  The exact criterion of each rule is stated in its
description in rules.yaml.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

from ...protocol.catalog import hexword
from ...protocol.numeric import as_int, dotted, parse_path, render, same, value_at
from ...trace.messages import Message, identity
from ...trace.pairing import Answered, PairEvent
from ...trace.records import ConnEvent, Direction, Record
from ..findings import Finding
from ..parameters import Key, stored_group
from ..registry import Rule, RuleConfigError, RuleContext, RuleSpec, _command, rule_kind
from .state import where


class _KeyedRule(Rule):
    """A rule with per-(robot, conveyorID) state, forgotten on the requests ``forget_on`` names
    (command word -> the field naming the affected conveyor) and on a gap in the client's bytes."""

    PARAMS: ClassVar[Mapping[str, Any]] = {"forget_on": {}}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.forget_on: dict[int, str] = {
            _command(c, "forget_on"): str(f) for c, f in dict(self.params["forget_on"]).items()
        }

    def forgotten(self, msg: Message) -> bool:
        """Handle a ``forget_on`` request; True when ``msg`` was one."""
        field = self.forget_on.get(msg.command)
        if field is None:
            return False
        key = identity(msg.payload, field)
        if key is None:
            self.forget_all()
        else:
            self.forget(key)
        return True

    def key_of(self, msg: Message) -> Key | None:
        """The (robot, conveyor) ``msg`` concerns; None when it names none or was a ``forget_on`` request."""
        return None if self.forgotten(msg) else msg.key

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        if self.ctx.streams.lost_client_bytes(record, event):
            self.forget_all()
        return ()

    def forget(self, key: Key) -> None:
        raise NotImplementedError

    def forget_all(self) -> None:
        raise NotImplementedError


@rule_kind("calc-three-points")
class CalcThreePoints(_KeyedRule):
    """0x4810's result is true only when points 1, 2 and 3 were recorded since the last
    clear/cancel; where the reply carries ``status``, each flag says whether its point is."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    #: the facts are the profile's (``workflow: calibration``)
    PARAMS: ClassVar[Mapping[str, Any]] = {
        "forget_on": {},
        "record": None,
        "calculate": None,
        "result": None,
        "clear": None,
        "cancel": None,
        "field": None,
        "points": {},
    }

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.calibrate = self.command_param("record")
        self.calculate = self.command_param("calculate")
        self.result_reply = self.command_param("result")
        self.clear = self.command_param("clear")
        self.cancel = self.command_param("cancel")
        self.point_field = str(self.params["field"])
        self.flags: dict[int, str] = {int(k): str(v) for k, v in dict(self.params["points"]).items()}
        if not self.flags:
            raise RuleConfigError("points must map each calibration point to its status flag")
        self.require_listed(
            (self.calibrate, self.calculate, self.result_reply, self.clear, self.cancel, *self.forget_on)
        )
        #: key -> point -> (recorded?, frame that made it so)
        self.points: dict[Key, dict[int, tuple[bool, int]]] = {}
        #: 0x4810 seq -> the points when it was sent (its reply reflects that moment)
        self._asked: dict[int, dict[int, tuple[bool, int]]] = {}

    def forget(self, key: Key) -> None:
        self.points.pop(key, None)

    def forget_all(self) -> None:
        self.points.clear()
        self._asked.clear()

    def on_message(self, msg: Message) -> Iterable[Finding]:
        key = self.key_of(msg)
        if key is None:
            return ()
        command = msg.command
        if command == self.calculate:
            if msg.valid:
                self._asked[msg.seq] = dict(self.points.get(key, {}))
            return ()
        if command == self.cancel:
            if msg.valid:
                self.points[key] = {p: (False, msg.seq) for p in self.flags}
            else:
                self.forget(key)
            return ()
        if command not in (self.calibrate, self.clear):
            return ()
        point = as_int(msg.get(self.point_field))
        if point is None or point not in self.flags:
            return ()
        if msg.valid:
            self.points.setdefault(key, {})[point] = (command == self.calibrate, msg.seq)
        else:
            self.points.get(key, {}).pop(point, None)
        return ()

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        request = getattr(event, "request", None)
        if request is None or request.command != self.calculate:
            return ()
        asked = self._asked.pop(request.seq, None)
        if not isinstance(event, Answered) or event.doubtful:  # (doubtful: maybe an older request's late reply)
            return ()
        reply = event.reply
        key = request.key
        if key is None or asked is None or reply.command != self.result_reply or not reply.valid:
            return ()
        known = asked
        problems: list[str] = []
        frames = [request.seq, reply.seq]
        undecided = False
        if reply.get("result") is True:
            missing = [p for p in self.flags if p in known and not known[p][0]]
            if missing:
                since = max(known[p][1] for p in missing)
                frames.append(since)
                problems.append(
                    f"result true, but point(s) {', '.join(map(str, missing))} were not recorded "
                    f"since the clear/cancel of frame {since}; expected true only once posNum "
                    f"{', '.join(map(str, self.flags))} are all recorded"
                )
            elif len([p for p in self.flags if p in known]) < len(self.flags):
                undecided = True
        status = reply.get("status")
        if isinstance(status, dict):
            for point, flag in self.flags.items():
                state = known.get(point)
                shown = status.get(flag)
                if state is not None and isinstance(shown, bool) and shown != state[0]:
                    frames.append(state[1])
                    problems.append(
                        f"status.{flag} is {render(shown)}, but point {point} was "
                        f"{'recorded' if state[0] else 'cleared'} (frame {state[1]})"
                    )
        if problems:
            return [
                self.fail(
                    self.calculate,
                    f"{reply.hex} answering {request.hex} for {where(key)}: " + "; ".join(problems),
                    frames,
                )
            ]
        if undecided:
            self.not_checked()
        else:
            self.passed()
        return ()


@rule_kind("requires-prior")
class RequiresPrior(_KeyedRule):
    """The client sends ``request`` only after a ``prior`` for the same robot and conveyor.

    Passes when a ``prior`` was seen earlier in the capture (any connection); fails when none
    was and the capture holds the request's whole connection (its opening was seen, no gap);
    otherwise not checked (the prior may be before the capture started).
    """

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PARAMS: ClassVar[Mapping[str, Any]] = {"forget_on": {}, "request": None, "prior": None}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.request = self.command_param("request")
        self.prior = self.command_param("prior")
        self.require_listed((self.request, self.prior, *self.forget_on))
        self.seen: dict[Key, int] = {}
        self.gapped: set[int] = set()

    def forget(self, key: Key) -> None:
        self.seen.pop(key, None)

    def forget_all(self) -> None:
        self.seen.clear()

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        if event.kind == "gap" and record.dir == Direction.C2S:
            self.gapped.add(record.conn)  # its start, or part of it, is not in the capture
        return ()

    def on_message(self, msg: Message) -> Iterable[Finding]:
        key = self.key_of(msg)
        if key is None or not msg.valid:
            return ()
        if msg.command == self.prior:
            self.seen[key] = msg.seq
            return ()
        if msg.command != self.request:
            return ()
        if key in self.seen:
            self.passed()
            return ()
        if not self.ctx.streams.opened(msg.conn) or msg.conn in self.gapped:
            self.not_checked()
            return ()
        return [
            self.fail(
                self.request,
                f"client sent {msg.hex} for {where(key)} without a prior "
                f"{hexword(self.prior)} since its connection opened; the spec says "
                f"{hexword(self.prior)} first",
                (msg.seq,),
            )
        ]


@rule_kind("requires-setting")
class RequiresSetting(_KeyedRule):
    """The ``steps`` requests make sense only while a stored setting has one value (sensor
    calibration only with sensor identification).  The setting is at ``path`` of a parameter
    ``group`` (profile.yaml): known from the group's set request or from its inquiry's reply; a
    step while it is unknown is not checked."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PARAMS: ClassVar[Mapping[str, Any]] = {
        "forget_on": {},
        "steps": [],
        "group": None,
        "path": None,
        "value": None,
        "meaning": "",
    }

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.steps = frozenset(self.commands_param("steps"))
        group = stored_group(ctx.profile, self.params["group"])
        if group.set is None:
            raise RuleConfigError(f"group {group.name} has no set request: its setting cannot be stored")
        self.set, self.inquire, self.reply = group.set, group.inquire, group.reply
        if self.params["path"] is None or self.params["value"] is None:
            raise RuleConfigError("path and value must say which setting the steps need")
        self.path = parse_path(str(self.params["path"]))
        self.value = self.params["value"]
        self.require_listed((*self.steps, self.set, self.inquire, self.reply, *self.forget_on))
        self.known: dict[Key, tuple[Any, int, int]] = {}  # value, frame, command that told it
        self._asked: dict[int, tuple[Any, int, int] | None] = {}

    def forget(self, key: Key) -> None:
        self.known.pop(key, None)

    def forget_all(self) -> None:
        self.known.clear()
        self._asked.clear()

    def on_message(self, msg: Message) -> Iterable[Finding]:
        key = self.key_of(msg)
        if key is None:
            return ()
        if msg.command == self.set:
            if msg.valid:
                value = value_at(msg.documented, self.path)
                if value is not None:  # a partial set without the setting leaves it as it was
                    self.known[key] = (value, msg.seq, msg.command)
            else:
                self.forget(key)
            return ()
        if msg.command == self.inquire:
            self._asked[msg.seq] = self.known.get(key)
            return ()
        if msg.command not in self.steps or not msg.valid:
            return ()
        known = self.known.get(key)
        if known is None:
            self.not_checked()
            return ()
        value, frame, source = known
        if same(value, self.value):  # JSON equality: 1.0 is 1, true is not
            self.passed()
            return ()
        meaning = f" ({self.params['meaning']})" if self.params["meaning"] else ""
        return [
            self.fail(
                msg.command,
                f"client sent {msg.hex} for {where(key)} while {dotted(self.path)} is "
                f"{render(value)} (from {hexword(source)}, frame {frame}); expected it only "
                f"with {dotted(self.path)} {render(self.value)}{meaning}",
                (frame, msg.seq),
            )
        ]

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        request = getattr(event, "request", None)
        if request is None or request.command != self.inquire:
            return ()
        asked = self._asked.pop(request.seq, None)
        key = request.key
        if isinstance(event, Answered) and event.doubtful and key is not None:
            self.known.pop(key, None)  # maybe an older inquiry's late reply: the value is not known
        elif (
            isinstance(event, Answered)
            and event.reply.command == self.reply
            and event.reply.valid
            and key is not None
            and self.known.get(key) is asked
        ):  # no set since the inquiry
            self.known[key] = (value_at(event.reply.payload, self.path), event.reply.seq, self.reply)
        return ()
