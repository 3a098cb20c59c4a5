"""The domain of valid input: per request field, the values a controller can meaningfully hold.

A profile's ``domain.yaml`` (beside ``profile.yaml``) narrows its request schemas: encoder counts
whole and exact as JSON doubles, angles whose degree twin is finite, lengths and times in a
physical range, minimum below maximum where the spec names a pair.  A payload the schema accepts
may still lie outside the domain; the controller's reaction to it is undocumented (it may store,
clamp or ignore it), so certify sends such values only in its robustness tier and no rule judges
the state a set outside the domain left behind.

The one question other parts ask is `Domain.outside(command, payload)`: the `DomainIssue`s of a
request payload, empty when it is inside (or the command has no domain).  Values of the wrong
JSON type or fields left out are the schema's business and are not reported here.  A profile
without ``domain.yaml`` has an empty domain (its schemas are all there is).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import yaml

from ..errors import InputError, UsageError
from .catalog import Profile, hexword, load_profile
from .numeric import FieldPath, dotted, is_number, parse_path, render, replaced, value_at
from .resources import load_yaml

DOMAIN_FILE: Final = "domain.yaml"

_NUMERIC_KEYS: Final = frozenset({"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "integral", "degrees"})
_STRING_KEYS: Final = frozenset({"pattern", "maxLength"})
_FIELD_KEYS: Final = _NUMERIC_KEYS | _STRING_KEYS | {"what", "kind"}
_BOUNDS: Final = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum")


@dataclass(frozen=True, slots=True)
class DomainIssue:
    """One value outside the domain: where in the payload, and why a controller cannot hold it."""

    path: str  #: dotted, list indexes as numbers (``pos.3``), as `catalog.SchemaIssue` spells it
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}" if self.path else self.reason


def degrees_finite(rad: float) -> bool:
    """Whether both standard conversions of ``rad`` to degrees give a finite double."""
    try:
        return math.isfinite(rad * 180.0 / math.pi) and math.isfinite(math.degrees(rad))
    except OverflowError:  # an int beyond the double range
        return False


@dataclass(frozen=True, slots=True)
class FieldDomain:
    """What one field can hold (bounds inclusive unless exclusive)."""

    path: FieldPath
    json_type: str  #: the schema's type at the path: number | integer | string
    what: str = "a value"
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None
    integral: bool = False
    degrees: bool = False  #: a radian value with a degree twin that must be finite
    pattern: str | None = None
    max_length: int | None = None

    def issue(self, value: Any) -> str | None:
        """Why ``value`` is outside (None: inside, or not this field's JSON type)."""
        if self.json_type == "string":
            return self._string_issue(value) if isinstance(value, str) else None
        if not is_number(value):
            return None
        if isinstance(value, float) and not math.isfinite(value):
            return f"{render(value)} is not a finite number"
        if self.degrees and not degrees_finite(value):
            return f"{render(value)} rad has no finite degree twin (a JSON reply cannot carry it)"
        checks: tuple[tuple[float | None, Callable[[float], bool], str], ...] = (
            (self.minimum, lambda b: value >= b, "below the minimum"),
            (self.maximum, lambda b: value <= b, "above the maximum"),
            (self.exclusive_minimum, lambda b: value > b, "not above"),
            (self.exclusive_maximum, lambda b: value < b, "not below"),
        )
        for bound, ok, words in checks:
            if bound is not None and not ok(bound):
                return f"{render(value)} is {words} {render(bound)} for {self.what}"
        if self.integral and not float(value).is_integer():
            return f"{render(value)} is not a whole number, as {self.what} is"
        return None  # (the value is written only for an issue: most values are inside)

    def _string_issue(self, value: str) -> str | None:
        if self.max_length is not None and len(value) > self.max_length:
            return f"{value!r} is longer than {self.max_length} characters for {self.what}"
        if self.pattern is not None and re.fullmatch(self.pattern, value) is None:
            return f"{value!r} does not match {self.pattern} for {self.what}"
        return None

    def keywords(self) -> dict[str, Any]:
        """The JSON Schema keywords that narrow the field's schema to the domain (for generators)."""
        out: dict[str, Any] = {}
        for key, value in (
            ("minimum", self.minimum),
            ("maximum", self.maximum),
            ("exclusiveMinimum", self.exclusive_minimum),
            ("exclusiveMaximum", self.exclusive_maximum),
            ("pattern", self.pattern),
            ("maxLength", self.max_length),
        ):
            if value is not None:
                out[key] = value
        if self.integral and self.json_type == "number":
            out["multipleOf"] = 1
        return out

    def outside_values(self) -> list[tuple[Any, str]]:
        """A few values the schema allows and the domain does not, with what each breaks."""
        out: list[tuple[Any, str]] = []
        far = 2**70 if self.integral and self.json_type == "number" else 1e16
        if self.json_type == "integer":
            far = 2**63 - 1
        hi = self.maximum if self.maximum is not None else self.exclusive_maximum
        if hi is not None:
            just = (
                hi
                if self.maximum is None
                else (hi + 1 if self.json_type == "integer" or self.integral else math.nextafter(hi, math.inf))
            )
            out += [(just, f"just above the maximum {render(hi)}"), (max(far, 10 * abs(hi)), "far above the maximum")]
        lo = self.minimum if self.minimum is not None else self.exclusive_minimum
        if lo is not None:
            just = (
                lo
                if self.minimum is None
                else (lo - 1 if self.json_type == "integer" or self.integral else math.nextafter(lo, -math.inf))
            )
            out += [(just, f"just below the minimum {render(lo)}"), (-max(far, 10 * abs(lo)), "far below the minimum")]
        if self.integral and self.json_type == "number":
            base = 0 if lo is None or lo <= 0 else lo
            out.append((base + 0.5, "not a whole number"))
        if self.degrees:
            out.append((-1.5e308, "no finite degree twin"))
        if self.pattern is not None:
            out.append(("not a variable", f"not matching {self.pattern}"))
        return [(v, f"{dotted(self.path)} {why}") for v, why in out if self.issue(v) is not None]


@dataclass(frozen=True, slots=True)
class Order:
    """Fields whose values must not decrease (``strict``: must increase) in the order listed."""

    paths: tuple[FieldPath, ...]
    strict: bool = False

    def issue(self, payload: Any) -> DomainIssue | None:
        present = [(p, v) for p in self.paths if is_number(v := _lookup(payload, p))]
        for (pa, a), (pb, b) in itertools.pairwise(present):
            if a > b or (self.strict and a == b):
                relation = "below" if self.strict else "at most"
                return DomainIssue(dotted(pa), f"{render(a)} must be {relation} {dotted(pb)} ({render(b)})")
        return None


@dataclass(frozen=True)
class CommandDomain:
    command: int
    fields: Mapping[FieldPath, FieldDomain]
    ordered: tuple[Order, ...] = ()

    def outside(self, payload: Any) -> list[DomainIssue]:
        out = []
        for path, fd in self.fields.items():
            value = _lookup(payload, path)
            reason = None if value is _ABSENT else fd.issue(value)
            if reason is not None:
                out.append(DomainIssue(dotted(path), reason))
        out += [i for o in self.ordered if (i := o.issue(payload)) is not None]
        return out


@dataclass(frozen=True)
class Domain:
    """The domain of one profile's requests (commands it does not name are unrestricted)."""

    profile: Profile
    commands: Mapping[int, CommandDomain] = field(default_factory=dict)

    def __contains__(self, command: object) -> bool:
        return command in self.commands

    def outside(self, command: int, payload: Any) -> list[DomainIssue]:
        """Every value of a request payload outside the domain ([]: inside)."""
        cd = self.commands.get(command)
        return [] if cd is None else cd.outside(payload)

    def inside(self, command: int, payload: Any) -> bool:
        return not self.outside(command, payload)

    def narrowed(self, command: int, schema: Mapping[str, Any]) -> dict[str, Any]:
        """A copy of the command's schema with the domain's bounds in it (what valid mode draws from)."""
        out = copy.deepcopy(dict(schema))
        cd = self.commands.get(command)
        for path, fd in cd.fields.items() if cd is not None else ():
            node = _subschema(out, path)
            if node is not None:
                node.update(fd.keywords())
        return out

    def arrange(self, command: int, payload: Any) -> Any:
        """``payload`` with each ordered chain's values sorted (a generator's draw made orderly)."""
        cd = self.commands.get(command)
        if cd is None or not cd.ordered:
            return payload
        out = copy.deepcopy(payload)
        for order in cd.ordered:
            present = [p for p in order.paths if is_number(_lookup(out, p))]
            values = sorted(_lookup(out, p) for p in present)
            for p, v in zip(present, values, strict=True):
                out = replaced(out, p, v)
        return out

    def breaches(self, command: int, payload: Any) -> Iterator[tuple[Any, str]]:
        """Copies of an inside ``payload`` with one value (or one ordered pair) outside the domain,
        each still valid against the command's schema, with what it breaks."""
        cd = self.commands.get(command)
        if cd is None:
            return
        spec = self.profile.messages[command]
        for out, what in self._breaches(cd, payload):
            if spec.validate(out) == []:
                yield out, what

    def _breaches(self, cd: CommandDomain, payload: Any) -> Iterator[tuple[Any, str]]:
        for path, fd in cd.fields.items():
            if _lookup(payload, path) is _ABSENT:
                continue
            for value, what in fd.outside_values():
                yield replaced(copy.deepcopy(payload), path, value), what
        for order in cd.ordered:
            first, last = order.paths[0], order.paths[-1]
            a, b = _lookup(payload, first), _lookup(payload, last)
            if is_number(a) and is_number(b) and a != b:
                out = replaced(replaced(copy.deepcopy(payload), first, b), last, a)
                yield out, f"{dotted(first)} above {dotted(last)}"


_ABSENT: Final[Any] = object()


def _lookup(doc: Any, path: FieldPath) -> Any:
    """The member at ``path``, `_ABSENT` where there is none (None is a value)."""
    return value_at(doc, path, _ABSENT)


def _subschema(schema: Any, path: FieldPath) -> dict[str, Any] | None:
    """The (mutable) schema of the value at ``path``: properties by name, prefixItems or items by index."""
    node = schema
    for p in path:
        if not isinstance(node, dict):
            return None
        if isinstance(p, int):
            prefix = node.get("prefixItems", [])
            node = prefix[p] if p < len(prefix) else node.get("items")
        else:
            node = node.get("properties", {}).get(p)
    return node if isinstance(node, dict) else None


# -- loading ------------------------------------------------------------------------------------


def load_domain(profile: Profile | str) -> Domain:
    """The domain of a profile (empty without ``domain.yaml``); UsageError when it is malformed."""
    if isinstance(profile, str):
        profile = load_profile(profile)
    key = (profile.name, str(profile.folder))
    found = _LOADED.get(key)
    if found is None:
        found = _LOADED[key] = _load(profile)
    return found


_LOADED: dict[tuple[str, str], Domain] = {}


def _load(profile: Profile) -> Domain:
    path = profile.data_file(DOMAIN_FILE)
    if not path.is_file():
        return Domain(profile)
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise UsageError(f"{path}: cannot read the domain: {exc}") from exc
    try:
        return parse_domain(data, profile)
    except DomainConfigError as exc:
        raise UsageError(f"{path}: {exc}") from None


class DomainConfigError(InputError, ValueError):
    """A domain file that does not fit its profile (unknown command, path or key): an input error."""


def parse_domain(data: Any, profile: Profile) -> Domain:
    """A `Domain` from a parsed domain file; every command and path is checked against the schemas."""
    if not isinstance(data, Mapping) or set(data) - {"kinds", "requests"}:
        raise DomainConfigError("expected a mapping with 'kinds' and 'requests'")
    kinds = data.get("kinds") or {}
    if not isinstance(kinds, Mapping):
        raise DomainConfigError("'kinds' must map names to field domains")
    commands: dict[int, CommandDomain] = {}
    for word, entry in (data.get("requests") or {}).items():
        command = _command(word, profile)
        where = hexword(command)
        if not isinstance(entry, Mapping) or set(entry) - {"fields", "ordered"}:
            raise DomainConfigError(f"{where}: expected 'fields' and 'ordered'")
        spec = profile.messages[command]
        fields = {}
        for text, value in (entry.get("fields") or {}).items():
            p = parse_path(text)
            fields[p] = _field(p, value, kinds, spec.schema, f"{where} {text}")
        orders = []
        for o in entry.get("ordered") or ():
            if not isinstance(o, Mapping) or set(o) - {"fields", "strict"} or len(o.get("fields") or ()) < 2:
                raise DomainConfigError(f"{where} ordered: expected {{fields: [a, b, ...], strict: bool}}, got {o!r}")
            paths = tuple(parse_path(t) for t in o["fields"])
            for p, t in zip(paths, o["fields"], strict=True):
                if _json_type(spec.schema, p, f"{where} ordered {t}") not in ("number", "integer"):
                    raise DomainConfigError(f"{where} ordered {t}: not a number field")
            orders.append(Order(paths, bool(o.get("strict", False))))
        commands[command] = CommandDomain(command, fields, tuple(orders))
    return Domain(profile, commands)


def _command(word: Any, profile: Profile) -> int:
    try:
        command = int(word) if isinstance(word, int) else int(str(word), 16)
    except ValueError:
        raise DomainConfigError(f"{word!r} is not a command word") from None
    spec = profile.get(command)
    if spec is None or spec.kind != "request":
        raise DomainConfigError(f"{hexword(command)} is not a request of profile {profile.name}")
    return command


def _json_type(schema: Mapping[str, Any], path: FieldPath, where: str) -> str:
    node = _subschema(copy.deepcopy(dict(schema)), path)
    if node is None:
        raise DomainConfigError(f"{where}: no such field in the schema")
    t = node.get("type")
    if t not in ("number", "integer", "string"):
        raise DomainConfigError(f"{where}: a field of type {t!r}; a domain narrows numbers and strings")
    return str(t)


def _field(path: FieldPath, value: Any, kinds: Mapping[str, Any], schema: Mapping[str, Any], where: str) -> FieldDomain:
    entry: dict[str, Any] = {}
    if isinstance(value, str):
        value = {"kind": value}
    if not isinstance(value, Mapping):
        raise DomainConfigError(f"{where}: expected a kind name or a mapping, got {value!r}")
    if "kind" in value:
        base = kinds.get(value["kind"])
        if not isinstance(base, Mapping):
            raise DomainConfigError(f"{where}: unknown kind {value['kind']!r}")
        entry.update(base)
    entry.update({k: v for k, v in value.items() if k != "kind"})
    unknown = sorted(set(entry) - _FIELD_KEYS)
    if unknown:
        raise DomainConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")
    json_type = _json_type(schema, path, where)
    wrong = sorted(set(entry) & (_STRING_KEYS if json_type != "string" else _NUMERIC_KEYS))
    if wrong:
        raise DomainConfigError(f"{where}: key(s) {', '.join(wrong)} do not apply to a {json_type}")
    for key in _BOUNDS:
        if key in entry and not is_number(entry[key]):
            raise DomainConfigError(f"{where}: {key} must be a number, got {entry[key]!r}")
    lo = entry.get("minimum", entry.get("exclusiveMinimum"))
    hi = entry.get("maximum", entry.get("exclusiveMaximum"))
    if lo is not None and hi is not None and lo >= hi:
        raise DomainConfigError(f"{where}: empty range [{lo}, {hi}]")
    if "pattern" in entry:
        try:
            re.compile(str(entry["pattern"]))
        except re.error as exc:
            raise DomainConfigError(f"{where}: bad pattern: {exc}") from None
    return FieldDomain(
        path,
        json_type,
        str(entry.get("what", "a value")),
        entry.get("minimum"),
        entry.get("maximum"),
        entry.get("exclusiveMinimum"),
        entry.get("exclusiveMaximum"),
        bool(entry.get("integral", False)),
        bool(entry.get("degrees", False)),
        entry.get("pattern"),
        None if entry.get("maxLength") is None else int(entry["maxLength"]),
    )


def issues_text(issues: Sequence[DomainIssue]) -> str:
    """Issues in one line (for messages and observations)."""
    return "; ".join(str(i) for i in issues)
