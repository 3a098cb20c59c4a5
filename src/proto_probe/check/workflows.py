"""The workflows the spec names, as the profile declares them (profile.yaml ``workflows``).

Check's workflow rules and certify's model read the same facts: a rule names its workflow with
the ``workflow`` parameter and takes the keys its kind knows; certify's plan reads the entries
whole.  Read once per profile.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Final

from ..errors import UsageError
from ..protocol.catalog import Profile

_LOADED: Final[dict[tuple[str, str], Mapping[str, Mapping[str, Any]]]] = {}


def workflows(profile: Profile) -> Mapping[str, Mapping[str, Any]]:
    """The profile's ``workflows`` section: workflow name -> its facts (an empty mapping when the
    profile declares none); UsageError when it is malformed."""
    where = (profile.name, str(profile.folder))
    found = _LOADED.get(where)
    if found is None:
        data = profile.settings.get("workflows", {})
        if not isinstance(data, Mapping) or not all(isinstance(v, Mapping) for v in data.values()):
            raise UsageError(f"profile {profile.name!r}: workflows: expected a mapping of name -> facts")
        found = MappingProxyType({str(k): MappingProxyType(dict(v)) for k, v in data.items()})
        _LOADED[where] = found
    return found


def workflow(profile: Profile, name: str) -> Mapping[str, Any]:
    """One workflow's facts; ValueError naming the known ones when the profile has no ``name``."""
    known = workflows(profile)
    if name not in known:
        names = ", ".join(sorted(known)) or "none"
        raise ValueError(f"unknown workflow {name!r} (profile {profile.name} has: {names})")
    return known[name]
