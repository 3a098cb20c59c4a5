"""How the sim reads a request the way firmware parsing JSON does: the fields it knows, no others.

The request schemas are closed and list every documented field as required (a *client* that
leaves fields out or adds some deviates from the documented shape).  The spec does not say
what a controller does with such a request, and the vendor's own HMI sends partial sets (0x4801
without ``posRecordMode``, ``speed`` and ``track``; 0x4804 with only the fields of the chosen
detect type).  So the sim judges a request by a *lenient* copy of its schema:

- a set (a request whose spec name ends in ``_SET``: 0x4801, 0x4804, 0x4823, 0x4830, 0x483A)
  may leave out any documented field but the ids (robot, conveyorID), and its undocumented
  fields (at any level) are ignored (`known_fields` drops them); the fields it carries are
  stored and the others keep their values (`merged`);
- every other request is judged by its schema as it is: all of its documented fields and no
  other (an inquiry with an extra field is not answered);
- the fields carried are still checked: a wrong type or an out-of-range value makes the whole
  request invalid (ignored: no reply, no state change).

Pure: schemas and payloads in, schemas and payloads out.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from ..catalog import MessageSpec

#: the fields that say whose state a set changes: never optional
IDENTITY = frozenset({"robot", "conveyorID"})


def is_set(spec: MessageSpec) -> bool:
    """A request that stores parameters (and so may carry only some of them)."""
    return spec.kind == "request" and spec.name.upper().endswith("_SET")


def lenient_schema(schema: Mapping[str, Any]) -> dict[str, Any]:
    """The schema of a set with undocumented fields allowed everywhere and every field optional
    except the top-level ids."""
    out: dict[str, Any] = _open(schema)
    out["required"] = [name for name in schema.get("required", ()) if name in IDENTITY]
    return out


def _open(node: Any) -> Any:
    if isinstance(node, list):
        return [_open(item) for item in node]
    if not isinstance(node, Mapping):
        return node
    out = {key: _open(value) for key, value in node.items()
           if not (key == "additionalProperties" and value is False)}
    if "properties" in out:
        out.pop("required", None)
    return out


def known_fields(schema: Mapping[str, Any], payload: Any) -> Any:
    """The payload with every field its schema does not document left out, at every level."""
    props = schema.get("properties")
    if isinstance(payload, dict) and isinstance(props, Mapping):
        return {key: known_fields(props[key], value) for key, value in payload.items() if key in props}
    return payload


def missing_fields(schema: Mapping[str, Any], payload: Any, path: str = "") -> list[str]:
    """The dotted paths of documented required fields the payload leaves out."""
    props = schema.get("properties")
    if not (isinstance(payload, dict) and isinstance(props, Mapping)):
        return []
    out: list[str] = []
    for name in schema.get("required", ()):
        where = f"{path}.{name}" if path else str(name)
        if name not in payload:
            out.append(where)
        elif name in props:
            out += missing_fields(props[name], payload[name], where)
    return out


def merged(stored: Mapping[str, Any], carried: Mapping[str, Any]) -> dict[str, Any]:
    """``stored`` with the fields ``carried`` sets: objects merge field by field, any other
    value (numbers, strings, arrays) is replaced whole.  Neither argument is changed."""
    out = copy.deepcopy(dict(stored))
    for key, value in carried.items():
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict):
            out[key] = merged(old, value)
        else:
            out[key] = copy.deepcopy(value)
    return out
