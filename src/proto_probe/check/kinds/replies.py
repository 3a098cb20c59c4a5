"""Pairing rules: every answered request gets exactly its reply in time, replies echo the
request's identity, and the controller sends nothing unasked.

The pairing itself is `session.Session`'s; these rules judge its events.  A request whose reply
cannot be judged (the capture ended within the timeout, the client closed first, the request
broke its schema so that no reply is owed) is "not checked", never failed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

from ...protocol.catalog import hexword
from ...protocol.numeric import as_int
from ...trace.pairing import Answered, Corrupted, Late, PairEvent, TimedOut, Unanswered, Unsolicited, WrongReply
from ..findings import Finding
from ..registry import Hook, Rule, RuleContext, RuleSpec, _command, rule_kind


def expected_words(expected: tuple[int, ...]) -> str:
    return " or ".join(hexword(c) for c in expected) or "no reply"


def judge_reply(event: PairEvent, timeout: float) -> tuple[bool | None, str]:
    """The verdict on whether a request got its reply: True ok, False failed, None not checked."""
    if isinstance(event, Answered):
        return True, ""
    if isinstance(event, TimedOut):
        if event.optional:
            return None, ""
        return False, (
            f"no {expected_words(event.expected)} reply to {event.request.hex} within {timeout:g} s "
            f"(waited {event.waited:.3f} s)"
        )
    if isinstance(event, WrongReply):
        if event.optional:
            return None, ""
        return False, (f"{event.request.hex} answered by {event.reply.hex}, expected {expected_words(event.expected)}")
    if isinstance(event, Corrupted):
        return False, (
            f"the {expected_words(event.expected)} reply to {event.request.hex} arrived corrupted "
            f"({event.error.message})"
        )
    if isinstance(event, Unanswered):
        if event.reason == "closed" and not event.optional:
            return False, (
                f"controller closed the connection {event.waited:.3f} s after {event.request.hex} "
                f"without its {expected_words(event.expected)} reply"
            )
        return None, ""
    return None, ""


def evidence(event: PairEvent) -> tuple[int, ...]:
    if isinstance(event, Answered | Late | WrongReply):
        return event.request.seq, event.reply.seq
    if isinstance(event, Corrupted):
        return event.request.seq, event.record.seq
    if isinstance(event, TimedOut | Unanswered):
        return (event.request.seq,)
    return (event.reply.seq,)


class _PairRule(Rule):
    PARAMS: ClassVar[Mapping[str, Any]] = {"exclude": []}

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.exclude = frozenset(self.commands_param("exclude"))


@rule_kind("reply-pairing")
class ReplyPairing(_PairRule):
    """Every request the profile says is answered gets exactly its paired reply in time."""

    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_pair"})  # an answer is a pass, whatever it says

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        if isinstance(event, Late | Unsolicited) or event.request.command in self.exclude:
            return ()
        verdict, message = judge_reply(event, self.ctx.reply_timeout)
        if verdict is None:
            self.not_checked()
        elif verdict:
            self.passed()
        else:
            return [self.fail(event.request.command, message, evidence(event))]
        return ()


@rule_kind("echo")
class Echo(_PairRule):
    """Replies carry the request's identity fields back, where the reply has them."""

    PARAMS: ClassVar[Mapping[str, Any]] = {"exclude": [], "fields": ["robot", "conveyorID"], "also": {}}
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_pair"})  # the request's and the reply's payloads

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        base = tuple(self.params["fields"])
        self.fields: dict[int, tuple[str, ...]] = {}
        for word, extra in dict(self.params["also"]).items():
            self.fields[_command(word, "also")] = base + tuple(extra)
        self.base = base

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        if not isinstance(event, Answered) or event.request.command in self.exclude:
            return ()
        request, reply = event.request, event.reply
        if not request.valid or not isinstance(reply.payload, dict):
            self.not_checked()
            return ()
        wrong = []
        compared = 0
        for name in self.fields.get(request.command, self.base):
            sent, got = as_int(request.get(name)), as_int(reply.get(name))
            if sent is None or got is None:
                continue  # a field the reply does not carry (or a type error: REPLY-SCHEMA's)
            compared += 1
            if sent != got:
                wrong.append(f"{name} {got} (the request's is {sent})")
        if not compared:
            return ()
        if not wrong:
            self.passed()
            return ()
        return [
            self.fail(
                reply.command,
                f"{reply.hex} answering {request.hex} carries {', '.join(wrong)}; expected the request's values echoed",
                evidence(event),
            )
        ]


@rule_kind("unsolicited")
class UnsolicitedFrames(Rule):
    """The controller sends replies only to pending requests (pushes excepted)."""

    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_pair"})

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        if isinstance(event, Answered):
            self.passed()
            return ()
        if not isinstance(event, Unsolicited):
            return ()
        if event.after_gap:
            self.not_checked()
            return ()
        reply = event.reply
        spec = reply.spec
        if spec is None:
            what = "a command word not in the profile"
        elif spec.kind == "request":
            what = f"{spec.name}, a client request"
        else:
            what = f"{spec.name} while no request it answers was pending"
        return [self.fail(reply.command, f"controller sent {reply.hex} unsolicited: {what}", evidence(event))]
