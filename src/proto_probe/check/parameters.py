"""What the controller stores per (robot, conveyorID): the parameter groups, and check's model following them.

A *parameter group* is data, declared once for check and certify in the profile (profile.yaml
``parameters``): the set command that stores it (if any), the inquiry and reply that read it
back, its top-level fields, its live fields (masked: they change on their own, e.g.
``conveyor.encoderValue``), the requests that change it unpredictably, and the few facts check
and certify read differently (degree twins, taught poses; profile.yaml says how).
`parameter_groups` reads that section once per profile into `Group`s; check's state rules and
certify's expected-state model (certify/expected.py) both follow those groups and compare what
an inquiry returns through the one numeric policy (`proto_probe.protocol.numeric.differences`,
with ``parameters.tolerance``).

The `ParameterModel` follows, from the requests and replies a recording shows, what each
parameter group of each conveyor should hold and where that knowledge came from (a set, a copy,
a clear, or an observed reply).  Each state rule owns one model, so a rule that fails cannot
corrupt another's view.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Final, Literal, NamedTuple

from ..errors import UsageError
from ..protocol.catalog import Profile, hexword
from ..protocol.domain import Domain
from ..protocol.numeric import (
    DEFAULT_TOLERANCE,
    FieldPath,
    Tolerance,
    differences,
    parse_path,
    tolerance,
    without_paths,
)
from ..trace.messages import Message, identity

Key = tuple[int, int]  #: (robot, conveyorID)
#: "partial": stored by a set that left documented fields out; the spec does not say whether a
#: controller stores such a set or ignores it, so what it carried is asserted at warning level only
Origin = Literal["set", "partial", "reply", "copy", "clear"]


@dataclass(frozen=True, slots=True)
class Group:
    """One piece of stored state of a (robot, conveyor), as one inquiry returns it (profile.yaml
    ``parameters.groups`` documents each attribute)."""

    name: str
    inquire: int
    reply: int
    fields: tuple[str, ...]
    set: int | None = None  #: the request that stores the group (None: only read back, never set)
    live: tuple[FieldPath, ...] = ()  #: values that change on their own: masked in every comparison
    degrees: tuple[str, ...] = ()  #: fields that are the degree twin of a radian field
    taught: tuple[FieldPath, ...] = ()  #: where taught poses land: not predicted by the set
    parameter: bool = False  #: copied by the copy request, reset by the clear request
    #: requests that change the group in a way none of its requests predicts
    changed_by: tuple[int, ...] = ()
    #: of those, (request, reply fields carrying the new values)
    answered_by: tuple[tuple[int, tuple[str, ...]], ...] = ()
    key: str | None = None  #: a request field that selects one of several records (posNum)

    def carried(self, payload: Any, fields: Iterable[str] | None = None) -> dict[str, Any]:
        """The group's ``fields`` (default: all) that ``payload`` carries (a shallow copy)."""
        names = self.fields if fields is None else fields
        return {f: payload[f] for f in names if f in payload} if isinstance(payload, dict) else {}

    def observed(self, payload: Any, fields: Iterable[str] | None = None) -> dict[str, Any]:
        """What a reply shows of the group's ``fields``: `carried`, live values masked (a copy)."""
        shown: dict[str, Any] = without_paths(self.carried(payload, fields), self.live)
        return shown


class Copy(NamedTuple):
    """The request that copies every parameter group of one conveyor to another."""

    command: int
    src: str  #: the request field naming the source conveyor
    dst: str  #: the request field naming the destination conveyor


@dataclass(frozen=True)
class ParameterGroups:
    """A profile's parameter groups and the requests that copy and clear them."""

    groups: Mapping[str, Group]
    copy: Copy | None = None
    clear: int | None = None
    #: how far a number read back may lie from the one expected (``parameters.tolerance``)
    tolerance: Tolerance = DEFAULT_TOLERANCE

    @property
    def commands(self) -> frozenset[int]:
        """Every command word a model following these groups watches."""
        words: set[int] = set()
        for g in self.groups.values():
            words.update(c for c in (g.set, g.inquire, g.reply) if c is not None)
            words.update(g.changed_by)
        words.update(c for c in (self.copy_command, self.clear) if c is not None)
        return frozenset(words)

    @property
    def copy_command(self) -> int | None:
        return None if self.copy is None else self.copy.command

    def by_inquiry(self) -> dict[int, Group]:
        return {g.inquire: g for g in self.groups.values()}

    def parameters(self, only: Sequence[str] | None = None) -> ParameterGroups:
        """The groups that are parameters (``only``: those of them named), what check's state rules judge."""
        chosen = {name: g for name, g in self.groups.items() if g.parameter and (only is None or name in only)}
        missing = sorted(set(only or ()) - set(chosen))
        if missing:
            raise ValueError(f"unknown parameter group(s) {', '.join(missing)}")
        return replace(self, groups=chosen)


def stored_group(profile: Profile, name: Any) -> Group:
    """The profile's parameter group ``name`` (what a rule parameter ``group`` names)."""
    group = parameter_groups(profile).groups.get(str(name))
    if group is None:
        raise ValueError(f"group must name one of the profile's parameter groups, got {name!r}")
    return group


