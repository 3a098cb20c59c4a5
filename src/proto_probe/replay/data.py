"""The replay data of a profile (``conformance/<profile>/replay.yaml``): rules and masks (pure).

Masks say which reply fields are live (filled from the controller's clock, encoder or belt, so
they differ between any two runs): the file's ``live`` list per reply command word, plus the
live and taught fields of profile.yaml's parameter groups (one source for what check already masks).
``derived`` fields are masked only while their group's last change came from a command that
computes them from live samples (0x4822's sensor position).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import Any, Final

import yaml

from ..check.findings import SIDES, Severity, Side
from ..check.parameters import ParameterGroups, parameter_groups
from ..errors import UsageError
from ..protocol.catalog import Profile, load_profile
from ..protocol.numeric import FieldPath, Tolerance, read_path
from ..protocol.resources import load_yaml

REPLAY_FILE: Final = "replay.yaml"
DIFF_RULE: Final = "REPLAY-DIFF"
CONN_RULE: Final = "REPLAY-CONN"


@dataclass(frozen=True, slots=True)
class ReplayRule:
    """One of replay's own rules, as the renderers show it (`report.RuleInfo`)."""

    id: str
    severity: Severity
    section: str
    description: str
    side: Side = field(kw_only=True)


@dataclass(frozen=True, slots=True)
class Derived:
    """Reply fields computed from live samples by ``after``; stored again after ``reset_by``."""

    reply: int
    fields: tuple[FieldPath, ...]
    after: frozenset[int]
    reset_by: frozenset[int]


@dataclass(frozen=True, slots=True)
class ReplayData:
    profile: Profile
    rules: tuple[ReplayRule, ...]
    live: dict[int, tuple[FieldPath, ...]]  #: reply command word -> masked paths
    derived: tuple[Derived, ...]
    tolerance: Tolerance  #: profile.yaml parameters.tolerance: of stored numbers
    #: fields taken from the robot's pose: masked only with ``--mask-poses``
    pose_live: dict[int, tuple[FieldPath, ...]] = field(default_factory=dict)
    pose_derived: tuple[Derived, ...] = ()
    #: profile.yaml parameters.copy: (command, source field, destination field), or None
    copy: tuple[int, str, str] | None = None

    def rule(self, rule_id: str) -> ReplayRule:
        return next(r for r in self.rules if r.id == rule_id)


def load_replay_data(profile: Profile) -> ReplayData:
    """The replay data of ``profile``; UsageError when missing or malformed."""
    return _load(profile.name)


@cache
def _load(name: str) -> ReplayData:
    profile = load_profile(name)
    path = profile.data_file(REPLAY_FILE)
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
        return _parse(profile, data, parameter_groups(profile).parameters())
    except OSError as exc:
        raise UsageError(f"profile {name!r} has no replay data ({path}): {exc.strerror or exc}") from None
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"replay data of {name!r} is malformed ({path}): {exc}") from None


def _parse(profile: Profile, data: dict[str, Any], groups: ParameterGroups) -> ReplayData:
    rules = []
    for r in data["rules"]:
        if r["severity"] not in ("error", "warning") or r.get("side") not in SIDES:
            raise ValueError(f"rule {r['id']}: severity must be error or warning, side controller or client")
        rules.append(ReplayRule(r["id"], r["severity"], r["section"], r["description"], side=r["side"]))
    live = _live(profile, data.get("live"))
    for group in groups.groups.values():  # what check masks: live values and taught poses
        entry = live.setdefault(group.reply, [])
        for path in (*group.live, *group.taught):
            if path not in entry:
                entry.append(path)
    pose = data.get("pose") or {}
    return ReplayData(
        profile,
        tuple(rules),
        {k: tuple(v) for k, v in live.items()},
        _derived(profile, data.get("derived")),
        groups.tolerance,
        {k: tuple(v) for k, v in _live(profile, pose.get("live")).items()},
        _derived(profile, pose.get("derived")),
        None if groups.copy is None else (groups.copy.command, groups.copy.src, groups.copy.dst),
    )


def _live(profile: Profile, data: Any) -> dict[int, list[FieldPath]]:
    live: dict[int, list[FieldPath]] = {}
    for command, paths in (data or {}).items():
        live.setdefault(_known(profile, command), []).extend(read_path(p) for p in paths)
    return live


def _derived(profile: Profile, data: Any) -> tuple[Derived, ...]:
    return tuple(
        Derived(
            _known(profile, d["reply"]),
            tuple(read_path(p) for p in d["fields"]),
            frozenset(_known(profile, c) for c in d["after"]),
            frozenset(_known(profile, c) for c in d.get("reset_by") or ()),
        )
        for d in data or ()
    )


def _known(profile: Profile, command: Any) -> int:
    if not isinstance(command, int) or command not in profile.messages:
        raise ValueError(f"unknown command word {command!r}")
    return command
