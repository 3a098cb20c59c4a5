"""The rule engine: records in, findings out, for a recording as for a live session.

    engine = RuleEngine(profile)                 # rules: the profile's conformance/<p>/rules.yaml
    for record in records:                       # in time order, across connections
        findings += engine.feed(record)          # findings as soon as they are known
    findings += engine.finish()                  # end of session: pending timeouts etc.
    engine.coverage                              # commands seen/answered, rules checked/failed

Pure: no IO, no clock (time comes from ``record.t``).  The engine parses and validates each
frame once (`messages.MessageReader`), pairs requests and replies (`session.Session`) and
dispatches to each rule only the hooks it implements, for the messages it concerns.  A rule that
raises is reported as an ENGINE-RULE-CRASH finding and disabled; the run goes on.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Final

from ..errors import UsageError
from ..protocol.catalog import Profile, hexword
from ..trace.messages import Message, MessageReader
from ..trace.pairing import Answered, Corrupted, Late, PairEvent, Session, TimedOut, Unanswered, WrongReply
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError, Frame, PayloadError, header_command
from .findings import Coverage, Finding
from .kinds import framing, heartbeat, replies, schema, state, teaching, workflow  # noqa: F401  (register the kinds)
from .registry import (
    KINDS,
    Rule,
    RuleContext,
    RuleSpec,
    StreamState,
    instantiate,
    load_rules_file,
    rule_kind,
    rules_path,
    side_of,
)

__all__ = ["CRASH_RULE", "KINDS", "Rule", "RuleEngine", "RuleSpec", "rule_kind"]

#: the rule id of a finding that reports a crashed rule
CRASH_RULE: Final = "ENGINE-RULE-CRASH"

Handler = tuple[Rule, Callable[..., Iterable[Finding]]]
RulesArg = str | Path | Sequence[str] | Sequence[RuleSpec] | None


def _pair_key(event: PairEvent) -> tuple[int | None, int | None]:
    if isinstance(event, Answered | Late | WrongReply):
        return event.request.command, event.reply.command
    if isinstance(event, TimedOut | Unanswered | Corrupted):
        return event.request.command, None
    return None, event.reply.command


def _load(profile: Profile, rules: RulesArg) -> tuple[list[RuleSpec], dict[str, Any], str]:
    if rules is None or isinstance(rules, str | Path):
        path = rules_path(profile) if rules is None else Path(rules)
        if rules is None and not path.is_file():
            raise UsageError(f"profile {profile.name} has no rules file ({path})")
        specs, definitions = load_rules_file(path)
        return specs, definitions, str(path)
    default, definitions = load_rules_file(rules_path(profile))
    chosen = list(rules)
    if all(isinstance(r, RuleSpec) for r in chosen):
        return [r for r in chosen if isinstance(r, RuleSpec)], definitions, "rules"
    by_id = {s.id: s for s in default}
    unknown = [r for r in chosen if not isinstance(r, str) or r not in by_id]
    if unknown:
        raise UsageError(f"unknown rule id(s) {', '.join(map(str, unknown))} in profile {profile.name}")
    return [by_id[str(r)] for r in chosen], definitions, str(rules_path(profile))


class RuleEngine:
    """Feeds records to the profile's rules; see the module docstring."""

    def __init__(
        self,
        profile: Profile,
        *,
        recording: str | None = None,
        reply_timeout: float | None = None,
        rules: RulesArg = None,
    ) -> None:
        timeout = profile.reply_timeout if reply_timeout is None else float(reply_timeout)
        if not timeout > 0:
            raise UsageError(f"reply timeout must be a positive number of seconds, got {reply_timeout}")
        specs, definitions, where = _load(profile, rules)
        self.profile = profile
        self.recording = recording
        self.reply_timeout = timeout
        self.streams = StreamState()
        ctx = RuleContext(profile, timeout, recording, self.streams, definitions)
        self.rules: tuple[Rule, ...] = tuple(instantiate(specs, ctx, where))
        self.coverage = Coverage()
        for rule in self.rules:
            self.coverage.rules[rule.id] = rule.counts  # live: the rule counts, the coverage shows
        self._reader = MessageReader(profile)
        self._session = Session(timeout)
        self._now = float("-inf")
        self._finished = False
        self._disabled: set[str] = set()
        self._build()

    # -- dispatch tables -------------------------------------------------------------------------
    def _build(self) -> None:
        active = [r for r in self.rules if r.id not in self._disabled]
        self._active = active
        self._by_hook: dict[str, list[Handler]] = {
            hook: [(r, getattr(r, hook)) for r in active if hook in r.hooks()]
            for hook in ("on_decode_error", "on_connection", "on_finish")
        }
        self._msg_handlers: dict[tuple[Direction | None, int], list[Handler]] = {}
        self._pair_handlers: dict[tuple[int | None, int | None], list[Handler]] = {}
        self._sent: dict[int, dict[str, int]] = {}
        self._seen: dict[int, dict[str, int]] = {}

    def _message_handlers(self, d: Direction | None, command: int) -> list[Handler]:
        handlers = [
            (r, r.on_message)
            for r in self._active
            if "on_message" in r.hooks() and d in r.DIRECTIONS and (not r.messages or command in r.messages)
        ]
        self._msg_handlers[(d, command)] = handlers
        return handlers

    def _pairing_handlers(self, key: tuple[int | None, int | None]) -> list[Handler]:
        handlers = [
            (r, r.on_pair)
            for r in self._active
            if "on_pair" in r.hooks() and (not r.messages or key[0] in r.messages or key[1] in r.messages)
        ]
        self._pair_handlers[key] = handlers
        return handlers

    def _run(self, handlers: list[Handler], args: tuple[Any, ...], record: Record | None, out: list[Finding]) -> None:
        for rule, fn in handlers:
            try:
                found = fn(*args)
                if found:
                    out.extend(found)
            except Exception as exc:  # a rule's bug is a finding, never the end of the run
                out.append(self._crash(rule, exc, record))

    def _crash(self, rule: Rule, exc: Exception, record: Record | None) -> Finding:
        self._disabled.add(rule.id)
        self._build()
        self.coverage.count_rule(CRASH_RULE, failed=True)
        command = None if record is None else record.command
        where = "at the end of the session" if record is None else f"on record {record.seq}"
        # the side the crashed rule judges: that side's verdict cannot be trusted without it
        side = side_of(None if record is None else record.dir) if rule.side == "sender" else rule.side
        return Finding(
            CRASH_RULE,
            "error",
            None if command is None else hexword(command),
            f"rule {rule.id} ({rule.spec.kind}) crashed {where}: {type(exc).__name__}: {exc}; "
            "the rule is disabled for the rest of the session",
            () if record is None else (record.seq,),
            self.recording,
            side=side,
        )

    # -- feeding ---------------------------------------------------------------------------------
    def feed(self, record: Record) -> list[Finding]:
        """One record (frame, decode error or connection event); the findings it settles."""
        out: list[Finding] = []
        if record.t > self._now:
            self._now = record.t
            for expired in self._session.advance(record.t):
                self._pair(expired, record, out)
        item = record.item
        if isinstance(item, Frame | PayloadError):
            self._message(self._reader.read(record, item), out)
        elif isinstance(item, DecodeError):
            self._run(self._by_hook["on_decode_error"], (record, item), record, out)
            if record.dir == Direction.S2C and item.kind == "crc":
                command = header_command(item)
                broken = None if command is None else self._session.corrupted(record, item, command)
                if broken is not None:
                    self._pair(broken, record, out)
        elif isinstance(item, ConnEvent):
            self.streams.update(record)
            for event in self._session.connection(record, item):
                self._pair(event, record, out)
            self._run(self._by_hook["on_connection"], (record, item), record, out)
        return out

    def _message(self, msg: Message, out: list[Finding]) -> None:
        record = msg.record
        d = record.dir
        command = msg.command
        if d is not None:
            self.streams.framed(record.conn, d, record.t)
        if msg.error is not None:
            self._run(self._by_hook["on_decode_error"], (record, msg.error), record, out)
        handlers = self._msg_handlers.get((d, command))
        if handlers is None:
            handlers = self._message_handlers(d, command)
        if handlers:
            self._run(handlers, (msg,), record, out)
        if d == Direction.C2S:
            counts = self._sent.get(command)
            spec = msg.spec
            if counts is None:
                counts = self._sent[command] = self.coverage.commands.setdefault(hexword(command), {})
                counts.setdefault("sent", 0)
                if spec is not None and spec.answered:
                    counts.setdefault("answered", 0)
            counts["sent"] += 1
            if spec is not None and spec.kind == "request":  # a payload that is not JSON may be answered too
                expects = spec.replies_for(msg.payload)
                if expects:
                    self._session.sent(msg, expects)
        else:
            counts = self._seen.get(command)
            if counts is None:
                counts = self._seen[command] = self.coverage.commands.setdefault(hexword(command), {})
                counts.setdefault("seen", 0)
            counts["seen"] += 1
            for answer in self._session.received(msg):
                self._pair(answer, record, out)

    def _pair(self, event: PairEvent, record: Record | None, out: list[Finding]) -> None:
        if isinstance(event, Answered):
            counts = self._sent.get(event.request.command)
            if counts is not None:
                counts["answered"] = counts.get("answered", 0) + 1
        key = _pair_key(event)
        handlers = self._pair_handlers.get(key)
        if handlers is None:
            handlers = self._pairing_handlers(key)
        if handlers:
            self._run(handlers, (event,), record, out)

    def finish(self, now: float | None = None) -> list[Finding]:
        """End of the session (at ``now``, default the last record's time): settle what is pending."""
        if self._finished:
            return []
        self._finished = True
        end = self._now if now is None else max(now, self._now)
        if end == float("-inf"):
            end = 0.0
        out: list[Finding] = []
        for event in self._session.finish(now):
            self._pair(event, None, out)
        self._run(self._by_hook["on_finish"], (end,), None, out)
        return out

    def run(self, records: Iterable[Record], now: float | None = None) -> list[Finding]:
        """Feed every record, then finish: all findings of a whole recording."""
        out: list[Finding] = []
        for record in records:
            out.extend(self.feed(record))
        out.extend(self.finish(now))
        return out
