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

Payloads repeat (a polling HMI sends the same inquiry, an idle belt gives the same answer), and
most rules judge a message by its content alone (`Rule.PURE`): the engine calls such a rule's hook
once per distinct content, and when it found and failed nothing, counts the same for every repeat
without calling it again (`_Outcome`; the counts are added when the coverage is read).  Rules
that follow the session's state are called for every message.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, Final

from ..errors import UsageError
from ..native import engine_lane, fill
from ..protocol.catalog import Profile, hexword
from ..trace.messages import Message, MessageReader
from ..trace.pairing import Answered, Corrupted, Late, PairEvent, Pending, Session, TimedOut, Unanswered, WrongReply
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
_C2S: Final = Direction.C2S  #: (an enum member read through its class costs ~0.1 us a time)
_S2C: Final = Direction.S2C
#: the distinct contents whose outcomes the engine remembers (emptied when full, counts kept)
OUTCOME_LIMIT: Final = 65536
#: records handed to `RuleEngine.feed_many` at a time by `RuleEngine.run`
BATCH: Final = 2048


class _Plan:
    """The handlers of one hook for one kind of message: all of them in the rules' order, those
    that are not pure (called every time), and the pure rules (called once per content)."""

    __slots__ = ("every", "handlers", "pure", "pure_counts")

    def __init__(self, handlers: list[Handler], hook: str) -> None:
        self.handlers = handlers
        self.every = [(rule, fn) for rule, fn in handlers if hook not in rule.PURE]
        self.pure = tuple(rule for rule, _ in handlers if hook in rule.PURE)
        self.pure_counts = tuple(rule.counts for rule in self.pure)  #: each pure rule's counts (its own dict)


