"""The one numeric comparison policy of check and certify (pure: no IO).

Every judgement of "does the controller hold / say the same value" goes through here: check's
state rules (check/parameters.py, check/kinds/state.py), certify's expected-state model
(certify/expected.py) and certify's scenario expectations.  The policy:

- **JSON equality** (JSON Schema 2020-12): an integral ``8`` equals ``8.0``, in objects, lists
  and enums alike (`same`, `member`); a boolean is never a number (``true`` is not ``1``);
  ``null``, strings and booleans equal only themselves.
- **Stored numbers** compare within the profile's `Tolerance`, relative to their magnitude:
  ``|a - b| <= max(abs, rel * max(|a|, |b|))``.  Exact where it matters: integers of any size
  compare without rounding, ``1e300`` and ``1e-300`` without overflow or underflow; an infinity
  equals only the same infinity; NaN (not JSON, but Python's json reads it) equals only NaN
  and never raises.
- **A state comparison** (`differences`) judges only the values both sides have with comparable
  JSON types.  A field missing from the reply, or of another type than expected, is the schema
  rules' finding (REPLY-SCHEMA, and the reply is then not judged at all); reporting it again
  here would count one defect twice, and a partial set asserts only the fields it carried.
- **Radian/degree twins** (`degrees_agree`): the degree value agrees with the radian value by
  either standard conversion (``x * 180 / pi`` or ``math.degrees(x)``, which differ in the last
  bits), relative to magnitude; small angles also modulo 360 degrees within the absolute angle
  tolerance; beyond `MODULO_LIMIT` degrees (where doubles are spaced too far apart for a
  remainder of 360 to mean anything) relatively only.  When the radian value is so large that a
  standard conversion overflows, an infinite (or saturated) degree twin of the same sign agrees:
  no JSON number could have said better.
- **Rendering** (`render`): values as JSON spells them (``true``, ``null``, ``"text"``), floats
  in their shortest round-trip form, so a message shows every digit of the difference it names.
- **Identifiers** (`as_int`): an integral float (``1.0``) is the integer 1 wherever robot,
  conveyor, point or type numbers are read; a boolean is never one.
- **Field paths** (`FieldPath`): where a value sits in a payload, object keys and list indexes
  (``('pos', 3)``), read from data as ``pos.3`` (`parse_path`), shown as ``pos[3]`` in a
  difference (`format_path`) and as ``pos.3`` where schema issues spell paths (`dotted`);
  looked up, replaced and removed by `value_at`, `replaced` and `without_paths`.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Final, Literal

#: where a value sits in a JSON document: object keys and list indexes, ``('pos', 3)``
FieldPath = tuple[str | int, ...]
JsonType = Literal["null", "boolean", "number", "string", "array", "object", "other"]

#: beyond this many degrees, angles compare relatively only (doubles there are spaced > 0.1 deg)
MODULO_LIMIT: Final = 1e15
#: a radian value above this converts to an infinite degree value by ``x * 180 / pi``
OVERFLOW_RAD: Final = sys.float_info.max / 180.0
#: a rendered value is cut after this many characters
RENDER_LIMIT: Final = 200
#: integers with more bits than this are not spelled out (Python refuses > 4300 digits)
_INT_BITS_SHOWN: Final = 4000


@dataclass(frozen=True, slots=True)
class Tolerance:
    """How far two numbers may lie apart and still be the same stored value."""

    abs: float = 1e-6
    rel: float = 1e-6

    def close(self, a: int | float, b: int | float) -> bool:
        """``|a - b| <= max(abs, rel * max(|a|, |b|))``, exact for integers, safe for inf and NaN."""
        if a == b:  # int == float is exact in Python; inf == inf
            return True
        if _isnan(a) or _isnan(b):
            return _isnan(a) and _isnan(b)
        if _isinf(a) or _isinf(b):
            return False
        if isinstance(a, float) and isinstance(b, float):
            diff = abs(a - b)  # overflows to inf only for values far apart: then not close, rightly
            return diff <= self.abs or diff <= self.rel * max(abs(a), abs(b))
        x, y = Fraction(a), Fraction(b)  # an integer beyond the doubles, or beyond 2**53
        diff_exact = abs(x - y)
        return diff_exact <= Fraction(self.abs) or diff_exact <= Fraction(self.rel) * max(abs(x), abs(y))


#: equality without tolerance (enums, identifiers): still 8 == 8.0
EXACT: Final = Tolerance(0.0, 0.0)
#: the tolerance where the profile names none
DEFAULT_TOLERANCE: Final = Tolerance()


def tolerance(data: Any, default: Tolerance = DEFAULT_TOLERANCE) -> Tolerance:
    """A `Tolerance` from profile data ``{abs: ..., rel: ...}`` (missing keys: ``default``'s)."""
    if data is None:
        return default
    if not isinstance(data, Mapping):
        raise ValueError(f"tolerance must be a mapping with abs and rel, got {data!r}")
    unknown = sorted(map(str, set(data) - {"abs", "rel"}))
    if unknown:
        raise ValueError(f"tolerance: unknown key(s) {', '.join(unknown)}")
    out = Tolerance(float(data.get("abs", default.abs)), float(data.get("rel", default.rel)))
    if not (out.abs >= 0 and out.rel >= 0):
        raise ValueError(f"tolerance: abs and rel must be >= 0, got {dict(data)!r}")
    return out


# -- JSON types and equality ---------------------------------------------------------------------


def is_number(value: Any) -> bool:
    """A JSON number (an int or a float, never a bool); infinities and NaN included (Python's json
    reads ``Infinity``, ``NaN`` and ``1e999``: a caller that needs a finite value says so)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def json_type(value: Any) -> JsonType:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list | tuple):
        return "array"
    if isinstance(value, dict):
        return "object"
    return "other"


def as_int(value: Any) -> int | None:
    """An integral JSON number as an int (``1`` and ``1.0`` are 1); None for anything else."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():  # False for inf and NaN
        return int(value)
    return None


def as_float(value: Any) -> float | None:
    """A JSON number as a float (an integer beyond the doubles as +-inf); None for anything else."""
    if not is_number(value):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.copysign(math.inf, value)


def same(a: Any, b: Any, tol: Tolerance = EXACT) -> bool:
    """JSON equality (2020-12), numbers within ``tol``: objects have the same keys, lists the same length."""
    ta, tb = json_type(a), json_type(b)
    if ta != tb:
        return False
    if ta == "number":
        return tol.close(a, b)
    if ta == "array":
        return len(a) == len(b) and all(same(x, y, tol) for x, y in zip(a, b, strict=True))
    if ta == "object":
        return a.keys() == b.keys() and all(same(v, b[k], tol) for k, v in a.items())
    return bool(a == b)


def member(value: Any, options: Iterable[Any]) -> bool:
    """Whether ``value`` is one of ``options`` by JSON equality (an enum: 8.0 is in [8], true is not in [1])."""
    return any(same(value, o) for o in options)


# -- state comparison ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Difference:
    """One value that does not read back as expected."""

    path: FieldPath
    expected: Any
    actual: Any

    def __str__(self) -> str:
        return f"{format_path(self.path) or '(payload)'}: expected {render(self.expected)}, got {render(self.actual)}"


def differences(expected: Any, actual: Any, tol: Tolerance, path: FieldPath = ()) -> list[Difference]:
    """Where ``actual`` does not hold the pattern ``expected``.

    A pattern object lists only the fields it asserts (extra fields of ``actual`` are ignored);
    a pattern object with integer keys asserts list entries by index; a pattern list asserts a
    prefix (a longer actual list is fine: 0x483C's undocumented 7th entry).  Only values both
    sides have, with the same JSON type, are compared: a missing field or another type is the
    schema rules' finding.  Numbers compare within ``tol``.
    """
    if isinstance(expected, dict):
        if isinstance(actual, list) and expected and all(type(k) is int for k in expected):
            pairs: Iterable[tuple[Any, Any]] = ((k, v) for k, v in expected.items() if 0 <= k < len(actual))
        elif isinstance(actual, dict):
            pairs = ((k, v) for k, v in expected.items() if k in actual)
        else:
            return []
        out: list[Difference] = []
        for k, v in pairs:
            out += differences(v, actual[k], tol, (*path, k))
        return out
    if isinstance(expected, list):
        if not isinstance(actual, list):
            return []
        out = []
        for i, (e, a) in enumerate(zip(expected, actual, strict=False)):
            out += differences(e, a, tol, (*path, i))
        return out
    kind = json_type(expected)
    if kind != json_type(actual) or kind in ("array", "object"):
        return []
    return [] if same(expected, actual, tol) else [Difference(path, expected, actual)]


def summarize(diffs: Iterable[Difference], limit: int = 4) -> str:
    """The first ``limit`` differences, and how many more there are."""
    items = list(diffs)
    text = "; ".join(str(d) for d in items[:limit])
    if len(items) > limit:
        text += f"; and {len(items) - limit} more"
    return text


# -- field paths --------------------------------------------------------------------------------


def parse_path(text: str) -> FieldPath:
    """``conveyor.encoderValue`` -> ('conveyor', 'encoderValue'); numeric parts are list indexes."""
    return tuple(int(p) if p.isdigit() else p for p in str(text).split("."))


def dotted(path: FieldPath) -> str:
    """('pos', 3) -> ``pos.3``: a path as data files and schema issues spell it (`parse_path` reads it)."""
    return ".".join(str(p) for p in path)


def format_path(path: FieldPath) -> str:
    """('pos', 3) -> ``pos[3]``; ('conveyor', 'userCoord') -> ``conveyor.userCoord``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def read_path(text: str) -> FieldPath:
    """``position.posToMove[2][1]`` -> ('position', 'posToMove', 2, 1): a path as `format_path` shows
    it (and as ``--ignore`` takes it) read back."""
    out: list[str | int] = []
    for part in text.split("."):
        name, _, rest = part.partition("[")
        if name:
            out.append(name)
        while rest:
            index, _, rest = rest.partition("]")
            out.append(int(index))
            rest = rest.removeprefix("[")
    return tuple(out)


def value_at(value: Any, path: FieldPath, missing: Any = None) -> Any:
    """The member of ``value`` at ``path`` (object keys, list indexes), or ``missing`` where there is none."""
    node = value
    for part in path:
        if isinstance(part, int):
            if not isinstance(node, list) or not 0 <= part < len(node):
                return missing
        elif not isinstance(node, dict) or part not in node:
            return missing
        node = node[part]
    return node


def replaced(value: Any, path: FieldPath, new: Any) -> Any:
    """``value`` with ``new`` at ``path`` (a copy along the path; untouched elsewhere).
    A list entry is replaced where the list has it; objects missing on the way are created."""
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(value, list) and isinstance(head, int) and 0 <= head < len(value):
        items = list(value)
        items[head] = replaced(value[head], rest, new)
        return items
    out = dict(value) if isinstance(value, dict) else {}
    out[head] = replaced(out.get(head), rest, new)
    return out


def without_path(value: Any, path: FieldPath) -> Any:
    """``value`` with the member at ``path`` removed (a copy along the path; untouched elsewhere).
    Object keys and list indexes; a path that is not there leaves ``value`` as it is."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(value, dict) and head in value:
        out = dict(value)
        if rest:
            out[head] = without_path(value[head], rest)
        else:
            del out[head]
        return out
    if isinstance(value, list) and isinstance(head, int) and 0 <= head < len(value) and rest:
        items = list(value)
        items[head] = without_path(value[head], rest)
        return items
    return value


def without_paths(value: Any, paths: Iterable[FieldPath]) -> Any:
    """``value`` with the member at each of ``paths`` removed (masked fields; see `without_path`)."""
    for path in paths:
        value = without_path(value, path)
    return value


# -- radians and degrees ------------------------------------------------------------------------


def to_degrees(rad: float) -> float:
    """The degree value of ``rad`` (``math.degrees``; +-inf where it overflows)."""
    return math.degrees(rad)


def degrees_agree(rad: float, deg: float, angle_tol: float, rel: float) -> bool:
    """Whether ``deg`` is the degree twin of ``rad`` (see the module docstring)."""
    if math.isnan(rad) or math.isnan(deg):
        return math.isnan(rad) and math.isnan(deg)
    # x * 180 / pi overflows beyond OVERFLOW_RAD: an infinite or saturated twin is that overflow
    if (
        math.isfinite(rad)
        and abs(rad) > OVERFLOW_RAD
        and math.copysign(1.0, deg) == math.copysign(1.0, rad)
        and (math.isinf(deg) or abs(deg) >= sys.float_info.max * (1.0 - rel))
    ):
        return True
    for conv in (math.degrees(rad), rad * 180.0 / math.pi):
        if conv == deg:
            return True
        if not (math.isfinite(conv) and math.isfinite(deg)):
            continue
        scale = max(abs(conv), abs(deg))
        if abs(deg - conv) <= rel * scale:
            return True
        if scale <= MODULO_LIMIT and abs((deg - conv + 180.0) % 360.0 - 180.0) <= angle_tol:
            return True
    return False


# -- rendering ----------------------------------------------------------------------------------


def render(value: Any, limit: int = RENDER_LIMIT) -> str:
    """A value as JSON spells it: ``true``, ``null``, ``"text"``, ``[1, 2.5]``, floats in their
    shortest round-trip form (``-8.250810000000001e+254``); infinities as ``Infinity``."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > _INT_BITS_SHOWN:
        return f"{'-' if value < 0 else ''}an integer of {value.bit_length()} bits"
    try:
        text = json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError, RecursionError):
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit] + "..."


def _isnan(v: int | float) -> bool:
    return isinstance(v, float) and math.isnan(v)


def _isinf(v: int | float) -> bool:
    return isinstance(v, float) and math.isinf(v)
