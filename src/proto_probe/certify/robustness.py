"""The robustness phase: malformed frames and invalid requests, and what the controller does.

What is sent (every case built from the plan, through the safety gate):

- framing cases from certify.yaml: a bad CRC, garbage without a sync byte, a frame cut short,
  unknown command words, invalid JSON, a payload that is not UTF-8, an empty payload, each
  built from a read-only inquiry of the touched ids;
- value cases: for every non-moving request, requests breaking one location of its schema
  (wrong type, out of range, not in the enum, too few or too many items), never the robot or
  conveyor ids, drawn from ``--seed``.  A documented field left out or an undocumented one
  added is no such case: the spec does not forbid either (partial sets are what real HMIs
  send), so a controller accepting them is not judged;
- out-of-domain cases: requests the schema allows with one value outside the profile's domain
  of valid input (domain.yaml: an encoder limit beyond 2**53, an angle with no finite degree
  twin, a minimum above its maximum).  They are sent as ordinary requests: the model forgets the
  group they set (the controller may store, clamp or ignore them, undocumented), so only
  the connection and answering checks apply, as warnings.

Before the cases every stored group of every touched conveyor is set to valid values and read
back; after each case a probe shows the controller still answers (a second probe tells a lost
request from a deaf controller), the groups the case's command could change are read again, and
at the end everything is read again.  The controller staying connected, answering, and
unchanged is the expectation; each case's reaction is logged for the report.

With a time budget the phase stops between two cases once only its closing read-back fits in
what is left; `planned_requests` counts what the phase sends, before it runs, for the estimate.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hypothesis import HealthCheck, Phase, Verbosity, given, seed, settings
from hypothesis import strategies as st

from ..check.findings import Finding
from ..protocol.catalog import hexword
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import SYNC, Frame, encode, payload_bytes
from .budget import MARGIN, Budget, left_for
from .driver import Blame, Driver
from .gate import Gate
from .plan import FramingCase, Ids, Plan, Request, Step, build_request, fill, merged, ordered
from .strategies import broken_at, from_schema, mutation_sites, pinned, within_domain

_NO_SYNC = bytes(b for b in range(256) if b != SYNC[0])


@dataclass(frozen=True, slots=True)
class Case:
    name: str  #: what was sent, in words
    command: int | None
    conveyor: int
    data: bytes | None = None  #: raw bytes (framing cases)
    payload: Any = None  #: an invalid request payload (value cases)
    replies: tuple[int, ...] = ()  #: what answering the case as if valid looks like
    #: valid against its schema, with a value outside the domain (sent as an ordinary request)
    outside: bool = False


@dataclass
class CaseLog:
    case: str
    command: str | None
    frames: list[int] = field(default_factory=list)
    reaction: str = ""
    findings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "case": self.case,
            "command": self.command,
            "frames": self.frames,
            "reaction": self.reaction,
            "findings": self.findings,
        }


def _pins(plan: Plan, ids: Ids) -> dict[str, list[int]]:
    pins: dict[str, list[int]] = {"robot": [ids.robot]}
    for m in plan.profile:
        for name in m.conveyor_fields:
            pins[name] = list(ids.conveyors)
    return pins


def framing_cases(plan: Plan, ids: Ids, gate: Gate, rng: random.Random) -> list[Case]:
    return [_framing(plan, ids, gate, fc, rng) for fc in plan.robustness.framing]


def _framing(plan: Plan, ids: Ids, gate: Gate, fc: FramingCase, rng: random.Random) -> Case:
    if fc.case == "garbage":
        data = bytes(rng.choice(_NO_SYNC) for _ in range(fc.length))
        gate.check_garbage(data)
        return Case(f"{fc.length} bytes of garbage (no sync byte)", None, ids.conveyor, data)
    assert fc.command is not None
    request = build_request(Step(fc.command, fc.payload), ids, plan.profile)
    assert request is not None
    name = hexword(fc.command)
    if fc.text is not None:
        body, what = fill(fc.text, ids.placeholders()).encode("utf-8"), f"{name} with invalid JSON"
    elif fc.hex is not None:
        body, what = bytes.fromhex(fc.hex), f"{name} with a payload that is not UTF-8"
    elif fc.case == "empty-payload":
        body, what = b"", f"{name} with an empty payload"
    else:
        body = payload_bytes(request.payload)
        what = {
            "bad-crc": f"a {name} frame with a bad CRC",
            "truncated": f"a {name} frame cut short by {fc.cut} bytes",
            "unknown-command": f"the unknown command word {name}",
        }.get(fc.case, f"{fc.case} {name}")
    gate.check(fc.command, body)
    frame = encode(fc.command, body)
    if fc.case == "bad-crc":
        frame = frame[:-1] + bytes([frame[-1] ^ 0xFF])
    elif fc.case == "truncated":
        frame = frame[: -fc.cut]
    spec = plan.profile.get(fc.command)
    replies = spec.replies_for(request.payload) if spec is not None else ()
    return Case(what, fc.command, ids.conveyor, frame, replies=tuple(replies))


def drawn_values(plan: Plan, ids: Ids, gate: Gate, seed_value: int) -> tuple[list[Case], list[Request]]:
    """The value cases and the valid setup requests, drawn once from the seed."""
    profile = plan.profile
    pins = _pins(plan, ids)
    protected = set(pins)
    targets = [m for m in profile if m.kind == "request" and not m.moves_robot and "robot" in m.properties]
    cases: list[Case] = []
    setup: list[Request] = []
    rob = plan.robustness
    domain = plan.domain
    sensor_set, sensor_on = plan.sensor_setting

    @settings(
        max_examples=1,
        database=None,
        phases=[Phase.generate],
        derandomize=False,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        verbosity=Verbosity.quiet,
    )
    @given(st.data())
    def draw(data: st.DataObject) -> None:
        cases.clear()
        setup.clear()
        for m in targets:
            schema = pinned(m.schema, pins)
            sites = mutation_sites(schema, protected)
            valid = from_schema(schema)
            order = data.draw(st.permutations(range(len(sites)))) if sites else []
            for i in order[: rob.per_command]:
                doc, violation = data.draw(broken_at(sites[i], valid))
                doc = ordered(doc, m.schema)
                gate.check(m.command, payload_bytes(doc))
                conveyor = doc.get("conveyorID", ids.conveyor) if isinstance(doc, dict) else ids.conveyor
                cases.append(
                    Case(f"{m.hex} with {violation}", m.command, conveyor, payload=doc, replies=tuple(m.all_replies))
                )
        if len(cases) > rob.max_cases:
            keep = sorted(data.draw(st.permutations(range(len(cases))))[: rob.max_cases])
            cases[:] = [cases[i] for i in keep]
        for m in targets:
            if m.command not in domain or not rob.out_of_domain:
                continue
            inside = data.draw(within_domain(domain, m.command, pinned(m.schema, pins)))
            if m.command == sensor_set:  # a controller storing it keeps the sensor workflow allowed
                inside = merged(inside, sensor_on)
            breaches = list(domain.breaches(m.command, inside))
            order = data.draw(st.permutations(range(len(breaches)))) if breaches else []
            for i in order[: rob.out_of_domain]:
                doc, what = breaches[i]
                doc = ordered(doc, m.schema)
                gate.check(m.command, payload_bytes(doc))
                cases.append(
                    Case(
                        f"{m.hex} with {what} (outside the domain)",
                        m.command,
                        doc.get("conveyorID", ids.conveyor),
                        payload=doc,
                        outside=True,
                    )
                )
        for group in plan.model.groups.values():
            if group.set is None:
                continue
            spec = profile.messages[group.set]
            for conveyor in ids.conveyors:
                schema = pinned(spec.schema, {**pins, "conveyorID": [conveyor]})
                doc = data.draw(within_domain(domain, group.set, schema))
                if group.set == sensor_set:  # so that the sensor position set after it is in order
                    doc = merged(doc, sensor_on)
                setup.append(Request(group.set, ordered(doc, spec.schema)))

    seed(seed_value)(draw)()
    return cases, setup


class Robustness:
    def __init__(
        self,
        driver: Driver,
        plan: Plan,
        gate: Gate,
        seed_value: int,
        progress: Callable[..., None] = lambda message, left=None: None,
        budget: Budget | None = None,
    ) -> None:
        self.driver = driver
        self.plan = plan
        self.ids = driver.ids
        self.gate = gate
        self.seed = seed_value
        self.progress = progress
        self.budget = budget or Budget(None)
        self.log: list[CaseLog] = []
        self.cut = 0  #: cases left out by the time budget
        self._drawn: tuple[list[Case], list[Request]] | None = None

    def drawn(self) -> tuple[list[Case], list[Request]]:
        """The cases and the valid setup requests (drawn from the seed once)."""
        if self._drawn is None:
            cases, setup = drawn_values(self.plan, self.ids, self.gate, self.seed)
            cases = framing_cases(self.plan, self.ids, self.gate, random.Random(self.seed)) + cases
            self._drawn = cases, setup
        return self._drawn

    def _all_groups(self) -> int:
        groups = self.plan.model.groups.values()
        return sum(len(self.plan.inquiries(g, self.ids, c)) for g in groups for c in self.ids.conveyors)

    def _case_requests(self, case: Case) -> int:
        groups = self.plan.affected(case.command) if case.command is not None else []
        return 1 + sum(len(self.plan.inquiries(g, self.ids, c)) for g in groups for c in self.ids.conveyors)

    def _closing(self) -> int:
        """The requests of the closing read-back and reset."""
        return self._all_groups() + len(self.plan.reset) * len(self.ids.conveyors)

    def planned_requests(self) -> int:
        """What the phase sends, counted from the plan (an upper bound: workflow preconditions
        may skip some read-backs, a probe may need a second try)."""
        cases, setup = self.drawn()
        opening = len(self.plan.reset) * len(self.ids.conveyors) + len(setup) + self._all_groups()
        return opening + sum(self._case_requests(c) for c in cases) + self._closing()

    def estimate(self, requests: int) -> float:
        """Seconds ``requests`` take at the mean round trip so far."""
        return left_for(requests, self.driver.per_request * MARGIN)

    def run(self) -> list[CaseLog]:
        d = self.driver
        d.begin_unit("robustness")
        cases, setup = self.drawn()
        d.reset()
        for request in setup:
            d.request(request)
        self._read_back(self.plan.model.groups.values(), None)
        closing = self._closing()
        for i, case in enumerate(cases, 1):
            if self.budget.spent(self.estimate(closing + self._case_requests(case))):
                self.cut = len(cases) - i + 1
                self.budget.cut_short("robustness", f"{self.cut} of {len(cases)} cases not run")
                break
            if i % 10 == 0:
                rest = sum(self._case_requests(c) for c in cases[i - 1 :]) + closing
                self.progress(f"robustness: case {i} of {len(cases)}", left=self.estimate(rest))
            self.log.append(self._run(case))
        self._read_back(
            self.plan.model.groups.values(),
            Blame("ROBUST-STATE", None, "stored state changed during the robustness phase"),
        )
        d.reset()  # leave the touched conveyors cleared
        return self.log

    def _read_back(self, groups: Any, blame: Blame | None) -> list[Finding]:
        out: list[Finding] = []
        for group in groups:
            for conveyor in self.ids.conveyors:
                for request in self.plan.inquiries(group, self.ids, conveyor):
                    if self.driver.workflow_allows(request.command, conveyor):
                        out += self.driver.request(request, blame=blame).findings
        return out

    def _run(self, case: Case) -> CaseLog:
        d = self.driver
        entry = CaseLog(case.name, None if case.command is None else hexword(case.command))
        d.ensure_connected()
        conn = d.client.conn
        if case.data is not None:
            sent = d.send_raw(case.data, case.name)
        elif case.outside:
            assert case.command is not None
            answer = d.request(Request(case.command, case.payload)).answer
            sent = [] if answer is None else [answer.request]
        else:
            assert case.command is not None
            sent = d.send_invalid(case.command, case.payload)
        entry.frames = [r.seq for r in sent]
        findings: list[Finding] = []
        probe = next(
            p
            for p in self._probes()
            if p.command not in case.replies
            and not set(self.plan.profile.messages[p.command].all_replies) & set(case.replies)
        )
        reaction: list[Record] = []
        outcomes = []
        for _ in range(2):
            if not d.client.connected or d.client.conn != conn:
                break
            result = d.request(probe, probe=True)
            answer = result.answer
            if answer is None:
                break
            if answer.outcome != "answered":  # judged here (ROBUST-*), not as the probe's own defect
                d.deliberate.add(answer.request.seq)
            d.deliberate.update(r.seq for r in answer.sent if not isinstance(r.item, Frame))
            entry.frames += [r.seq for r in answer.sent if not isinstance(r.item, Frame)]
            before_reply = [r for r in answer.seen if r is not answer.reply]
            reaction += before_reply
            d.deliberate.update(r.seq for r in before_reply if r.dir == Direction.S2C)
            outcomes.append(answer.outcome)
            if answer.outcome == "answered":
                break
        command = case.command
        own: list[Finding] = []
        closed = (
            any(isinstance(r.item, ConnEvent) and r.item.kind == "close" for r in reaction)
            or d.client.conn != conn
            or not d.client.connected
        )
        answers = [r for r in reaction if isinstance(r.item, Frame) and r.command != d.client.heartbeat_reply]
        frames = tuple(entry.frames) + tuple(r.seq for r in reaction)
        if closed:
            entry.reaction = "closed the connection"
            own.append(
                d.finding(
                    "ROBUST-DISCONNECT", command, f"the controller closed the connection after {case.name}", frames
                )
            )
        elif outcomes == ["timeout", "answered"]:
            entry.reaction = "lost the request after it"
            own.append(
                d.finding(
                    "ROBUST-RESYNC",
                    command,
                    f"the request right after {case.name} was lost (a second one was answered)",
                    frames,
                )
            )
        elif outcomes and outcomes[-1] != "answered":
            entry.reaction = "stopped answering"
            own.append(
                d.finding(
                    "ROBUST-UNRESPONSIVE",
                    command,
                    f"no answer to {hexword(probe.command)} after {case.name}, twice",
                    frames,
                )
            )
        accepted = [r for r in answers if r.command in case.replies]
        if accepted:
            own.append(
                d.finding(
                    "ROBUST-ACCEPTED",
                    command,
                    f"{case.name} was answered with {hexword(accepted[0].command or 0)} as if it were valid",
                    frames,
                )
            )
        if not entry.reaction:
            shown = ", ".join(dict.fromkeys(hexword(r.command or 0) for r in answers))
            entry.reaction = f"answered {shown}" if answers else "ignored it"
        d.report(own)
        d.mark(case.name, case.command)  # in the recording, so that a check of it agrees with us
        if d.client.connected:
            findings += self._read_back(
                self.plan.affected(command) if command is not None else [],
                Blame("ROBUST-STATE", command, f"after {case.name}"),
            )
        entry.findings = sorted({f.rule for f in own + findings})
        return entry

    def _probes(self) -> list[Request]:
        out = []
        for step in self.plan.robustness.probes:
            request = build_request(step, self.ids, self.plan.profile)
            if request is not None:
                out.append(request)
        return out