def compared(group: Group, payload: Any) -> dict[str, Any]:
    """What check's state rules compare of a payload: the group's fields but its degree twins
    (STATE-DEG-RAD's), live values and taught poses (WF-POSITION-PERSIST's) masked."""
    fields = [f for f in group.fields if f not in group.degrees]
    judged: dict[str, Any] = without_paths(group.observed(payload, fields), group.taught)
    return judged


# -- loading ------------------------------------------------------------------------------------

_GROUP_KEYS: Final = frozenset(
    {"set", "inquire", "reply", "fields", "live", "degrees", "taught", "parameter", "changed_by", "answered_by", "key"}
)
_LOADED: dict[tuple[str, str], ParameterGroups] = {}


def parameter_groups(profile: Profile) -> ParameterGroups:
    """The profile's ``parameters`` section (profile.yaml), read once; UsageError when it is
    missing or malformed."""
    where = (profile.name, str(profile.folder))
    found = _LOADED.get(where)
    if found is None:
        try:
            found = _parse(profile, profile.settings.get("parameters"))
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"profile {profile.name!r}: parameters: {exc}") from None
        _LOADED[where] = found
    return found


def _parse(profile: Profile, data: Any) -> ParameterGroups:
    if not isinstance(data, Mapping) or not isinstance(data.get("groups"), Mapping):
        raise ValueError("profile.yaml needs a 'parameters' section with 'groups'")
    unknown = sorted(map(str, set(data) - {"copy", "clear", "tolerance", "groups"}))
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(unknown)}")

    def word(value: Any, what: str) -> int:
        command = _word(value, what)
        if command not in profile:
            raise ValueError(f"{what}: {hexword(command)} is not a message of profile {profile.name}")
        return command

    groups = {str(name): _group(str(name), g, word) for name, g in data["groups"].items()}
    copy = data.get("copy")
    clear = data.get("clear")
    return ParameterGroups(
        groups=groups,
        copy=None
        if not copy
        else Copy(
            word(copy["command"], "copy command"),
            str(copy.get("src", "srcConveyorID")),
            str(copy.get("dst", "dstConveyorID")),
        ),
        clear=None if clear is None else word(clear, "clear"),
        tolerance=tolerance(data.get("tolerance")),
    )


def _group(name: str, g: Any, word: Any) -> Group:
    if not isinstance(g, Mapping):
        raise ValueError(f"group {name}: expected a mapping, got {g!r}")
    unknown = sorted(map(str, set(g) - _GROUP_KEYS))
    if unknown:
        raise ValueError(f"group {name}: unknown key(s) {', '.join(unknown)}")
    fields = tuple(str(f) for f in g["fields"])
    changed_by = tuple(word(c, f"group {name} changed_by") for c in g.get("changed_by", ()))
    answered_by = tuple(
        (word(c, f"group {name} answered_by"), tuple(str(f) for f in shown))
        for c, shown in (g.get("answered_by") or {}).items()
    )
    for command, shown in answered_by:
        if command not in changed_by:
            raise ValueError(f"group {name}: answered_by {hexword(command)} is not in changed_by")
        if not set(shown) <= set(fields):
            raise ValueError(f"group {name}: answered_by {hexword(command)} names fields not in fields")
    degrees = tuple(str(f) for f in g.get("degrees", ()))
    if not set(degrees) <= set(fields):
        raise ValueError(f"group {name}: degrees names fields not in fields")
    return Group(
        name=name,
        inquire=word(g["inquire"], f"group {name} inquire"),
        reply=word(g["reply"], f"group {name} reply"),
        fields=fields,
        set=None if g.get("set") is None else word(g["set"], f"group {name} set"),
        live=tuple(parse_path(p) for p in g.get("live", ())),
        degrees=degrees,
        taught=tuple(parse_path(p) for p in g.get("taught", ())),
        parameter=bool(g.get("parameter", False)),
        changed_by=changed_by,
        answered_by=answered_by,
        key=None if g.get("key") is None else str(g["key"]),
    )


def _word(value: Any, what: str) -> int:
    """A command word from data: an integer (YAML reads 0x4802 as one) or a hex string."""
    if isinstance(value, bool):
        raise ValueError(f"{what}: expected a command word, got {value!r}")
    if isinstance(value, int):
        return value
    try:
        return int(str(value), 16)
    except ValueError:
        raise ValueError(f"{what}: expected a command word like 0x4802, got {value!r}") from None


# -- check's model ------------------------------------------------------------------------------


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

    def __init__(self, config: ParameterGroups, domain: Domain | None = None) -> None:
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
        if command == cfg.clear:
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
                self._known[(key, g.name)] = Known(compared(g, msg.documented), origin, (msg.seq,))
            else:  # the reaction to a malformed set, or one outside the domain, is undocumented
                self._known.pop((key, g.name), None)
        for g in self._by_change.get(command, ()):
            if key is not None:
                self._known.pop((key, g.name), None)

    def _copy(self, msg: Message) -> None:
        copy = self.config.copy
        assert copy is not None
        dst = identity(msg.payload, copy.dst)
        if dst is None:
            return
        src = identity(msg.payload, copy.src)
        for g in self.config.groups.values():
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
        value = compared(group, reply.payload)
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
