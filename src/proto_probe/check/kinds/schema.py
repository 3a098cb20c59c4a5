"""Schema rules: every request and every reply against its JSON Schema, undocumented reply
fields, requests deviating from their documented shape, and command words the client should
not send.

A request that breaks its schema is the client's fault and its finding says so ("client
sent ..."): checking a capture of an HMI is as useful as checking a controller.  What a request
must get right is its accepted form (types, ranges, enums, identity fields: validation.py);
leaving documented fields out or adding undocumented ones only deviates from the documented
shape, which the spec does not forbid: warnings of their own rules.  Payloads that are
not JSON at all are FRAME-JSON's, never reported twice.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any, ClassVar

from fastjsonschema import JsonSchemaException

from ...protocol.catalog import MessageSpec
from ...protocol.validation import closed, compile_fast
from ...trace.messages import Message, shorten
from ...trace.pairing import Answered, Late, PairEvent, Unsolicited, WrongReply
from ...trace.records import Direction
from ...wire.frame import Frame
from ..findings import Finding
from ..registry import Hook, Rule, RuleConfigError, RuleContext, RuleSpec, rule_kind

#: how many schema issues a finding's message lists before "and N more" (its details hold them all)
ISSUE_LIMIT = 5
#: payloads remembered as free of undocumented fields (the set is emptied when full)
CLEAN_LIMIT = 4096


def list_issues(msg: Message) -> str:
    """The first issues, each shortened, for a readable message (`issue_details` has them all)."""
    issues = [str(shorten(i)) for i in msg.issues]
    text = "; ".join(issues[:ISSUE_LIMIT])
    if len(issues) > ISSUE_LIMIT:
        text += f"; and {len(issues) - ISSUE_LIMIT} more"
    return text


def issue_details(msg: Message) -> tuple[str, ...]:
    """Every schema issue of a message, in full (a finding's ``details``)."""
    return tuple(str(i) for i in msg.issues)


@rule_kind("request-schema")
class RequestSchema(Rule):
    """Every request the client sent matches its command's schema."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message"})

    def on_message(self, msg: Message) -> Iterable[Finding]:
        spec = msg.spec
        if spec is None or spec.kind != "request" or msg.error is not None:
            return ()
        if not msg.issues:
            self.passed()
            return ()
        return [
            self.fail(
                msg.command,
                f"client sent {msg.hex} {spec.name} breaking its schema ({spec.schema_file}): {list_issues(msg)}",
                (msg.seq,),
                details=issue_details(msg),
            )
        ]


def judged_reply(event: PairEvent) -> Message | None:
    """The controller frame a reply-content rule judges in a pairing event.

    A wrong reply (0x4805 answered by 0x4803) is PAIR-REPLY's finding; judging its content
    against the schema of a command that should not be there would only repeat it.
    """
    if isinstance(event, Answered | Late):
        return event.reply
    if isinstance(event, Unsolicited) and event.reply.spec is not None and event.reply.spec.kind == "reply":
        return event.reply
    return None


class _ReplyContent(Rule):
    """A check of what the controller sent: replies through the pairing, pushes as they come."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.S2C})

    def on_message(self, msg: Message) -> Iterable[Finding]:
        spec = msg.spec
        if spec is None or spec.kind != "push" or msg.error is not None:
            return ()
        return self.judge(msg, spec)

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        if isinstance(event, WrongReply):
            self.not_checked()
            return ()
        reply = judged_reply(event)
        if reply is None or reply.spec is None or reply.error is not None:
            return ()
        return self.judge(reply, reply.spec)

    def judge(self, msg: Message, spec: MessageSpec) -> Iterable[Finding]:
        raise NotImplementedError


@rule_kind("reply-schema")
class ReplySchema(_ReplyContent):
    """Every reply and push the controller sent matches its command's schema."""

    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message", "on_pair"})  # `judge` sees the message alone

    def judge(self, msg: Message, spec: MessageSpec) -> Iterable[Finding]:
        if not msg.issues:
            self.passed()
            return ()
        return [
            self.fail(
                msg.command,
                f"controller sent {msg.hex} {spec.name} breaking its schema ({spec.schema_file}): {list_issues(msg)}",
                (msg.seq,),
                details=issue_details(msg),
            )
        ]


def undocumented(value: Any, schema: Mapping[str, Any], path: str = "") -> list[str]:
    """Paths of object members the schema does not name (descending into documented ones)."""
    out: list[str] = []
    if isinstance(value, dict) and schema.get("type") in ("object", None) and "properties" in schema:
        props = schema["properties"]
        for name, sub in value.items():
            where = f"{path}.{name}" if path else name
            if name not in props:
                out.append(where)
            else:
                out.extend(undocumented(sub, props[name], where))
    elif isinstance(value, list):
        prefix = schema.get("prefixItems", [])
        rest = schema.get("items")
        for i, item in enumerate(value):
            sub = prefix[i] if i < len(prefix) else rest
            if isinstance(sub, Mapping):
                out.extend(undocumented(item, sub, f"{path}[{i}]"))
    return out


@rule_kind("extra-fields")
class ExtraFields(_ReplyContent):
    """Replies carrying fields their schema does not document (schemas of replies are open).

    One finding per command word and set of undocumented fields (a firmware that adds a field
    adds it to every reply); every such reply counts as failed in the coverage.
    """

    PARAMS: ClassVar[Mapping[str, Any]] = {"once": True}
    #: `judge` sees the message alone; its memo of clean payloads is a cache of its own outcomes, and
    #: what it reported changes only when it fails
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message", "on_pair"})

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self._closed: dict[int, Callable[[Any], Any] | None] = {}
        #: (command, payload bytes) of replies valid against the closed schema (a polled reply repeats)
        self._clean: set[tuple[int, bytes]] = set()
        self._reported: set[tuple[int, tuple[str, ...]]] = set()

    def judge(self, msg: Message, spec: MessageSpec) -> Iterable[Finding]:
        if msg.issues:
            return ()  # REPLY-SCHEMA's
        command = msg.command
        item = msg.record.item
        key = (command, item.payload) if isinstance(item, Frame) else None
        if key is not None and key in self._clean:
            self.passed()  # the same bytes were valid against the closed schema before
            return ()
        if command in self._closed:
            fast = self._closed[command]
        else:
            fast = self._closed[command] = compile_fast(closed(spec.schema))
        if fast is not None:
            try:
                fast(msg.payload)
                self.passed()  # valid against the closed schema: nothing undocumented
                if key is not None:
                    if len(self._clean) >= CLEAN_LIMIT:
                        self._clean.clear()
                    self._clean.add(key)
                return ()
            except JsonSchemaException:
                pass
        extra = tuple(undocumented(msg.payload, spec.schema))
        if not extra:
            self.passed()
            return ()
        return self._report(msg, spec, extra)

    def _report(self, msg: Message, spec: MessageSpec, extra: tuple[str, ...]) -> Iterable[Finding]:
        finding = self.fail(
            msg.command,
            f"controller sent {msg.hex} {spec.name} with undocumented field(s) "
            f"{', '.join(extra)}; expected only the fields of {spec.schema_file}",
            (msg.seq,),
        )
        if self.params["once"]:
            mark = (msg.command, extra)
            if mark in self._reported:
                return ()
            self._reported.add(mark)
        return [finding]


@rule_kind("request-deviation")
class RequestDeviation(Rule):
    """Requests carrying every documented field (``kind: missing``) or only documented fields
    (``kind: undocumented``); judged only on requests that match their accepted form.

    One finding per command word and set of fields (a client that leaves a field out leaves it
    out of every save); every such request counts as failed in the coverage.
    """

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PARAMS: ClassVar[Mapping[str, Any]] = {"kind": "missing", "once": True}
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message"})  # what it reported: only when it fails

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        if self.params["kind"] not in ("missing", "undocumented"):
            raise RuleConfigError(f"kind must be missing or undocumented, got {self.params['kind']!r}")
        self._reported: set[tuple[int, tuple[str, ...]]] = set()

    def on_message(self, msg: Message) -> Iterable[Finding]:
        spec = msg.spec
        if spec is None or spec.kind != "request" or msg.error is not None or msg.issues:
            return ()  # REQUEST-SCHEMA's, FRAME-JSON's or REQUEST-UNKNOWN's
        fields = tuple(d.path for d in msg.deviations if d.kind == self.params["kind"])
        if not fields:
            self.passed()
            return ()
        if self.params["kind"] == "missing":
            text = (
                f"client sent {msg.hex} {spec.name} without documented field(s) {', '.join(fields)} "
                f"(a partial set); expected every field of {spec.schema_file}"
            )
        else:
            text = (
                f"client sent {msg.hex} {spec.name} with undocumented field(s) {', '.join(fields)}; "
                f"expected only the fields of {spec.schema_file}"
            )
        finding = self.fail(msg.command, text, (msg.seq,))
        if self.params["once"]:
            mark = (msg.command, fields)
            if mark in self._reported:
                return ()
            self._reported.add(mark)
        return [finding]


@rule_kind("unknown-request")
class UnknownRequest(Rule):
    """The client sends only the profile's requests (not replies, not unknown command words)."""

    DIRECTIONS: ClassVar[frozenset[Direction]] = frozenset({Direction.C2S})
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_message"})

    def on_message(self, msg: Message) -> Iterable[Finding]:
        spec = msg.spec
        if spec is not None and spec.kind == "request":
            self.passed()
            return ()
        what = "a command word not in the profile" if spec is None else f"{spec.name}, a {spec.kind} of the profile"
        return [
            self.fail(
                msg.command,
                f"client sent {msg.hex}, {what} {self.ctx.profile.name}; expected one of the profile's requests",
                (msg.seq,),
            )
        ]
