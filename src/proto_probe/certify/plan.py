"""The certification plan of a profile, read from ``conformance/<profile>/certify.yaml``.

Pure data: the certifier's own rules (MODEL-*, ROBUST-*, SCENARIO-EXPECT), what the model knows
of calibration and teaching, the named scenarios as lists of steps, and the robustness cases.  The
groups of stored state the model tracks, with the copy and clear requests and the tolerance of
stored numbers, are the profile's parameter groups (profile.yaml ``parameters``), the ones check's
STATE-* rules follow (`check.parameters`).  Payload templates are turned into concrete requests
here, for the ids the user allowed (`Ids`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache, cached_property
from typing import Any, Literal

import yaml

from ..check.findings import SIDES, Severity, Side
from ..check.parameters import Group, ParameterGroups, parameter_groups
from ..check.workflows import workflows
from ..errors import UsageError
from ..protocol.catalog import Profile, hexword, load_profile
from ..protocol.domain import Domain, load_domain
from ..protocol.numeric import FieldPath, Tolerance, parse_path
from ..protocol.resources import load_yaml

PLAN_FILE = "certify.yaml"


@dataclass(frozen=True, slots=True)
class CertifyRule:
    id: str
    severity: Severity
    section: str
    description: str
    same_as: str | None = None  #: the shared rule that reports the same defect
    side: Side = field(kw_only=True)  #: whose behaviour it judges (required in certify.yaml)


@dataclass(frozen=True, slots=True)
class Effect:
    """What one request does to the groups that list it in ``changed_by``."""

    command: int
    forget: tuple[str, ...] = ()  #: groups it makes unknown (learnt again at the next inquiry)
    #: (group, reply fields holding its new value): groups whose new value its own reply carries
    learn: tuple[tuple[str, tuple[str, ...]], ...] = ()


@dataclass(frozen=True, slots=True)
class Calibration:
    """User-frame calibration: record/clear/cancel points, calculate answers whether all are there."""

    record: int
    clear: int
    cancel: int
    calculate: int
    field: str  #: the request field naming the point (posNum)
    points: frozenset[int]
    status: Mapping[str, int]  #: 0x3C02 status key -> the point it reports
    readback: str  #: the group whose inquiry reads a point back
    xy: tuple[str, str]  #: the read-back fields holding the point's x and y


@dataclass(frozen=True, slots=True)
class Teach:
    """Tracking-range teaching: taught coordinates reach the stored poses only when persisted."""

    command: int
    persist: int
    group: str
    poses: FieldPath  #: where the taught poses are in the group's reply (the group's ``taught``)
    field: str  #: the request field naming the limit type
    value: str  #: the reply field holding the taught coordinate
    coordinate: Mapping[int, int]  #: limit type -> index of its coordinate in a pose


@dataclass(frozen=True)
class ModelPlan:
    """What the expected-state model follows: the profile's parameter groups, and the plan's
    calibration and teaching."""

    parameters: ParameterGroups
    calibration: Calibration
    teach: Teach
    #: the domain of valid input: a set outside it leaves its group unknown (domain.yaml)
    domain: Domain | None = None

    @property
    def groups(self) -> Mapping[str, Group]:
        return self.parameters.groups

    @property
    def copy(self) -> tuple[int, str, str]:
        """(command, source field, destination field) of the request copying the parameters."""
        assert self.parameters.copy is not None  # `_plan` refuses a profile without one
        return self.parameters.copy

    @property
    def clear(self) -> int:
        assert self.parameters.clear is not None  # `_plan` refuses a profile without one
        return self.parameters.clear

    @property
    def tolerance(self) -> Tolerance:
        """How far a number read back may lie from the one expected (``parameters.tolerance``)."""
        return self.parameters.tolerance

    @cached_property
    def effects(self) -> Mapping[int, Effect]:
        """Request -> what it does to the groups that list it in ``changed_by``."""
        groups = self.groups.values()
        out: dict[int, Effect] = {}
        for command in dict.fromkeys(c for g in groups for c in g.changed_by):
            changed = [(g.name, dict(g.answered_by)) for g in groups if command in g.changed_by]
            out[command] = Effect(
                command,
                tuple(name for name, shown in changed if command not in shown),
                tuple((name, shown[command]) for name, shown in changed if command in shown),
            )
        return out

    @property
    def by_set(self) -> Mapping[int, Group]:
        return {g.set: g for g in self.groups.values() if g.set is not None}

    @property
    def by_inquire(self) -> Mapping[int, Group]:
        return {g.inquire: g for g in self.groups.values()}


@dataclass(frozen=True, slots=True)
class Expect:
    reply: int | None = None
    payload: Mapping[str, Any] | None = None
    severity: Severity | None = None


@dataclass(frozen=True, slots=True)
class Step:
    """One step of a scenario: a request from a template, or an idle period."""

    command: int | None = None
    payload: Mapping[str, Any] = field(default_factory=dict)
    example: bool = False
    at: Literal["conveyor", "conveyor2"] = "conveyor"
    expect: Expect | None = None
    idle: Any = None  #: seconds, or the "{idle}" placeholder


@dataclass(frozen=True, slots=True)
class Scenario:
    id: str
    title: str
    steps: tuple[Step, ...]
    motion: bool = False  #: needs --allow-motion
    conveyors: int = 1  #: how many --conveyor ids it needs


@dataclass(frozen=True, slots=True)
class FramingCase:
    case: str  #: bad-crc | garbage | truncated | unknown-command | invalid-json | not-utf8 | empty-payload
    command: int | None = None
    payload: Mapping[str, Any] = field(default_factory=dict)
    text: str | None = None
    hex: str | None = None
    cut: int = 0
    length: int = 0


@dataclass(frozen=True, slots=True)
class RobustnessPlan:
    probes: tuple[Step, ...]
    framing: tuple[FramingCase, ...]
    per_command: int
    max_cases: int
    #: requests valid against their schema with one value outside the domain, per command
    out_of_domain: int
    shared_rules_kept: frozenset[str]
    read_only: frozenset[int]


@dataclass(frozen=True)
class Plan:
    profile: Profile
    rules: Mapping[str, CertifyRule]
    reset: tuple[Step, ...]
    model: ModelPlan
    sensor_calibration: frozenset[int]
    #: (group, path in its reply, value) that must hold for the sensor calibration commands
    sensor_identification: tuple[str, FieldPath, Any]
    inquire_before_move: Mapping[int, int]
    scenarios: tuple[Scenario, ...]
    robustness: RobustnessPlan

    def rule(self, rule_id: str) -> CertifyRule:
        return self.rules[rule_id]

    @property
    def domain(self) -> Domain:
        """The profile's domain of valid input (what valid mode draws from)."""
        return self.model.domain if self.model.domain is not None else load_domain(self.profile)

    def affected(self, command: int) -> list[Group]:
        """The stored groups a request of this command may change (read back to check it did right)."""
        m = self.model
        names = {g.name for g in m.groups.values() if g.set == command or command in g.changed_by}
        cal = m.calibration
        if command == m.teach.command:
            names.add(m.teach.group)
        if command in (cal.record, cal.clear, cal.cancel):
            names.add(cal.readback)
        if command in (m.clear, m.copy[0]):
            names |= {g.name for g in m.groups.values() if g.parameter}
        return [g for g in m.groups.values() if g.name in names]

    def inquiries(self, group: Group, ids: Ids, conveyor: int, key: Any = None) -> list[Request]:
        """The requests reading a group back (every record of a keyed group unless ``key``)."""
        spec = self.profile.messages[group.inquire]
        base = {"robot": ids.robot, "conveyorID": conveyor}
        if group.key is None:
            return [Request(group.inquire, ordered(base, spec.schema))]
        prop = spec.schema["properties"][group.key]
        keys = [key] if key is not None else range(prop["minimum"], prop["maximum"] + 1)
        return [Request(group.inquire, ordered({**base, group.key: k}, spec.schema)) for k in keys]

    @property
    def sensor_setting(self) -> tuple[int | None, dict[str, Any]]:
        """The set command and the payload part that switch sensor identification on."""
        group, path, value = self.sensor_identification
        part: Any = value
        for key in reversed(path):
            part = {key: part}
        return self.model.groups[group].set, part


@dataclass(frozen=True, slots=True)
class Ids:
    """The only ids certify ever sends: the robot and the conveyors the user gave."""

    robot: int
    conveyors: tuple[int, ...]
    idle: float = 7.0

    @property
    def conveyor(self) -> int:
        return self.conveyors[0]

    @property
    def conveyor2(self) -> int | None:
        return self.conveyors[1] if len(self.conveyors) > 1 else None

    def placeholders(self, conveyor: int | None = None) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "conveyor": self.conveyor if conveyor is None else conveyor,
            "conveyor2": self.conveyor2,
            "idle": self.idle,
        }


@dataclass(frozen=True, slots=True)
class Request:
    command: int
    payload: Any  #: a JSON value (objects ordered as the schema lists their properties)

    def to_json(self) -> dict[str, Any]:
        return {"command": hexword(self.command), "payload": self.payload}


# -- templates ----------------------------------------------------------------------------------


def fill(template: Any, values: Mapping[str, Any]) -> Any:
    """Replace ``{name}`` placeholders: a whole-string placeholder takes the value's type."""
    if isinstance(template, str):
        for name, value in values.items():
            token = "{" + name + "}"
            if template == token:
                return value
            if token in template:
                template = template.replace(token, str(value))
        return template
    if isinstance(template, Mapping):
        return {k: fill(v, values) for k, v in template.items()}
    if isinstance(template, list):
        return [fill(v, values) for v in template]
    return template


def merged(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, Mapping):
        out = dict(base)
        for k, v in over.items():
            out[k] = merged(base.get(k), v)
        return out
    return copy.deepcopy(over)


def ordered(value: Any, schema: Mapping[str, Any]) -> Any:
    """``value`` with every object's keys in the order its schema lists the properties."""
    if isinstance(value, dict):
        props: Mapping[str, Any] = schema.get("properties", {}) if isinstance(schema, Mapping) else {}
        rank = {k: i for i, k in enumerate(props)}
        keys = sorted(value, key=lambda k: rank.get(k, len(rank)))
        return {k: ordered(value[k], props.get(k, {})) for k in keys}
    return value


def build_request(step: Step, ids: Ids, profile: Profile, conveyor: int | None = None) -> Request | None:
    """The concrete request of a step, or None when it needs a second conveyor there is not."""
    assert step.command is not None
    spec = profile.get(step.command)
    if conveyor is None:
        conveyor = ids.conveyor2 if step.at == "conveyor2" else ids.conveyor
    if conveyor is None:
        return None
    values = ids.placeholders(conveyor)
    if values["conveyor2"] is None and _mentions(step.payload, "{conveyor2}"):
        return None
    schema: Mapping[str, Any] = spec.schema if spec is not None else {}
    props = schema.get("properties", {})
    start: dict[str, Any] = {}
    if step.example and schema.get("examples"):
        start = copy.deepcopy(dict(schema["examples"][0]))
    if "robot" in props or spec is None:
        start["robot"] = ids.robot
    for name in spec.conveyor_fields if spec is not None else ("conveyorID",):
        if name in props or spec is None:
            start[name] = conveyor
    payload = merged(start, fill(dict(step.payload), values))
    return Request(step.command, ordered(payload, schema))


def _mentions(template: Any, token: str) -> bool:
    if isinstance(template, str):
        return token in template
    if isinstance(template, Mapping):
        return any(_mentions(v, token) for v in template.values())
    if isinstance(template, list):
        return any(_mentions(v, token) for v in template)
    return False


# -- loading ------------------------------------------------------------------------------------


def load_plan(profile: Profile) -> Plan:
    """The plan of a profile; UsageError when it has none or it is malformed."""
    return _load_plan(profile.name)


@cache
def _load_plan(name: str) -> Plan:
    profile = load_profile(name)
    path = profile.data_file(PLAN_FILE)
    if not path.is_file():
        raise UsageError(f"profile {profile.name!r} has no certification plan ({path})")
    parameters = parameter_groups(profile)  # the groups check's STATE rules follow, read once
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
        return _plan(profile, data, parameters)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"certification plan of {profile.name!r} is malformed ({path}): {exc}") from exc


def _plan(profile: Profile, data: Mapping[str, Any], parameters: ParameterGroups) -> Plan:
    rules = {
        r["id"]: CertifyRule(
            r["id"], r["severity"], r.get("section", ""), r.get("description", ""), r.get("same_as"), side=r.get("side")
        )
        for r in data["rules"]
    }
    for r in rules.values():
        if r.severity not in ("error", "warning"):
            raise ValueError(f"rule {r.id}: severity must be error or warning, got {r.severity!r}")
        if r.side not in SIDES:  # required: whose fault a finding is, never guessed
            raise ValueError(f"rule {r.id}: side must be controller or client, got {r.side!r}")
    model = data.get("model") or {}
    shared = sorted({"groups", "effects", "copy", "clear", "tolerance"} & set(model))
    if shared:  # one declaration of stored state for check and certify
        raise ValueError(f"model: {', '.join(shared)} belong to profile.yaml's parameters, which check reads too")
    if parameters.copy is None or parameters.clear is None:
        raise ValueError("the model needs profile.yaml's parameters.copy and parameters.clear")
    groups = parameters.groups
    flows = workflows(profile)  # the spec's workflows, declared once in profile.yaml (check reads them too)
    sensor = flows["sensor_calibration"]
    workflow = data.get("workflow", {})
    rob = data["robustness"]
    plan = Plan(
        profile=profile,
        rules=rules,
        reset=tuple(_step(s) for s in data["reset"]),
        model=ModelPlan(
            parameters,
            _calibration(flows["calibration"], groups),
            _teach(flows["teach"], groups),
            load_domain(profile),
        ),
        sensor_calibration=frozenset(int(c) for c in (*sensor["steps"], *workflow.get("also_under_sensor", ()))),
        sensor_identification=(sensor["group"], parse_path(sensor["path"]), sensor["value"]),
        inquire_before_move={int(m["request"]): int(m["prior"]) for m in [flows["move_after_inquire"]]},
        scenarios=tuple(
            Scenario(
                s["id"],
                s.get("title", s["id"]),
                tuple(_step(x) for x in s["steps"]),
                bool(s.get("motion", False)),
                int(s.get("conveyors", 1)),
            )
            for s in data["scenarios"]
        ),
        robustness=RobustnessPlan(
            probes=tuple(_step(s) for s in rob["probes"]),
            framing=tuple(
                FramingCase(
                    c["case"],
                    _opt_int(c.get("send", c.get("command"))),
                    dict(c.get("payload", {})),
                    c.get("text"),
                    c.get("hex"),
                    int(c.get("cut", 0)),
                    int(c.get("length", 0)),
                )
                for c in rob["framing"]
            ),
            per_command=int(rob["values"]["per_command"]),
            max_cases=int(rob["values"]["max_cases"]),
            out_of_domain=int(rob["values"].get("out_of_domain", 0)),
            shared_rules_kept=frozenset(rob.get("shared_rules_kept", ())),
            read_only=frozenset(int(c) for c in rob.get("read_only", ())),
        ),
    )
    _check_commands(plan)
    return plan


def _opt_int(value: Any) -> int | None:
    return None if value is None else int(value)


def _calibration(c: Mapping[str, Any], groups: Mapping[str, Group]) -> Calibration:
    if c["readback"] not in groups:
        raise ValueError(f"calibration names unknown group {c['readback']!r}")
    return Calibration(
        int(c["record"]),
        int(c["clear"]),
        int(c["cancel"]),
        int(c["calculate"]),
        c["field"],
        frozenset(int(p) for p in c["points"]),
        {str(flag): int(p) for p, flag in c["points"].items()},
        c["readback"],
        (c["xy"][0], c["xy"][1]),
    )


def _teach(t: Mapping[str, Any], groups: Mapping[str, Group]) -> Teach:
    group = groups.get(t["group"])
    if group is None:
        raise ValueError(f"teach names unknown group {t['group']!r}")
    if len(group.taught) != 1:  # where the taught poses land is the group's data
        raise ValueError(f"teach: group {group.name!r} must name one taught path, where the poses land")
    if group.set is None:  # the group's set persists what was taught
        raise ValueError(f"teach: group {group.name!r} needs a set request, which persists the taught poses")
    return Teach(
        int(t["teach"]),
        group.set,
        group.name,
        group.taught[0],
        t["field"],
        t["value"],
        {int(k): int(v) for k, v in t["axis"].items()},
    )


_STEP_KEYS = frozenset({"send", "payload", "example", "at", "expect", "idle"})
_EXPECT_KEYS = frozenset({"reply", "payload", "severity"})


def _step(s: Mapping[str, Any]) -> Step:
    unknown = sorted(map(str, set(s) - _STEP_KEYS)) + sorted(map(str, set(s.get("expect", {})) - _EXPECT_KEYS))
    if unknown:
        raise ValueError(f"step {dict(s)!r}: unknown key(s) {', '.join(unknown)}")
    if s.get("at", "conveyor") not in ("conveyor", "conveyor2"):
        raise ValueError(f"step {dict(s)!r}: at must be conveyor or conveyor2")
    if "idle" in s:
        return Step(idle=s["idle"])
    expect = None
    if "expect" in s:
        e = s["expect"]
        expect = Expect(_opt_int(e.get("reply")), e.get("payload"), e.get("severity"))
    return Step(
        int(s["send"]), dict(s.get("payload", {})), bool(s.get("example", False)), s.get("at", "conveyor"), expect
    )


def _check_commands(plan: Plan) -> None:
    """Every command the plan names exists in the profile (unknown-command cases excepted)."""
    named = [s.command for sc in plan.scenarios for s in sc.steps if s.command is not None]
    named += [s.command for s in (*plan.reset, *plan.robustness.probes) if s.command is not None]
    for command in named:
        if command not in plan.profile:
            raise ValueError(f"{hexword(command)} is not a message of profile {plan.profile.name}")
