"""Sends what every phase asks for and turns what goes wrong into findings.

One `Driver` per run: it owns the client's connection (reconnecting after the controller closed
it), keeps the safety gate in front of every frame, feeds each exchange to the model, checks a
scenario step's expectation, counts timeouts (a command that keeps timing out is quarantined so
that one dead command does not cost two seconds a request for the rest of the run), and logs
what it sent per unit of work for reproduction files.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..check.findings import Coverage, Finding, Severity
from ..errors import UsageError
from ..protocol.catalog import Profile, hexword
from ..protocol.numeric import differences, same, summarize
from ..trace.marks import Deliberate
from ..trace.records import ConnEvent, Record
from ..wire.frame import DecodeError, Frame, header_command, parse_payload, payload_bytes
from .budget import per_unit
from .client import Answer, Client, NotConnected, TargetUnreachable
from .expected import ControllerModel, Exchange
from .gate import Gate
from .plan import Expect, Ids, Plan, Request, build_request
from .results import FindingLog

MAX_FAILURES = 2  #: requests of one command left unanswered (or answered broken) before it is quarantined


RECONNECT_DELAYS = (0.2, 0.5, 1.0)  #: waits between the attempts to open a new connection


class TargetLost(UsageError):
    """The connection ended and the controller refuses a new one: the run cannot go on.

    A usage error (an unreachable target, exit 2) that `Certification.run` catches: the run ends
    with the report of what it has.  No example failed: exploration does not let it reach
    Hypothesis, which would take it for a failure and shrink it (`Explorer`).
    """


@dataclass(frozen=True, slots=True)
class Sent:
    """One entry of a reproduction: a request, raw bytes, or an idle period."""

    command: int | None = None
    payload: Any = None
    raw: bytes | None = None
    idle: float | None = None
    label: str = ""
    invalid: bool = False  #: a request breaking its schema on purpose (not applied to the model)
    expect: Expect | None = None

    def to_json(self) -> dict[str, Any]:
        if self.idle is not None:
            return {"idle": self.idle}
        if self.raw is not None:
            return {"raw": self.raw.hex(), "label": self.label}
        doc: dict[str, Any] = {"command": hexword(self.command or 0), "payload": self.payload}
        if self.invalid:
            doc["invalid"] = True
        if self.expect is not None:
            e = self.expect
            doc["expect"] = {
                k: v
                for k, v in (
                    ("reply", None if e.reply is None else hexword(e.reply)),
                    ("payload", e.payload),
                    ("severity", e.severity),
                )
                if v is not None
            }
        return doc

    @classmethod
    def from_json(cls, doc: Any) -> Sent:
        if not isinstance(doc, dict):
            raise ValueError(f"a step must be an object, got {doc!r}")
        if "idle" in doc:
            return cls(idle=float(doc["idle"]))
        if "raw" in doc:
            return cls(raw=bytes.fromhex(doc["raw"]), label=str(doc.get("label", "")))
        expect = None
        if isinstance(doc.get("expect"), dict):
            e = doc["expect"]
            expect = Expect(
                None if e.get("reply") is None else int(str(e["reply"]), 16), e.get("payload"), e.get("severity")
            )
        return cls(
            int(str(doc["command"]), 16), doc.get("payload"), invalid=bool(doc.get("invalid", False)), expect=expect
        )


@dataclass(frozen=True, slots=True)
class Blame:
    """Report the model's mismatches of a step under another rule (the robustness phase's)."""

    rule: str
    command: int | None
    what: str


@dataclass(frozen=True, slots=True)
class StepResult:
    answer: Answer | None
    findings: list[Finding] = field(default_factory=list)
    skipped: str | None = None

    @property
    def answered(self) -> bool:
        return self.answer is not None and self.answer.outcome == "answered"


class Driver:
    def __init__(
        self,
        plan: Plan,
        ids: Ids,
        gate: Gate,
        client: Client,
        model: ControllerModel,
        log: FindingLog,
        *,
        recording: str | None = None,
        progress: Callable[[str], None] = lambda message: None,
        on_mark: Callable[[Deliberate], None] = lambda mark: None,
    ) -> None:
        self.plan = plan
        self.profile: Profile = plan.profile
        self.ids = ids
        self.gate = gate
        self.client = client
        self.model = model
        self.log = log
        self.recording = recording
        self.progress = progress
        self.coverage = Coverage()
        self.quarantined: dict[int, str] = {}
        self.timeouts: Counter[int] = Counter()
        self.sent: list[Sent] = []
        self.deliberate: set[int] = set()
        self.on_mark = on_mark  #: writes a `Deliberate` into the recording
        self._marked: set[int] = set()
        self.steps = 0
        self.requests = 0  #: requests that waited for a reply (what `per_request` is measured over)
        self.request_time = 0.0  #: seconds spent on them: round trip, model and shared rules
        self._heartbeats_checked = 0

    @property
    def per_request(self) -> float:
        """The mean time a request waiting for its reply has taken so far (a first guess before
        any); requests without a documented reply cost next to nothing and are not counted, so
        an estimate by this mean errs on the long side."""
        return per_unit(self.request_time, self.requests)

    # -- units of work ----------------------------------------------------------------------------

    def begin_unit(self, name: str) -> None:
        self.log.unit = name
        self.sent = []

    def reset(self) -> list[Finding]:
        """The plan's reset sequence on every touched conveyor (a known state to start from)."""
        out: list[Finding] = []
        for conveyor in self.ids.conveyors:
            for step in self.plan.reset:
                request = build_request(step, self.ids, self.profile, conveyor)
                if request is not None:
                    out += self.request(request).findings
        return out

    def workflow_allows(self, command: int, conveyor: int) -> bool:
        """Whether behavior.md's workflows allow this request now (sensor calibration needs a sensor)."""
        if command not in self.plan.sensor_calibration:
            return True
        group, path, value = self.plan.sensor_identification
        return same(self.model.value_of(conveyor, group, path), value)

    def finding(
        self,
        rule: str,
        command: int | str | None,
        message: str,
        frames: tuple[int, ...] = (),
        severity: Severity | None = None,
    ) -> Finding:
        spec = self.plan.rules[rule]
        word = hexword(command) if isinstance(command, int) else command
        self.coverage.count_rule(rule, failed=True)
        return Finding(
            rule, severity or spec.severity, word, message, tuple(sorted(set(frames))), self.recording, side=spec.side
        )

    def report(self, findings: list[Finding]) -> list[Finding]:
        self.log.add(findings, "certify")
        return findings

    # -- the connection ---------------------------------------------------------------------------

    def ensure_connected(self) -> None:
        """Reconnect after the connection ended (a controller may need a moment to free its slot)."""
        if self.client.connected:
            return
        for delay in RECONNECT_DELAYS:
            try:
                self.client.connect()
                return
            except TargetUnreachable as exc:
                error = exc
            self.client.idle(delay)
        raise TargetLost(f"the connection ended and the controller refuses a new one: {error}") from None

    # -- requests ---------------------------------------------------------------------------------

    def request(
        self, request: Request, *, expect: Expect | None = None, blame: Blame | None = None, probe: bool = False
    ) -> StepResult:
        """Send a request, check its reply and feed the model (``probe``: the caller judges the reply)."""
        command = request.command
        if command in self.quarantined:
            return StepResult(None, skipped=self.quarantined[command])
        self.ensure_connected()
        started = time.monotonic()
        try:
            answer = self.client.request(command, request.payload)
        except NotConnected:
            self.ensure_connected()
            answer = self.client.request(command, request.payload)
        self.sent.append(Sent(command, request.payload, expect=expect))
        self.steps += 1
        findings = self._reply_findings(request, answer) if not probe else []
        judged = answer.outcome == "answered" and answer.reply is not None and not answer.doubtful
        reply_command = answer.reply.command if judged and answer.reply else None
        exchange = Exchange(command, request.payload, reply_command, answer.payload, answer.frames)
        for m in self.model.apply(exchange):
            if blame is None:
                findings.append(self.finding(m.rule, m.command, m.message, m.frames))
            else:
                findings.append(self.finding(blame.rule, blame.command, f"{blame.what}: {m.message}", m.frames))
        if expect is not None:
            findings += self._expectation(request, answer, expect)
        if answer.outcome != "sent":
            self.requests += 1
            self.request_time += time.monotonic() - started
        return StepResult(answer, self.report(findings))

    def _reply_findings(self, request: Request, answer: Answer) -> list[Finding]:
        if answer.outcome in ("answered", "sent"):
            if answer.outcome == "answered":
                self.coverage.count_rule("MODEL-REPLY")
            return []
        name = hexword(request.command)
        if answer.outcome in ("timeout", "corrupt"):
            self.timeouts[request.command] += 1
            if self.timeouts[request.command] >= MAX_FAILURES:
                why = (
                    f"{name} quarantined: {MAX_FAILURES} requests not answered by a valid reply "
                    f"within {self.client.timeout:g} s"
                )
                self.quarantined[request.command] = why
                self.progress(why)
        spec = self.profile.get(request.command)
        wanted = " or ".join(hexword(r) for r in (spec.replies_for(request.payload) if spec else ()))
        if answer.outcome == "timeout":
            return [
                self.finding(
                    "MODEL-REPLY",
                    request.command,
                    f"{name} not answered by {wanted} within {self.client.timeout:g} s",
                    answer.frames,
                )
            ]
        if answer.outcome == "wrong" and answer.reply is not None:
            return [
                self.finding(
                    "MODEL-REPLY",
                    request.command,
                    f"{name} answered by {hexword(answer.reply.command or 0)} instead of {wanted}",
                    answer.frames,
                )
            ]
        if answer.outcome == "corrupt" and answer.reply is not None:
            item = answer.reply.item
            word = header_command(item) if isinstance(item, DecodeError) else None
            problem = item.message if isinstance(item, DecodeError) else "not a valid frame"
            return [
                self.finding(
                    "MODEL-REPLY",
                    word if word is not None else request.command,
                    f"the reply {hexword(word or 0)} to {name} is not a valid frame: {problem}",
                    answer.frames,
                )
            ]
        closes = tuple(r.seq for r in answer.seen if isinstance(r.item, ConnEvent))
        return [
            self.finding(
                "MODEL-REPLY",
                request.command,
                f"the controller closed the connection instead of answering {name}",
                (answer.request.seq, *closes),
            )
        ]

    def _expectation(self, request: Request, answer: Answer, expect: Expect) -> list[Finding]:
        found = self._expected(request, answer, expect)
        if not found and answer.outcome == "answered":
            self.coverage.count_rule("SCENARIO-EXPECT")
        return found

    def _expected(self, request: Request, answer: Answer, expect: Expect) -> list[Finding]:
        name = hexword(request.command)
        severity = expect.severity
        if expect.reply is not None and (answer.reply is None or answer.reply.command != expect.reply):
            got = "nothing" if answer.reply is None else hexword(answer.reply.command or 0)
            if answer.outcome != "answered":
                return []  # MODEL-REPLY reports it
            return [
                self.finding(
                    "SCENARIO-EXPECT",
                    request.command,
                    f"{name} expected {hexword(expect.reply)}, got {got}",
                    answer.frames,
                    severity,
                )
            ]
        if expect.payload is not None and answer.outcome == "answered" and not answer.doubtful:
            diffs = differences(dict(expect.payload), answer.payload, self.plan.model.tolerance)
            if diffs:
                shown = summarize(diffs, len(diffs))
                return [
                    self.finding(
                        "SCENARIO-EXPECT",
                        request.command,
                        f"{name} answered {hexword(expect.reply or 0)} with {shown}",
                        answer.frames,
                        severity,
                    )
                ]
        return []

    # -- idling, raw bytes and the heartbeat ------------------------------------------------------

    def idle(self, seconds: float) -> list[Finding]:
        """Stay idle (the client heartbeats); the heartbeat findings of the period."""
        self.ensure_connected()
        self.sent.append(Sent(idle=seconds))
        conn = self.client.conn
        self.client.idle(seconds)
        findings = self.check_heartbeats()
        if not self.client.connected and self.client.conn == conn:
            findings.append(
                self.finding(
                    "MODEL-HEARTBEAT",
                    self.client.heartbeat_request,
                    f"the controller closed the connection during {seconds:g} s of idle although "
                    f"{hexword(self.client.heartbeat_request)} was sent every {self.client.heartbeat_interval:g} s",
                )
            )
        return self.report(findings)

    def check_heartbeats(self) -> list[Finding]:
        """A finding for each heartbeat not answered with its time within the reply timeout."""
        out = []
        beats = self.client.heartbeats
        unanswered = {id(hb) for hb in self.client.unanswered_heartbeats()}
        while self._heartbeats_checked < len(beats):
            hb = beats[self._heartbeats_checked]
            if hb.answer is None and id(hb) not in unanswered:
                break  # too recent to judge
            self._heartbeats_checked += 1
            if hb.answer is not None:
                self.coverage.count_rule("MODEL-HEARTBEAT")
                continue
            wrong = hb.wrong or []
            got = "; got " + ", ".join(f"{hexword(r.command or 0)} {_payload(r)}" for r in wrong) if wrong else ""
            frames = tuple(r.seq for r in (hb.sent, *wrong) if r is not None)
            out.append(
                self.finding(
                    "MODEL-HEARTBEAT",
                    self.client.heartbeat_request,
                    f"{hexword(self.client.heartbeat_request)} time {hb.time_ms} not answered by "
                    f"{hexword(self.client.heartbeat_reply)} with the same time within "
                    f"{self.client.timeout:g} s{got}",
                    frames,
                )
            )
        return out

    def send_raw(self, data: bytes, label: str) -> list[Record]:
        """Bytes certify breaks on purpose (robustness); their records are marked deliberate."""
        self.gate.check_bytes(data)
        self.ensure_connected()
        records = self.client.send_bytes(data)
        self.sent.append(Sent(raw=data, label=label))
        self.deliberate.update(r.seq for r in records)
        self.steps += 1
        return records

    def mark(self, case: str, command: int | None) -> None:
        """Mark in the recording the deliberate records not marked yet, as one case's."""
        new = self.deliberate - self._marked
        if new:
            self._marked |= new
            self.on_mark(Deliberate(case, None if command is None else hexword(command), tuple(sorted(new))))

    def send_invalid(self, command: int, payload: Any) -> list[Record]:
        """A request breaking its schema (robustness): sent, not applied to the model."""
        self.ensure_connected()
        records = self.client.send(command, payload)
        self.sent.append(Sent(command, payload, invalid=True))
        self.deliberate.update(r.seq for r in records)
        self.steps += 1
        return records


def _payload(record: Record) -> str:
    item = record.item
    if isinstance(item, Frame):
        return payload_bytes(parse_payload(item)[0]).decode("utf-8", "replace")
    return ""
