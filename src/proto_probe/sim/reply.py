"""A reply of the controller and its JSON text as the controller writes it.

Numbers are written the way the vendor's JSON library does: a double always with a
fraction or exponent (``72361.0``), an infinite double (e.g. the degrees of an absurd angle) as
``1e+9999``, which every JSON parser reads back as infinity.  Compact, no spaces.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply the controller sends: command word and JSON payload."""

    command: int
    payload: dict[str, Any]

    def text(self) -> bytes:
        return json_text(self.payload).encode("utf-8")


def _float(value: float) -> str:
    if math.isnan(value):
        return "null"  # cannot arise from valid requests; never write the non-JSON NaN
    if math.isinf(value):
        return "1e+9999" if value > 0 else "-1e+9999"
    return repr(value)


def json_text(value: Any) -> str:
    """Compact JSON text of a payload (dicts, lists, str, int, float, bool, None)."""
    parts: list[str] = []
    _write(value, parts)
    return "".join(parts)


def _write(value: Any, out: list[str]) -> None:
    if value is None or isinstance(value, bool | str):
        out.append(json.dumps(value, ensure_ascii=False))
    elif isinstance(value, int):
        out.append(str(value))
    elif isinstance(value, float):
        out.append(_float(value))
    elif isinstance(value, dict):
        out.append("{")
        for i, (key, item) in enumerate(value.items()):
            if i:
                out.append(",")
            out.append(json.dumps(str(key), ensure_ascii=False))
            out.append(":")
            _write(item, out)
        out.append("}")
    elif isinstance(value, list | tuple):
        out.append("[")
        for i, item in enumerate(value):
            if i:
                out.append(",")
            _write(item, out)
        out.append("]")
    else:
        raise TypeError(f"not a JSON value: {type(value).__name__}")