class _Outcome:
    """What the pure rules counted for one content, and how many repeats since the counts were
    last added (`RuleEngine._settle`)."""

    __slots__ = ("counts", "repeats")

    def __init__(self, counts: tuple[tuple[dict[str, int], int, int], ...]) -> None:
        self.counts = counts  #: (a rule's counts, checked, not_checked) for each pure rule
        self.repeats = 0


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
        self._coverage = Coverage()
        for rule in self.rules:
            # the rule counts, the coverage shows; the repeats of remembered outcomes are added when
            # `coverage` is read (hold the property, not the object, for counts up to date)
            self._coverage.rules[rule.id] = rule.counts
        self._outcomes: dict[tuple[Any, ...], _Outcome] = {}
        # the native fill, when built: the same messages and events, made faster
        self._reader = MessageReader(profile, fill=fill)
        self._session = Session(timeout, fill=fill)
        #: the native lane for the records `feed_many` can do without calling a rule (None: every
        #: record through `feed`)
        self._lane = engine_lane if fill is not None else None
        self._now = float("-inf")
        self._finished = False
        self._disabled: set[str] = set()
        self._build()

    @property
    def coverage(self) -> Coverage:
        """Commands seen and answered, rules checked and failed (the repeats' counts added)."""
        self._settle()
        return self._coverage

    def _settle(self) -> None:
        """Add the counts of the repeats of remembered outcomes to their rules'."""
        for outcome in self._outcomes.values():
            n = outcome.repeats
            if n:
                outcome.repeats = 0
                for counts, checked, not_checked in outcome.counts:
                    counts["checked"] += checked * n
                    counts["not_checked"] += not_checked * n

    def _forget(self) -> None:
        self._settle()
        self._outcomes = {}

    # -- dispatch tables -------------------------------------------------------------------------
    def _build(self) -> None:
        self._forget()  # the outcomes were those of the rules active until now
        active = [r for r in self.rules if r.id not in self._disabled]
        self._active = active
        self._by_hook: dict[str, list[Handler]] = {
            hook: [(r, getattr(r, hook)) for r in active if hook in r.hooks()]
            for hook in ("on_decode_error", "on_connection", "on_finish")
        }
        self._msg_handlers: dict[tuple[Direction | None, int], _Plan] = {}
        self._pair_handlers: dict[tuple[int | None, int | None], _Plan] = {}
        self._sent: dict[int, dict[str, int]] = {}
        self._seen: dict[int, dict[str, int]] = {}

    def _message_handlers(self, d: Direction | None, command: int) -> _Plan:
        handlers = [
            (r, r.on_message)
            for r in self._active
            if "on_message" in r.hooks() and d in r.DIRECTIONS and (not r.messages or command in r.messages)
        ]
        plan = self._msg_handlers[(d, command)] = _Plan(handlers, "on_message")
        return plan

    def _pairing_handlers(self, key: tuple[int | None, int | None]) -> _Plan:
        handlers = [
            (r, r.on_pair)
            for r in self._active
            if "on_pair" in r.hooks() and (not r.messages or key[0] in r.messages or key[1] in r.messages)
        ]
        plan = self._pair_handlers[key] = _Plan(handlers, "on_pair")
        return plan

    def _judge(
        self, plan: _Plan, key: tuple[Any, ...] | None, args: tuple[Any, ...], record: Record | None, out: list[Finding]
    ) -> None:
        """Run a plan's handlers; with a content ``key``, its pure rules only on a content not judged
        before (`_learn`), a repeat counting what they counted then."""
        if key is None or not plan.pure:
            self._run(plan.handlers, args, record, out)
            return
        outcome = self._outcomes.get(key)
        if outcome is None:
            self._learn(plan, key, args, record, out)
            return
        outcome.repeats += 1  # a repeat (most messages of a polling session)
        if plan.every:
            self._run(plan.every, args, record, out)

    def _learn(
        self, plan: _Plan, key: tuple[Any, ...], args: tuple[Any, ...], record: Record | None, out: list[Finding]
    ) -> None:
        """Run a plan's handlers on a content not remembered (``key``): when they found nothing and
        its pure rules failed nothing, remember what the pure rules counted.  (A content that gave
        any finding is judged every time: each finding keeps its own frames.)"""
        outcomes = self._outcomes
        before = [(c["checked"], c["not_checked"], c["failed"]) for c in plan.pure_counts]
        start = len(out)
        self._run(plan.handlers, args, record, out)
        if len(out) > start or outcomes is not self._outcomes:  # a finding, or a rule crashed meanwhile
            return
        counted = []
        for counts, (checked, not_checked, failed) in zip(plan.pure_counts, before, strict=True):
            if counts["failed"] != failed:
                return  # failed without a finding (reported once already): called every time
            counted.append((counts, counts["checked"] - checked, counts["not_checked"] - not_checked))
        if len(outcomes) >= OUTCOME_LIMIT:
            self._forget()
        self._outcomes[key] = _Outcome(tuple(counted))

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
        self._coverage.count_rule(CRASH_RULE, failed=True)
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
        t = record.t
        if t > self._now:
            self._now = t
            expired = self._session.advance(t)
            if expired:
                for event in expired:
                    self._pair(event, record, out)
        item = record.item
        if type(item) is Frame or isinstance(item, PayloadError):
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

    def feed_many(self, records: list[Record]) -> list[Finding]:
        """`feed` for each record of the list, in order: the findings they settle.

        With the native module the records whose contents the engine judged before and which settle
        nothing new (a polling session's repeats: no rule to call, no timeout due, a request waiting
        alone for its reply) are done by its lane (`native.engine_lane`: the same counts, the same
        pairing), the others here, one by one."""
        out: list[Finding] = []
        lane = self._lane
        i, n = 0, len(records)
        while i < n:
            if lane is not None:
                now = [self._now]
                i = lane(records, i, self._lane_view(now))
                if now[0] > self._now:
                    self._now = now[0]
                    self._session.moved(now[0])  # (the lane did each time's deadlines, as `feed` does)
                if i >= n:
                    break
            found = self.feed(records[i])
            if found:
                out.extend(found)
            i += 1
        return out

    def _lane_view(self, now: list[float]) -> tuple[Any, ...]:
        """What the lane reads and changes (`native.engine_lane` says what it does with each): the
        engine's time, its plans, outcomes and counts, the reader's contents, the streams' frame times
        and the pairing's connections and deadlines; the classes of what it reads and makes."""
        conns, deadlines, timeout = self._session.lane_state()
        last, gaps = self.streams.frame_times()
        return (
            now,
            self._reader.contents,
            self._msg_handlers,
            self._pair_handlers,
            self._outcomes,
            self._sent,
            self._seen,
            last,
            gaps,
            conns,
            deadlines,
            timeout,
            _C2S,
            _S2C,
            Record,
            Frame,
            Message,
            Pending,
        )

    def _message(self, msg: Message, out: list[Finding]) -> None:
        record = msg.record
        d = record.dir
        command = msg.command
        if d is not None:
            self.streams.framed(record.conn, d, record.t)
        if msg.error is not None:
            self._run(self._by_hook["on_decode_error"], (record, msg.error), record, out)
        plan = self._msg_handlers.get((d, command))
        if plan is None:
            plan = self._message_handlers(d, command)
        if plan.handlers:
            item = record.item
            key = (d, command, item.payload) if msg.error is None and type(item) is Frame else None
            self._judge(plan, key, (msg,), record, out)
        if d is _C2S:
            counts = self._sent.get(command)
            spec = msg.spec
            if counts is None:
                counts = self._sent[command] = self._coverage.commands.setdefault(hexword(command), {})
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
                counts = self._seen[command] = self._coverage.commands.setdefault(hexword(command), {})
                counts.setdefault("seen", 0)
            counts["seen"] += 1
            for answer in self._session.received(msg):
                self._pair(answer, record, out)

    def _pair(self, event: PairEvent, record: Record | None, out: list[Finding]) -> None:
        content: tuple[Any, ...] | None = None
        if isinstance(event, Answered):
            request, reply = event.request, event.reply
            counts = self._sent.get(request.command)
            if counts is not None:
                counts["answered"] = counts.get("answered", 0) + 1
            key: tuple[int | None, int | None] = (request.command, reply.command)  # `_pair_key`'s, at once
            sent, got = request.record.item, reply.record.item
            if type(sent) is Frame and type(got) is Frame and request.error is None and reply.error is None:
                content = (sent.command, sent.payload, got.command, got.payload, event.doubtful)
        else:
            key = _pair_key(event)
        plan = self._pair_handlers.get(key)
        if plan is None:
            plan = self._pairing_handlers(key)
        if plan.handlers:
            self._judge(plan, content, (event,), record, out)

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
        self._settle()
        return out

    def run(self, records: Iterable[Record], now: float | None = None) -> list[Finding]:
        """Feed every record, then finish: all findings of a whole recording."""
        out: list[Finding] = []
        for batch in batches(records):
            out.extend(self.feed_many(batch))
        out.extend(self.finish(now))
        return out


def batches(records: Iterable[Record], size: int | None = None) -> Iterator[list[Record]]:
    """The records in lists of ``size`` (default `BATCH`), the last one shorter, none empty: what
    `RuleEngine.feed_many` takes."""
    size = BATCH if size is None else size
    batch: list[Record] = []
    for record in records:
        batch.append(record)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch
