"""The parameter groups: declared once in the profile, read once, followed by check and certify alike."""

from __future__ import annotations

import copy
import dataclasses
import itertools
from pathlib import Path
from typing import Any

import pytest
import yaml

from proto_probe.certify.plan import PLAN_FILE, _plan, load_plan
from proto_probe.check.engine import RuleEngine
from proto_probe.check.parameters import compared, parameter_groups
from proto_probe.check.workflows import workflows
from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import Profile, load_profile

PROFILE = load_profile()
GROUPS = parameter_groups(PROFILE)
_names = itertools.count()


def with_parameters(change: Any) -> Profile:
    """The profile with its ``parameters`` section changed (a fresh name: the loader caches by it)."""
    data = copy.deepcopy(dict(PROFILE.settings["parameters"]))
    change(data)
    return dataclasses.replace(
        PROFILE, name=f"changed-{next(_names)}", settings={**PROFILE.settings, "parameters": data}
    )


def test_check_and_certify_follow_the_same_groups_copy_clear_and_tolerance() -> None:
    model = load_plan(PROFILE).model
    assert model.parameters is GROUPS  # read once, from profile.yaml
    assert model.groups is GROUPS.groups and model.tolerance is GROUPS.tolerance
    assert model.copy == GROUPS.copy == (0x4835, "srcConveyorID", "dstConveyorID")
    assert model.clear == GROUPS.clear == 0x4836
    # check's state rules judge the parameters: what the copy copies and the clear resets
    checked = GROUPS.parameters()
    assert list(checked.groups) == ["conveyor", "identification", "sensor", "range", "waitpoint"]
    assert all(checked.groups[name] is GROUPS.groups[name] for name in checked.groups)


def test_what_each_follower_compares_of_a_reply() -> None:
    reply: dict[str, Any] = {
        "robot": 1,
        "conveyorID": 8,
        "position": {"trackRangeXMax": 500.0, "posToMove": [[1, 2, 3]]},
        "pos": [1, 2, 3, 0.1, 0.2, 0.3],
        "posDeg": [1, 2, 3, 5.7, 11.5, 17.2],
        "delayDetectTime": 0.5,
        "isWait": True,
    }
    conveyor = {"conveyor": {"encoderValue": 7, "speed": 1.5, "userCoord": 2}, "track": {"a": 1}}
    groups = GROUPS.groups
    # live values are masked for both
    assert groups["conveyor"].observed(conveyor) == compared(groups["conveyor"], conveyor)
    assert compared(groups["conveyor"], conveyor) == {"conveyor": {"userCoord": 2}, "track": {"a": 1}}
    # certify's model compares the degree twins and (after a set) the taught poses; check leaves
    # them to STATE-DEG-RAD and WF-POSITION-PERSIST
    assert groups["waitpoint"].observed(reply) == {k: reply[k] for k in ("delayDetectTime", "isWait", "pos", "posDeg")}
    assert compared(groups["waitpoint"], reply) == {k: reply[k] for k in ("delayDetectTime", "isWait", "pos")}
    assert groups["range"].observed(reply) == {"position": reply["position"]}
    assert compared(groups["range"], reply) == {"position": {"trackRangeXMax": 500.0}}
    assert reply["position"]["posToMove"] == [[1, 2, 3]]  # the payload is untouched


