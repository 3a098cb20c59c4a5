"""What the controller stores per (robot, conveyorID): parameter groups and the model following them.

A *parameter group* is data (rules.yaml ``parameters.groups``): the set command that stores it
(if any), the inquiry and reply that read it back, its top-level fields and the live fields that
are masked (they change on their own, e.g. ``conveyor.encoderValue``).  The `ParameterModel`
follows, from the requests and replies it is shown, what each group of each conveyor should
hold and where that knowledge came from (a set, a copy, a clear, or an observed reply).  Each
state rule owns one model, so a rule that fails cannot corrupt another's view.  Values are
compared by the one numeric policy (`proto_probe.protocol.numeric`), with ``parameters.tolerance``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from ..protocol.domain import Domain
from ..protocol.numeric import FieldPath, Tolerance, differences, parse_path, tolerance, without_path
from ..trace.messages import Message, identity
from .registry import RuleConfigError, _command

Key = tuple[int, int]  #: (robot, conveyorID)
#: "partial": stored by a set that left documented fields out; the spec does not say whether a
#: controller stores such a set or ignores it, so what it carried is asserted at warning level only
Origin = Literal["set", "partial", "reply", "copy", "clear"]


@dataclass(frozen=True, slots=True)
class Group:
    name: str
    set: int | None  #: the request that stores the group (None: only observed, never set)
    inquire: int
    reply: int
    fields: tuple[str, ...]
    masked: tuple[FieldPath, ...] = ()
    #: requests that change the group in a way that cannot be predicted (calibrate from pose...)
    changed_by: tuple[int, ...] = ()

    def extract(self, payload: Any) -> dict[str, Any]:
        """The group's fields of a payload, masked fields removed (a copy; the payload is untouched)."""
        value = {f: payload[f] for f in self.fields if f in payload} if isinstance(payload, dict) else {}
        for path in self.masked:
            value = without_path(value, path)
        return value


@dataclass(frozen=True)
class ModelConfig:
    groups: Mapping[str, Group]
    copy_command: int | None = None
    copy_src: str = "srcConveyorID"
    copy_dst: str = "dstConveyorID"
    clear_command: int | None = None
    tolerance: Tolerance = field(default_factory=Tolerance)

    @property
    def commands(self) -> frozenset[int]:
        """Every command word a model built from this config watches."""
        words: set[int] = set()
        for g in self.groups.values():
            words.update(c for c in (g.set, g.inquire, g.reply) if c is not None)
            words.update(g.changed_by)
        words.update(c for c in (self.copy_command, self.clear_command) if c is not None)
        return frozenset(words)

    def by_inquiry(self) -> dict[int, Group]:
        return {g.inquire: g for g in self.groups.values()}


def model_config(data: Mapping[str, Any], only: Sequence[str] | None = None) -> ModelConfig:
    """Build a `ModelConfig` from rules.yaml's ``parameters`` section (``only``: group names)."""
    if not isinstance(data, Mapping) or not isinstance(data.get("groups"), Mapping):
        raise RuleConfigError("rules.yaml needs a 'parameters' section with 'groups'")
    groups: dict[str, Group] = {}
    for name, g in data["groups"].items():
        if only is not None and name not in only:
            continue
        groups[name] = Group(
            name=name,
            set=None if g.get("set") is None else _command(g["set"], f"group {name} set"),
            inquire=_command(g["inquire"], f"group {name} inquire"),
            reply=_command(g["reply"], f"group {name} reply"),
            fields=tuple(g["fields"]),
            masked=tuple(parse_path(p) for p in g.get("masked", ())),
            changed_by=tuple(_command(c, f"group {name} changed_by") for c in g.get("changed_by", ())),
        )
    if only is not None:
        missing = sorted(set(only) - set(groups))
        if missing:
            raise RuleConfigError(f"unknown parameter group(s) {', '.join(missing)}")
    copy = data.get("copy") or {}
    clear = data.get("clear")
    return ModelConfig(
        groups=groups,
        copy_command=None if not copy else _command(copy["command"], "copy command"),
        copy_src=str(copy.get("src", "srcConveyorID")),
        copy_dst=str(copy.get("dst", "dstConveyorID")),
        clear_command=None if clear is None else _command(clear, "clear command"),
        tolerance=tolerance(data.get("tolerance")),
    )


