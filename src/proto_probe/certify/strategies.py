"""Hypothesis strategies compiled from the catalog's JSON Schemas (the subset the catalog uses).

``from_schema(schema)`` turns a schema into a strategy of values that validate against it;
``invalid_from_schema(schema)`` one of values that break exactly one of its constraints (one
instance location fails, e.g. one property out of range), for the certifier's robustness phase:
only constraints a request must get right (a documented field left out or an undocumented one
added is a deviation the spec does not forbid, not invalid input).

Supported keywords: ``type`` (a name or a list), ``enum``, ``const``, ``minimum``, ``maximum``,
``exclusiveMinimum``, ``exclusiveMaximum``, ``multipleOf`` (whole multiples), ``pattern``,
``maxLength``, ``properties``, ``required``, ``additionalProperties``, ``prefixItems``, ``items``,
``minItems``, ``maxItems``, ``anyOf`` and ``oneOf``, and conditional fields (``allOf`` of
``if``/``then``/``else`` whose branches only name ``required`` fields: generated values carry
them all, as the spec's examples do); annotations (``title``, ``description``, ``examples``,
...) are ignored.  Any other keyword raises `UnsupportedSchema`, so a profile that needs more
fails loudly, not silently.

Values are JSON-ready: integers within int64, floats finite, strings UTF-8 encodable, objects
with their properties in schema order (the order the certifier sends them in).  Everything
shrinks towards simple values: 0, 0.0, False, the first enum member, the lower bound.  A bounded
number also takes its edges (the bounds themselves, 0) and integral values spelled as floats
(5.0), as JSON writers do.

``within_domain(domain, command, schema)`` is the certifier's valid mode: schema ∩ the profile's
domain of valid input (`domain.Domain`), edges included.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, Final

from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from ..errors import InputError
from ..protocol.domain import Domain
from ..protocol.numeric import FieldPath, dotted, replaced, value_at

INT64_MIN: Final = -(2**63)
INT64_MAX: Final = 2**63 - 1
MAX_STRING: Final = 24  #: longest generated string (no catalog string has a documented limit)
MAX_EXTRA_ITEMS: Final = 4  #: items generated beyond prefixItems when an array's length is open

ANNOTATIONS: Final = frozenset(
    {"$schema", "$id", "$comment", "title", "description", "examples", "default", "deprecated", "readOnly", "writeOnly"}
)
SUPPORTED: Final = ANNOTATIONS | {
    "type",
    "enum",
    "const",
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "exclusiveMaximum",
    "multipleOf",
    "pattern",
    "maxLength",
    "properties",
    "required",
    "additionalProperties",
    "prefixItems",
    "items",
    "minItems",
    "maxItems",
    "anyOf",
    "oneOf",
}
JSON_TYPES: Final = ("null", "boolean", "integer", "number", "string", "array", "object")


class UnsupportedSchema(InputError, ValueError):
    """The schema uses a keyword (or a combination) this compiler does not handle: an input error
    (a profile certify cannot draw requests for)."""


def _check(schema: Mapping[str, Any], where: FieldPath) -> None:
    unknown = sorted(set(schema) - SUPPORTED)
    if unknown:
        raise UnsupportedSchema(f"{dotted(where) or '(root)'}: unsupported keyword(s) {', '.join(unknown)}")


def _types(schema: Mapping[str, Any]) -> list[str]:
    t = schema.get("type")
    if t is None:
        return list(JSON_TYPES)
    return [t] if isinstance(t, str) else list(t)


# -- valid values -------------------------------------------------------------------------------


def from_schema(schema: Mapping[str, Any] | bool, where: FieldPath = ()) -> st.SearchStrategy[Any]:
    """A strategy of values that validate against ``schema``."""
    if schema is True:
        return json_values()
    if schema is False:
        return st.nothing()
    schema = _unconditional(schema)
    _check(schema, where)
    if "const" in schema:
        return st.just(schema["const"])
    if "enum" in schema:
        return st.sampled_from(list(schema["enum"]))
    for key in ("anyOf", "oneOf"):
        if key in schema:
            return _alternatives(schema, key, where)
    return st.one_of([_typed(schema, t, where) for t in _types(schema)])


def _unconditional(schema: Mapping[str, Any]) -> Mapping[str, Any]:
    """A schema whose conditional fields (``allOf`` of ``if``/``then``/``else`` naming only
    ``required`` fields) are all required: every value of it satisfies the conditions.  Any other
    ``allOf`` is left for `_check` to refuse."""
    members = schema.get("allOf")
    if not isinstance(members, list) or not all(_conditional(m) for m in members):
        return schema
    required = list(schema.get("required", ()))
    for m in members:
        for branch in ("then", "else"):
            required += [name for name in m.get(branch, {}).get("required", ()) if name not in required]
    return {**{k: v for k, v in schema.items() if k != "allOf"}, "required": required}


def _conditional(member: Any) -> bool:
    return (
        isinstance(member, Mapping)
        and set(member) <= {"if", "then", "else"}
        and "if" in member
        and all(
            isinstance(member.get(b, {}), Mapping) and set(member.get(b, {})) <= {"required"} for b in ("then", "else")
        )
    )


def _alternatives(schema: Mapping[str, Any], key: str, where: FieldPath) -> st.SearchStrategy[Any]:
    rest = {k: v for k, v in schema.items() if k != key}
    branches = [{**rest, **branch} for branch in schema[key]]
    strategy = st.one_of([from_schema(b, where) for b in branches])
    if key == "oneOf":
        validators = [Draft202012Validator(b) for b in schema[key]]
        return strategy.filter(lambda v: sum(val.is_valid(v) for val in validators) == 1)
    return strategy


def _typed(schema: Mapping[str, Any], t: str, where: FieldPath) -> st.SearchStrategy[Any]:
    if t == "null":
        return st.none()
    if t == "boolean":
        return st.booleans()
    if t == "integer":
        if "multipleOf" in schema:
            return _multiples(schema, as_floats=False)
        lo, hi = integer_bounds(schema)
        return st.one_of(st.integers(lo, hi), *_edges(schema, lo, hi))
    if t == "number":
        return _numbers(schema)
    if t == "string":
        return _strings(schema)
    if t == "array":
        return _arrays(schema, where)
    if t == "object":
        return _objects(schema, where)
    raise UnsupportedSchema(f"{dotted(where) or '(root)'}: unknown type {t!r}")


def integer_bounds(schema: Mapping[str, Any]) -> tuple[int, int]:
    """The inclusive integer range a schema allows, clipped to int64."""
    lo, hi = INT64_MIN, INT64_MAX
    if "minimum" in schema:
        lo = max(lo, math.ceil(schema["minimum"]))
    if "exclusiveMinimum" in schema:
        lo = max(lo, math.floor(schema["exclusiveMinimum"]) + 1)
    if "maximum" in schema:
        hi = min(hi, math.floor(schema["maximum"]))
    if "exclusiveMaximum" in schema:
        hi = min(hi, math.ceil(schema["exclusiveMaximum"]) - 1)
    if lo > hi:
        raise UnsupportedSchema(f"empty integer range [{lo}, {hi}]")
    return lo, hi


def _numbers(schema: Mapping[str, Any]) -> st.SearchStrategy[Any]:
    if "multipleOf" in schema:
        return _multiples(schema, as_floats=True)
    lo = schema.get("minimum", schema.get("exclusiveMinimum"))
    hi = schema.get("maximum", schema.get("exclusiveMaximum"))
    floats = st.floats(
        lo,
        hi,
        allow_nan=False,
        allow_infinity=False,
        exclude_min="exclusiveMinimum" in schema,
        exclude_max="exclusiveMaximum" in schema,
    )
    # JSON numbers are written with or without a fraction (the spec's own examples mix 66 and 10.0)
    try:
        ilo, ihi = integer_bounds(schema)
    except UnsupportedSchema:
        return st.one_of(floats, *_edges(schema, None, None))
    ints = st.integers(ilo, ihi)
    return st.one_of(floats, ints, ints.map(float), *_edges(schema, None, None))


def _edges(schema: Mapping[str, Any], lo: int | None, hi: int | None) -> list[st.SearchStrategy[Any]]:
    """The edges of a bounded number: its inclusive bounds and 0 when inside, as int and float
    spellings for a number (a strategy list: empty when the schema has no bound)."""
    low = schema.get("minimum") if lo is None else lo
    high = schema.get("maximum") if hi is None else hi
    if "minimum" not in schema and "maximum" not in schema and lo is None and hi is None:
        return []
    values = [v for v in (low, high) if v is not None]
    if (
        (low is None or low <= 0)
        and (high is None or high >= 0)
        and schema.get("exclusiveMinimum", -math.inf) < 0 < schema.get("exclusiveMaximum", math.inf)
    ):
        values.append(0)
    if "integer" not in _types(schema):
        values += [float(v) for v in values if float(v) == v]
    unique = list(dict.fromkeys((type(v), v) for v in values))
    return [st.sampled_from([v for _, v in unique])] if unique else []


def _multiples(schema: Mapping[str, Any], *, as_floats: bool) -> st.SearchStrategy[Any]:
    """Whole multiples of ``multipleOf`` within the bounds (a domain's integral numbers), written
    as integers and, for a number, as floats too (5.0) where the float is exact."""
    m = schema["multipleOf"]
    if not isinstance(m, int) or isinstance(m, bool) or m < 1:
        raise UnsupportedSchema(f"multipleOf {m!r}: only whole multiples are supported")
    lo, hi = integer_bounds(schema)
    klo, khi = -(-lo // m), hi // m
    if klo > khi:
        raise UnsupportedSchema(f"no multiple of {m} in [{lo}, {hi}]")
    ints = st.integers(klo, khi).map(lambda k: k * m)
    edges = [k * m for k in (klo, khi, 0) if klo <= k <= khi]
    if not as_floats:
        return st.one_of(ints, st.sampled_from(edges))
    exact = [float(v) for v in edges if float(v) == v]
    return st.one_of(ints, ints.filter(lambda v: float(v) == v).map(float), st.sampled_from(edges + exact))


def _strings(schema: Mapping[str, Any]) -> st.SearchStrategy[str]:
    longest = min(MAX_STRING, int(schema.get("maxLength", MAX_STRING)))
    if "pattern" in schema:
        return st.from_regex(str(schema["pattern"]), fullmatch=True).filter(lambda s: len(s) <= longest)
    return st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=longest)


def _arrays(schema: Mapping[str, Any], where: FieldPath) -> st.SearchStrategy[list[Any]]:
    prefix = list(schema.get("prefixItems", []))
    items = schema.get("items", True)
    lo = int(schema.get("minItems", 0))
    open_end = len(prefix) if items is False else max(lo, len(prefix)) + MAX_EXTRA_ITEMS
    hi = min(int(schema.get("maxItems", open_end)), open_end)
    if lo > hi:
        raise UnsupportedSchema(f"{dotted(where) or '(root)'}: no array length fits [{lo}, {hi}]")
    elements = [from_schema(s, (*where, i)) for i, s in enumerate(prefix)]
    rest = from_schema(items, (*where, len(prefix)))

    def of_length(n: int) -> st.SearchStrategy[list[Any]]:
        parts = elements[:n] + [rest] * max(0, n - len(elements))
        return st.tuples(*parts).map(list)

    return st.integers(lo, hi).flatmap(of_length)


def _objects(schema: Mapping[str, Any], where: FieldPath) -> st.SearchStrategy[dict[str, Any]]:
    props: Mapping[str, Any] = schema.get("properties", {})
    required = [k for k in props if k in set(schema.get("required", ()))]
    missing = set(schema.get("required", ())) - set(props)
    if missing:
        raise UnsupportedSchema(f"{dotted(where) or '(root)'}: required but not described: {sorted(missing)}")
    order = {k: i for i, k in enumerate(props)}
    base = st.fixed_dictionaries(
        {k: from_schema(props[k], (*where, k)) for k in required},
        optional={k: from_schema(v, (*where, k)) for k, v in props.items() if k not in required},
    )
    # generated objects carry only documented properties, even where the schema is open
    return base.map(lambda d: {k: d[k] for k in sorted(d, key=order.__getitem__)})


def json_values() -> st.SearchStrategy[Any]:
    """Any small JSON value."""
    scalars = (
        st.none()
        | st.booleans()
        | st.integers(INT64_MIN, INT64_MAX)
        | st.floats(allow_nan=False, allow_infinity=False)
        | st.text(max_size=8)
    )
    return st.recursive(
        scalars,
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
        max_leaves=6,
    )


def pinned(schema: Mapping[str, Any], pins: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
    """A copy of an object schema whose top-level properties named in ``pins`` may only take
    the given values (the certifier's robot and conveyor ids)."""
    props = dict(schema.get("properties", {}))
    for name, values in pins.items():
        if name in props:
            props[name] = {"enum": list(values)}
    return {**schema, "properties": props}


def within_domain(domain: Domain, command: int, schema: Mapping[str, Any]) -> st.SearchStrategy[Any]:
    """Values valid against ``schema`` and inside ``domain`` for ``command``: the certifier's valid
    mode, the domain's edges (its bounds, 0, integral floats) included."""
    return (
        from_schema(domain.narrowed(command, schema))
        .map(partial(domain.arrange, command))
        .filter(partial(domain.inside, command))
    )


# -- invalid values -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Violation:
    """The one constraint an invalid value breaks: where, which keyword, and how."""

    path: FieldPath  #: the instance location that fails
    keyword: str  #: type | enum | minimum | maximum | minItems | maxItems
    detail: str

    def __str__(self) -> str:
        return f"{dotted(self.path) or '(root)'}: {self.detail}"


@dataclass(frozen=True)
class Site:
    """One way to break a schema: replace the value at ``path``."""

    violation: Violation
    #: the valid value found at ``path`` -> a strategy of the broken replacement
    breaker: Callable[[Any], st.SearchStrategy[Any]]


_DROP: Final = object()


def invalid_from_schema(
    schema: Mapping[str, Any], protected: Collection[str] = ()
) -> st.SearchStrategy[tuple[Any, Violation]]:
    """Values that break exactly one instance location of ``schema``, with what they break.

    Top-level properties named in ``protected`` are never broken nor dropped (the certifier's
    robot and conveyor ids: an invalid request still names only the ids it was given).
    """
    sites = mutation_sites(schema, protected)
    if not sites:
        return st.nothing()
    valid = from_schema(schema)
    return st.sampled_from(sites).flatmap(lambda site: broken_at(site, valid))


def broken_at(site: Site, valid: st.SearchStrategy[Any]) -> st.SearchStrategy[tuple[Any, Violation]]:
    """Values of ``valid`` broken at one site (one of `mutation_sites`)."""
    return valid.flatmap(lambda doc: _broken(doc, site))


def _broken(doc: Any, site: Site) -> st.SearchStrategy[tuple[Any, Violation]]:
    path = site.violation.path
    target = value_at(doc, path, _DROP)
    if target is _DROP:  # an optional branch the valid value left out
        return st.nothing()
    return site.breaker(target).map(lambda bad: (replaced(doc, path, bad), site.violation))


def mutation_sites(schema: Mapping[str, Any], protected: Collection[str] = ()) -> list[Site]:
    """Every single-location way to break ``schema`` (in schema order, simplest first)."""
    sites: list[Site] = []
    _collect(schema, (), frozenset(protected), sites)
    return sites


def _collect(schema: Mapping[str, Any] | bool, path: FieldPath, protected: frozenset[str], out: list[Site]) -> None:
    if isinstance(schema, bool):
        return
    types = _types(schema)
    if "enum" in schema or "const" in schema:
        allowed = list(schema["enum"]) if "enum" in schema else [schema["const"]]
        if len(types) == 1 and types[0] in ("integer", "number"):
            out.append(Site(Violation(path, "enum", f"not one of {allowed}"), partial(_not_in, allowed)))
        return
    if len(types) == 1 and (path or not protected):  # a whole-payload swap would drop the ids
        out.append(Site(Violation(path, "type", f"not of type {types[0]}"), partial(_wrong_type, types[0])))
    if types == ["integer"]:
        lo, hi = integer_bounds(schema)
        if lo > INT64_MIN:
            out.append(
                Site(Violation(path, "minimum", f"below the minimum {lo}"), partial(_int_range, INT64_MIN, lo - 1))
            )
        if hi < INT64_MAX:
            out.append(
                Site(Violation(path, "maximum", f"above the maximum {hi}"), partial(_int_range, hi + 1, INT64_MAX))
            )
    if types == ["object"]:
        _collect_object(schema, path, protected, out)
    if types == ["array"]:
        _collect_array(schema, path, protected, out)


def _collect_object(schema: Mapping[str, Any], path: FieldPath, protected: frozenset[str], out: list[Site]) -> None:
    props: Mapping[str, Any] = schema.get("properties", {})
    guarded = protected if not path else frozenset()
    # a documented field left out and an undocumented one added are deviations, not invalid input
    for name in props:
        if name not in guarded:
            _collect(props[name], (*path, name), protected, out)


def _collect_array(schema: Mapping[str, Any], path: FieldPath, protected: frozenset[str], out: list[Site]) -> None:
    prefix = list(schema.get("prefixItems", []))
    lo = int(schema.get("minItems", 0))
    if lo > 0:
        out.append(Site(Violation(path, "minItems", f"fewer than {lo} items"), partial(_shorter, lo)))
    if "maxItems" in schema:
        hi = int(schema["maxItems"])
        items = schema.get("items", True)
        filler = from_schema(prefix[-1] if items is False and prefix else items)
        out.append(Site(Violation(path, "maxItems", f"more than {hi} items"), partial(_longer, hi, filler)))
    for i, element in enumerate(prefix):
        _collect(element, (*path, i), protected, out)


# the breakers: (parameters..., the valid value at the site) -> strategy of its broken replacement


def _not_in(allowed: list[Any], _value: Any) -> st.SearchStrategy[Any]:
    return st.integers(INT64_MIN, INT64_MAX).filter(lambda x: x not in allowed)


def _int_range(lo: int, hi: int, _value: Any) -> st.SearchStrategy[Any]:
    return st.integers(lo, hi)


def _shorter(lo: int, value: list[Any]) -> st.SearchStrategy[Any]:
    return st.integers(0, lo - 1).map(lambda n: value[:n])


def _longer(hi: int, filler: st.SearchStrategy[Any], value: list[Any]) -> st.SearchStrategy[Any]:
    need = hi + 1 - len(value)
    return st.lists(filler, min_size=need, max_size=need + 1).map(lambda extra: value + extra)


def _wrong_type(t: str, _value: Any = None) -> st.SearchStrategy[Any]:
    """A JSON value of some other type than ``t`` (the kinds lenient parsers get wrong first)."""
    if t == "integer":
        # 1.5 is a number but no integer; "7" is what a sloppy client sends
        return st.sampled_from(["7", None, True, 1.5, [], {}])
    if t == "number":
        return st.sampled_from(["7.5", None, True, [], {}])
    if t == "boolean":
        return st.sampled_from([0, 1, "true", None])
    if t == "string":
        return st.sampled_from([0, None, True, []])
    if t == "array":
        return st.sampled_from([{}, 0, "[]", None])
    if t == "object":
        return st.sampled_from([[], 0, "{}", None])
    return st.sampled_from([0, "x"])  # null
