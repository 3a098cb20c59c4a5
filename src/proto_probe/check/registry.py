"""The registry of rule kinds, and the rules a profile's ``rules.yaml`` instantiates from them.

A rule *kind* is code (a class registered with `@rule_kind("name")`); a *rule* is data: an id,
a severity, the spec section it comes from, the command words it concerns and the kind's
parameters.  Adding a profile's rules is new data; a new kind of check is a new class.

A rule sees only what it asks for: the engine calls the hooks a kind overrides
(`on_message`, `on_pair`, `on_decode_error`, `on_connection`, `on_finish`), and `on_message` /
`on_pair` only for the rule's ``messages`` (every message when the list is empty).  Hooks return
findings; a rule counts its own coverage through `passed`, `not_checked` and `fail`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, cast, get_args

import yaml

from ..errors import InputError, UsageError
from ..protocol.catalog import Profile, hexword
from ..protocol.resources import load_yaml
from ..trace.messages import Message
from ..trace.pairing import PairEvent
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError
from .findings import Finding, Severity, Side
from .workflows import workflow

Hook = Literal["on_message", "on_pair", "on_decode_error", "on_connection", "on_finish"]
HOOKS: tuple[Hook, ...] = get_args(Hook)


#: whose behaviour a rule judges, as rules.yaml states it: one side, or ``sender`` for rules about
#: bytes either side may send (the frame rules): the side that sent them (c2s client, s2c controller)
RuleSide = Literal["controller", "client", "sender"]


def side_of(direction: Direction | None) -> Side:
    """The side that sent bytes of this direction (a record without one: the controller's)."""
    return "client" if direction == Direction.C2S else "controller"


class RuleConfigError(InputError, ValueError):
    """A rule whose data does not fit its kind (unknown parameter, command not listed, ...): an
    input error, and a ValueError as it always was (the loaders say which file in one line)."""


@dataclass(frozen=True, slots=True)
class RuleSpec:
    """One rule as the profile's data states it."""

    id: str
    kind: str
    severity: Severity
    section: str
    messages: tuple[int, ...]  #: command words the rule concerns; () = every message
    description: str
    params: Mapping[str, Any] = field(default_factory=dict)
    side: RuleSide = field(kw_only=True)  #: required, in rules.yaml too (`parse_rule`)


class StreamState:
    """Facts about the connections' byte streams that rules need and the engine keeps.

    A stream is *resyncing* after a gap in the capture, or from the start of a connection the
    capture did not see open, until its first whole frame: bytes there are the capture's
    artifact (it started or resumed mid-frame), not the peer's fault.
    """

    __slots__ = ("_closed", "_gap", "_last", "_opened")

    def __init__(self) -> None:
        #: the time of each stream's last whole frame (its keys: the streams that have had one)
        self._last: dict[tuple[int, Direction], float] = {}
        self._opened: set[int] = set()
        self._gap: set[tuple[int, Direction]] = set()
        self._closed: set[tuple[int, Direction]] = set()

    def update(self, record: Record) -> None:
        item = record.item
        if not isinstance(item, ConnEvent):
            return
        conn, d = record.conn, record.dir
        if item.kind == "open":
            self._opened.add(conn)
        elif item.kind == "gap" and d is not None:
            self._gap.add((conn, d))
        elif item.kind == "half_close" and d is not None:
            self._closed.add((conn, d))
        elif item.kind in ("close", "refused"):
            self._closed.update(((conn, Direction.C2S), (conn, Direction.S2C)))

    def framed(self, conn: int, d: Direction, t: float) -> None:
        """A whole frame arrived on this stream (called by the engine for every frame)."""
        key = (conn, d)
        self._last[key] = t
        if self._gap:
            self._gap.discard(key)

    def frame_times(self) -> tuple[dict[tuple[int, Direction], float], set[tuple[int, Direction]]]:
        """The streams' last whole frame times and the streams resyncing after a gap, as `framed`
        keeps them (the check engine's lane does what `framed` does)."""
        return self._last, self._gap

    def last_frame_time(self, conn: int, d: Direction) -> float | None:
        return self._last.get((conn, d))

    def opened(self, conn: int) -> bool:
        return conn in self._opened

    def resyncing(self, conn: int, d: Direction) -> bool:
        key = (conn, d)
        return key in self._gap or (conn not in self._opened and key not in self._last)

    def closed(self, conn: int, d: Direction) -> bool:
        return (conn, d) in self._closed

    def has_frames(self, conn: int, d: Direction) -> bool:
        return (conn, d) in self._last

    def lost_client_bytes(self, record: Record, event: ConnEvent) -> bool:
        """A gap in the client's stream after its first frame: requests may be missing.

        A gap before the stream's first frame (a capture joining the connection mid-stream) lost
        only bytes sent before the capture started, which cannot hide a change after anything
        the capture shows.
        """
        return event.kind == "gap" and record.dir == Direction.C2S and (record.conn, Direction.C2S) in self._last


@dataclass(frozen=True)
class RuleContext:
    """What every rule may know besides the records: the profile and the rules file's data."""

    profile: Profile
    reply_timeout: float
    recording: str | None = None
    streams: StreamState = field(default_factory=StreamState)
    #: top-level sections of rules.yaml other than ``rules`` (parameter groups, tolerances)
    definitions: Mapping[str, Any] = field(default_factory=dict)


class Rule:
    """Base of every rule kind."""

    #: the kind's parameters and their defaults; a parameter not listed here is a config error
    PARAMS: ClassVar[Mapping[str, Any]] = {}
    #: the directions whose messages `on_message` is called for
    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S, Direction.S2C})
    #: the hooks whose outcome is a function of content alone (the engine's verdict memo): when
    #: the hook finds and fails nothing, what it counted and that it found nothing follow from
    #: the message's direction, command word and payload bytes (``on_message``), or from an
    #: `Answered` event's two messages and its ``doubtful`` flag (``on_pair``): not from times,
    #: sequence numbers, connections, the streams or what came before, and the call changes no
    #: state of the rule but its counts (a cache of its own outcomes aside).  The engine then
    #: calls the hook once per distinct content and repeats its counts for the rest.  Declared on
    #: each concrete kind, never on a base class (a subclass must not inherit the claim unawares).
    PURE: ClassVar[frozenset[Hook]] = frozenset()

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        given = dict(spec.params)
        named = given.pop("workflow", None)
        unknown = sorted(set(given) - set(self.PARAMS))
        if unknown:
            raise RuleConfigError(f"unknown parameter(s) {', '.join(unknown)} for kind {spec.kind}")
        facts: dict[str, Any] = {}
        if named is not None:  # the profile's workflow facts, those this kind knows (profile.yaml)
            try:
                facts = {k: v for k, v in workflow(ctx.profile, str(named)).items() if k in self.PARAMS}
            except ValueError as exc:
                raise RuleConfigError(f"workflow: {exc}") from None
        self.spec = spec
        self.ctx = ctx
        self.params: dict[str, Any] = {**self.PARAMS, **facts, **given}
        self.counts: dict[str, int] = {"checked": 0, "failed": 0, "not_checked": 0}

    # -- what the rule is (the certifier and the reports read these) --------------------------
    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def severity(self) -> Severity:
        return self.spec.severity

    @property
    def section(self) -> str:
        return self.spec.section

    @property
    def messages(self) -> tuple[int, ...]:
        return self.spec.messages

    @property
    def description(self) -> str:
        return self.spec.description

    @property
    def side(self) -> RuleSide:
        return self.spec.side

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.id} ({self.severity})>"

    # -- hooks: a kind overrides the ones it needs ---------------------------------------------
    def on_message(self, msg: Message) -> Iterable[Finding]:
        return ()

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        return ()

    def on_decode_error(self, record: Record, error: DecodeError) -> Iterable[Finding]:
        return ()

    def on_connection(self, record: Record, event: ConnEvent) -> Iterable[Finding]:
        return ()

    def on_finish(self, now: float) -> Iterable[Finding]:
        return ()

    def hooks(self) -> tuple[Hook, ...]:
        """The hooks this kind overrides (the engine calls only those)."""
        kind = type(self)
        found = _OVERRIDDEN.get(kind)
        if found is None:
            found = _OVERRIDDEN[kind] = tuple(h for h in HOOKS if getattr(kind, h) is not getattr(Rule, h))
        return found

    # -- outcome bookkeeping -------------------------------------------------------------------
    def passed(self, n: int = 1) -> None:
        self.counts["checked"] += n

    def not_checked(self, n: int = 1) -> None:
        self.counts["not_checked"] += n

    def fail(
        self,
        command: int | str | None,
        message: str,
        frames: Iterable[int] = (),
        *,
        direction: Direction | None = None,
        details: Iterable[str] = (),
    ) -> Finding:
        """A finding of this rule (counted as checked and failed).

        Its side is the rule's; a ``sender`` rule passes the ``direction`` of the bytes it judges.
        """
        if self.side == "sender":
            if direction is None:
                raise ValueError(f"rule {self.id} judges the sender's bytes: fail() needs their direction")
            side: Side = side_of(direction)
        else:
            side = self.side
        self.counts["checked"] += 1
        self.counts["failed"] += 1
        word = hexword(command) if isinstance(command, int) else command
        return Finding(
            self.id,
            self.severity,
            word,
            message,
            tuple(sorted(set(frames))),
            self.ctx.recording,
            side=side,
            details=tuple(details),
        )

    # -- helpers for parameters ----------------------------------------------------------------
    def command_param(self, name: str) -> int:
        return _command(self.params[name], f"parameter {name}")

    def commands_param(self, name: str) -> tuple[int, ...]:
        return tuple(_command(c, f"parameter {name}") for c in self.params[name] or ())

    def require_listed(self, commands: Iterable[int]) -> None:
        """The rule's ``messages`` must list every command its parameters make it watch."""
        if not self.messages:
            return
        missing = sorted(set(commands) - set(self.messages))
        if missing:
            raise RuleConfigError("messages must list " + ", ".join(hexword(c) for c in missing))