def test_the_requests_changing_a_group_are_its_data_and_certify_learns_from_their_replies() -> None:
    model = load_plan(PROFILE).model
    assert GROUPS.groups["sensor"].changed_by == (0x4822, 0x4820)
    assert model.effects[0x4820].forget == ("sensor", "sensorcal", "grab")
    assert model.effects[0x483D].forget == () and model.effects[0x483D].learn == (("waitpoint", ("pos", "posDeg")),)
    assert 0x483D in GROUPS.parameters().commands  # check forgets what it cannot learn


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d["groups"]["waitpoint"].update(changed_by=[]), "answered_by 0x483D is not in changed_by"),
        (lambda d: d["groups"]["conveyor"].update(masked=["conveyor.speed"]), "group conveyor: unknown key"),
        (lambda d: d["groups"]["conveyor"].update(set=0x48FF), "group conveyor set: 0x48FF is not a message"),
        (lambda d: d["groups"]["waitpoint"].update(degrees=["posDegree"]), "degrees names fields not in fields"),
        (lambda d: d.update(tolerance={"abs": -1}), "abs and rel must be >= 0"),
        (lambda d: d.pop("groups"), "needs a 'parameters' section with 'groups'"),
    ],
)
def test_malformed_parameters_are_a_usage_error(change: Any, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        parameter_groups(with_parameters(change))


def test_certify_yaml_cannot_declare_groups_of_its_own() -> None:
    data = yaml.safe_load(PROFILE.data_file(PLAN_FILE).read_text(encoding="utf-8"))
    data["model"]["groups"] = {"conveyor": {"inquire": 0x4802, "reply": 0x4803, "fields": ["conveyor"]}}
    with pytest.raises(ValueError, match=r"groups belong to profile\.yaml's parameters"):
        _plan(PROFILE, data, GROUPS)


def test_a_rules_file_declaring_parameters_is_refused(tmp_path: Path) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(
        yaml.safe_dump(
            {
                "parameters": {"groups": {}},
                "rules": [
                    {
                        "id": "X",
                        "kind": "set-inquire",
                        "severity": "error",
                        "side": "controller",
                        "section": "s",
                        "description": "d",
                        "messages": ["0x4801", "0x4802", "0x4803", "0x4835", "0x4836"],
                        "params": {"groups": ["conveyor"]},
                    }
                ],
            }
        )
    )
    with pytest.raises(UsageError, match=r"parameter groups are the profile's data \(profile.yaml parameters\)"):
        RuleEngine(PROFILE, rules=str(rules))
    rules.write_text(rules.read_text().replace("parameters:\n  groups: {}\n", ""))
    assert [r.id for r in RuleEngine(PROFILE, rules=str(rules)).rules] == ["X"]  # the profile's groups


def test_the_workflow_rules_read_the_requests_of_the_group_they_name() -> None:
    rules: dict[str, Any] = {r.id: r for r in RuleEngine(PROFILE).rules}  # each rule kind has its own fields
    ranges, ident = GROUPS.groups["range"], GROUPS.groups["identification"]
    persist, sensor = rules["WF-POSITION-PERSIST"], rules["WF-SENSOR-IDENT"]
    assert (persist.write, persist.inquire, persist.reply, persist.field) == (0x4830, 0x4831, 0x4832, ranges.taught[0])
    assert (ranges.set, ranges.inquire, ranges.reply) == (0x4830, 0x4831, 0x4832)
    assert (
        (sensor.set, sensor.inquire, sensor.reply)
        == (ident.set, ident.inquire, ident.reply)
        == (0x4804, 0x4805, 0x4806)
    )


def test_a_rule_naming_no_parameter_group_is_a_usage_error(tmp_path: Path) -> None:
    rules = tmp_path / "rules.yaml"
    entry: dict[str, Any] = {
        "id": "X",
        "kind": "requires-setting",
        "severity": "warning",
        "side": "client",
        "section": "s",
    }
    entry |= {"description": "d", "messages": "all", "params": {"steps": [0x4818], "group": "sensorz"}}
    rules.write_text(yaml.safe_dump({"rules": [entry]}))
    with pytest.raises(UsageError, match="group must name one of the profile's parameter groups, got 'sensorz'"):
        RuleEngine(PROFILE, rules=str(rules))


def test_check_and_certify_read_the_workflows_from_the_profile_alone() -> None:
    """One declaration: the workflow rules and certify's plan take the profile's facts."""
    flows = workflows(PROFILE)
    rules: dict[str, Any] = {r.id: r for r in RuleEngine(PROFILE).rules}
    plan = load_plan(PROFILE)
    cal, calc = flows["calibration"], rules["WF-CALC-3POINTS"]
    assert (calc.calibrate, calc.clear, calc.cancel, calc.calculate, calc.result_reply, calc.point_field) == (
        cal["record"],
        cal["clear"],
        cal["cancel"],
        cal["calculate"],
        cal["result"],
        cal["field"],
    )
    assert calc.flags == dict(cal["points"]) == {p: f for f, p in plan.model.calibration.status.items()}
    model = plan.model.calibration
    assert (model.record, model.clear, model.cancel, model.calculate, model.field) == (
        cal["record"],
        cal["clear"],
        cal["cancel"],
        cal["calculate"],
        cal["field"],
    )
    teach, persist = flows["teach"], rules["WF-POSITION-PERSIST"]
    assert persist.axis == dict(teach["axis"]) == dict(plan.model.teach.coordinate)
    assert persist.teach == plan.model.teach.command == teach["teach"]
    assert persist.write == plan.model.teach.persist
    sensor, ident = flows["sensor_calibration"], rules["WF-SENSOR-IDENT"]
    assert ident.steps == frozenset(sensor["steps"]) <= plan.sensor_calibration
    assert plan.sensor_identification[2] == ident.value == sensor["value"]
    move, prior = flows["move_after_inquire"], rules["WF-MOVE-AFTER-INQUIRE"]
    assert plan.inquire_before_move == {prior.request: prior.prior} == {move["request"]: move["prior"]}
    # certify.yaml says nothing of them itself
    certify_yaml = yaml.safe_load(PROFILE.data_file("certify.yaml").read_text("utf-8"))
    assert not certify_yaml.get("model")
    assert set(certify_yaml["workflow"]) == {"also_under_sensor"}


def test_a_rule_naming_an_unknown_workflow_is_a_usage_error(tmp_path: Path) -> None:
    rules = tmp_path / "rules.yaml"
    entry: dict[str, Any] = {"id": "X", "kind": "requires-prior", "severity": "error", "side": "client"}
    entry |= {"section": "s", "description": "d", "messages": "all", "params": {"workflow": "dance"}}
    rules.write_text(yaml.safe_dump({"rules": [entry]}))
    with pytest.raises(UsageError, match=r"workflow: unknown workflow 'dance' \(profile rtl-22.07 has: calibration, "):
        RuleEngine(PROFILE, rules=str(rules))
    entry["params"] = {"workflow": "move_after_inquire", "prior": 0x4802}  # a rule's own value wins
    rules.write_text(yaml.safe_dump({"rules": [entry]}))
    rule: Any
    (rule,) = RuleEngine(PROFILE, rules=str(rules)).rules
    assert (rule.request, rule.prior) == (0x4837, 0x4802)
