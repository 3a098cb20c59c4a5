"""A reply of the controller and its JSON text as the controller writes it.

Numbers are written the way the vendor's JSON library does: a double always with a
fraction or exponent (``72361.0``), an infinite double (e.g. the degrees of an absurd angle) as
``1e+9999``, which every JSON parser reads back as infinity.  Compact, no spaces.

A `Variation` renders the same payload the way another conformant controller could: indented
with a trailing newline, keys in reverse order, integral numbers as floats, an undocumented
extra top-level field (sim/variation.py).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from .variation import DEFAULT, Variation

#: the undocumented top-level field the ``extra-field`` variation adds to every reply
EXTRA_FIELD = ("vendorExtension", {"build": "sim", "note": "undocumented field"})


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply the controller sends: command word and JSON payload."""

    command: int
    payload: dict[str, Any]

    def text(self, variation: Variation = DEFAULT) -> bytes:
        payload: Any = self.payload
        if variation.extra_field and isinstance(payload, dict):
            payload = {**payload, EXTRA_FIELD[0]: EXTRA_FIELD[1]}
        return json_text(payload, variation).encode("utf-8")


def _float(value: float) -> str:
    if math.isnan(value):
        return "null"  # cannot arise from valid requests; never write the non-JSON NaN
    if math.isinf(value):
        return "1e+9999" if value > 0 else "-1e+9999"
    return repr(value)


def json_text(value: Any, variation: Variation = DEFAULT) -> str:
    """JSON text of a payload (dicts, lists, str, int, float, bool, None): compact, or as the
    variation's formatting, key order and number spelling say."""
    parts: list[str] = []
    _Writer(variation, parts).write(value, 0)
    if variation.pretty:
        parts.append("\n")
    return "".join(parts)


@dataclass(frozen=True, slots=True)
class _Writer:
    variation: Variation
    out: list[str]

    def _gap(self, depth: int) -> str:
        return "\n" + "  " * depth if self.variation.pretty else ""

    def write(self, value: Any, depth: int) -> None:
        out = self.out
        if value is None or isinstance(value, bool | str):
            out.append(json.dumps(value, ensure_ascii=False))
        elif isinstance(value, int):
            out.append(f"{value}.0" if self.variation.float_ints else str(value))
        elif isinstance(value, float):
            out.append(_float(value))
        elif isinstance(value, dict):
            items = list(value.items())
            if self.variation.key_order:
                items.reverse()
            self._container("{", "}", items, depth)
        elif isinstance(value, list | tuple):
            self._container("[", "]", [(None, item) for item in value], depth)
        else:
            raise TypeError(f"not a JSON value: {type(value).__name__}")

    def _container(self, start: str, end: str, items: list[tuple[Any, Any]], depth: int) -> None:
        out = self.out
        out.append(start)
        colon = ": " if self.variation.pretty else ":"
        for i, (key, item) in enumerate(items):
            if i:
                out.append(",")
            out.append(self._gap(depth + 1))
            if key is not None:
                out.append(json.dumps(str(key), ensure_ascii=False))
                out.append(colon)
            self.write(item, depth + 1)
        if items:
            out.append(self._gap(depth))
        out.append(end)