RuleT = TypeVar("RuleT", bound=type[Rule])
KINDS: dict[str, type[Rule]] = {}


def rule_kind(name: str) -> Callable[[RuleT], RuleT]:
    """Register a rule kind under ``name`` (the ``kind:`` of rules.yaml)."""

    def register(cls: RuleT) -> RuleT:
        if name in KINDS and KINDS[name] is not cls:
            raise ValueError(f"rule kind {name!r} registered twice")
        KINDS[name] = cls
        return cls

    return register


def _command(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise RuleConfigError(f"{what}: expected a command word, got {value!r}")
    if isinstance(value, str):
        try:
            return int(value, 16)
        except ValueError:
            raise RuleConfigError(f"{what}: expected a command word like 0x4802, got {value!r}") from None
    return value


# -- rules.yaml ------------------------------------------------------------------------------
_SEVERITIES = frozenset(get_args(Severity))
_RULE_SIDES = frozenset(get_args(RuleSide))
_RULE_KEYS = frozenset({"id", "kind", "severity", "side", "section", "messages", "description", "params"})


def rules_path(profile: Profile) -> Path:
    return profile.data_file("rules.yaml")


def load_rules_file(path: Path) -> tuple[list[RuleSpec], dict[str, Any]]:
    """The rule specs of a rules file and its other top-level sections; UsageError if malformed."""
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise UsageError(f"cannot read rules file {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("rules"), list):
        raise UsageError(f"rules file {path} is malformed: expected a mapping with a 'rules' list")
    specs = [parse_rule(entry, f"rules file {path}") for entry in data["rules"]]
    seen: set[str] = set()
    for spec in specs:
        if spec.id in seen:
            raise UsageError(f"rules file {path}: rule id {spec.id} appears twice")
        seen.add(spec.id)
    return specs, {k: v for k, v in data.items() if k != "rules"}


def parse_rule(entry: Any, where: str) -> RuleSpec:
    if not isinstance(entry, dict) or not isinstance(entry.get("id"), str):
        raise UsageError(f"{where}: every rule needs an id, got {entry!r}")
    rid = entry["id"]
    unknown = sorted(set(entry) - _RULE_KEYS)
    if unknown:
        raise UsageError(f"{where}: rule {rid}: unknown key(s) {', '.join(unknown)}")
    for key in ("kind", "severity", "section", "description"):
        if not isinstance(entry.get(key), str) or not entry[key].strip():
            raise UsageError(f"{where}: rule {rid}: '{key}' must be a non-empty string")
    if entry["severity"] not in _SEVERITIES:
        raise UsageError(f"{where}: rule {rid}: severity must be error or warning, got {entry['severity']!r}")
    if entry.get("side") not in _RULE_SIDES:  # required: whose fault a finding is, never guessed
        raise UsageError(
            f"{where}: rule {rid}: side must be controller, client or sender "
            f"(whose behaviour the rule judges), got {entry.get('side')!r}"
        )
    messages = entry.get("messages", [])
    if messages == "all":
        messages = []
    if not isinstance(messages, list):
        raise UsageError(f"{where}: rule {rid}: messages must be a list of command words or 'all'")
    params = entry.get("params") or {}
    if not isinstance(params, dict):
        raise UsageError(f"{where}: rule {rid}: params must be a mapping")
    try:
        words = tuple(_command(m, "messages") for m in messages)
    except RuleConfigError as exc:
        raise UsageError(f"{where}: rule {rid}: {exc}") from None
    return RuleSpec(
        rid,
        entry["kind"],
        cast(Severity, entry["severity"]),
        entry["section"].strip(),
        words,
        " ".join(entry["description"].split()),
        params,
        side=cast(RuleSide, entry["side"]),
    )


#: a kind's overridden hooks, found once (`Rule.hooks`: the engine asks for each message's handlers)
_OVERRIDDEN: dict[type[Rule], tuple[Hook, ...]] = {}


def instantiate(specs: Sequence[RuleSpec], ctx: RuleContext, where: str = "rules") -> list[Rule]:
    rules: list[Rule] = []
    for spec in specs:
        cls = KINDS.get(spec.kind)
        if cls is None:
            known = ", ".join(sorted(KINDS))
            raise UsageError(f"{where}: rule {spec.id}: unknown kind {spec.kind!r} (known: {known})")
        unknown = sorted(c for c in spec.messages if c not in ctx.profile)
        if unknown:
            raise UsageError(
                f"{where}: rule {spec.id}: command(s) {', '.join(hexword(c) for c in unknown)} "
                f"not in profile {ctx.profile.name}"
            )
        try:
            rules.append(cls(spec, ctx))
        except (RuleConfigError, KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"{where}: rule {spec.id} ({spec.kind}): {exc}") from None
    return rules