@dataclass(frozen=True, slots=True)
class Known:
    """What one group of one conveyor should hold, and how that is known."""

    value: dict[str, Any] | None  #: None: changed, to values not known (e.g. the defaults of a clear)
    origin: Origin
    frames: tuple[int, ...]  #: the records that established it
    #: for a clear: what the group held before, and how that was known
    before: Known | None = None


class ParameterModel:
    """Follows, request by request, what each parameter group of each conveyor holds."""

    def __init__(self, config: ModelConfig, domain: Domain | None = None) -> None:
        self.config = config
        #: the domain of valid input: a set outside it leaves its groups unknown
        self.domain = domain
        self._known: dict[tuple[Key, str], Known] = {}
        self._by_set: dict[int, list[Group]] = {}
        self._by_change: dict[int, list[Group]] = {}
        for g in config.groups.values():
            if g.set is not None:
                self._by_set.setdefault(g.set, []).append(g)
            for c in g.changed_by:
                self._by_change.setdefault(c, []).append(g)

    def get(self, key: Key, group: str) -> Known | None:
        return self._known.get((key, group))

    def forget_all(self) -> None:
        """The capture lost client bytes: any set may have been missed."""
        self._known.clear()

    def request(self, msg: Message) -> None:
        """A client request: stores, changes, copies or clears groups."""
        command = msg.command
        cfg = self.config
        if command == cfg.copy_command:
            self._copy(msg)
            return
        key = msg.key
        if command == cfg.clear_command:
            if key is None:
                return
            for g in cfg.groups.values():
                before = self._known.get((key, g.name))
                if msg.valid:
                    self._known[(key, g.name)] = Known(None, "clear", (msg.seq,), before)
                else:  # the controller's reaction to a malformed clear is undocumented
                    self._known.pop((key, g.name), None)
            return
        inside = self.domain is None or self.domain.inside(command, msg.payload)
        for g in self._by_set.get(command, ()):
            if key is None:
                continue
            if msg.valid and inside:  # a partial set asserts only the documented fields it carried
                origin: Origin = "partial" if msg.partial else "set"
                self._known[(key, g.name)] = Known(g.extract(msg.documented), origin, (msg.seq,))
            else:  # the reaction to a malformed set, or one outside the domain, is undocumented
                self._known.pop((key, g.name), None)
        for g in self._by_change.get(command, ()):
            if key is not None:
                self._known.pop((key, g.name), None)

    def _copy(self, msg: Message) -> None:
        cfg = self.config
        dst = identity(msg.payload, cfg.copy_dst)
        if dst is None:
            return
        src = identity(msg.payload, cfg.copy_src)
        for g in cfg.groups.values():
            if not msg.valid:  # ignored or applied: the reaction to a malformed copy is undocumented
                self._known.pop((dst, g.name), None)
                continue
            known = None if src is None else self._known.get((src, g.name))
            # a partial set the source may have ignored: what it holds is not known
            value = None if known is None or known.origin == "partial" else known.value
            self._known[(dst, g.name)] = Known(value, "copy", (msg.seq, *(known.frames if known else ())))

    def observe(self, key: Key, group: Group, reply: Message) -> None:
        """An inquiry's valid reply: from now on the group is known to hold what it returned.

        A reply confirming values deliberately stored (by a set or a copy) keeps that origin:
        a later clear must still reset them, a later inquiry must still return them.
        """
        value = group.extract(reply.payload)
        prev = self._known.get((key, group.name))
        if (
            prev is not None
            and prev.origin in ("set", "partial", "copy")
            and prev.value is not None
            and not differences(prev.value, value, self.config.tolerance)
        ):
            # a partial set read back as carried was stored: from now on it is as good as a set
            origin: Origin = "set" if prev.origin == "partial" else prev.origin
            self._known[(key, group.name)] = Known(value, origin, prev.frames)
        else:
            self._known[(key, group.name)] = Known(value, "reply", (reply.seq,))

    def unknown(self, key: Key, group: Group) -> None:
        self._known.pop((key, group.name), None)
