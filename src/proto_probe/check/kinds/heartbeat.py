"""Heartbeat: every 0x7266 is answered by 0x7267 carrying the same time.

The heartbeat owns its request entirely: PAIR-REPLY and PAIR-ECHO exclude it (rules.yaml), so a
controller that ignores heartbeats is reported once, by this rule.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, ClassVar

from ...trace.pairing import Answered, Late, PairEvent, Unsolicited
from ..findings import Finding
from ..registry import Hook, Rule, RuleContext, RuleSpec, rule_kind
from .replies import evidence, judge_reply


@rule_kind("heartbeat-echo")
class HeartbeatEcho(Rule):
    PARAMS: ClassVar[Mapping[str, Any]] = {"request": 0x7266, "reply": 0x7267, "field": "time"}
    PURE: ClassVar[frozenset[Hook]] = frozenset({"on_pair"})

    def __init__(self, spec: RuleSpec, ctx: RuleContext) -> None:
        super().__init__(spec, ctx)
        self.request = self.command_param("request")
        self.reply = self.command_param("reply")
        self.field = str(self.params["field"])
        self.require_listed((self.request, self.reply))

    def on_pair(self, event: PairEvent) -> Iterable[Finding]:
        if isinstance(event, Late | Unsolicited) or event.request.command != self.request:
            return ()
        if isinstance(event, Answered) and event.reply.command == self.reply:
            sent, got = event.request.get(self.field), event.reply.get(self.field)
            if sent is None:
                self.not_checked()  # the client's heartbeat carried no time: REQUEST-SCHEMA's
                return ()
            if got == sent and not isinstance(got, bool):
                self.passed()
                return ()
            return [
                self.fail(
                    self.request,
                    f"{event.reply.hex} carries {self.field} {got!r}, expected the heartbeat's {sent!r} echoed",
                    evidence(event),
                )
            ]
        verdict, message = judge_reply(event, self.ctx.reply_timeout)
        if verdict is None:
            self.not_checked()
            return ()
        if verdict:
            self.passed()
            return ()
        return [self.fail(self.request, f"heartbeat not answered: {message}", evidence(event))]
