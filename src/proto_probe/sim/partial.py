"""How the sim stores a request the way firmware parsing JSON does: the fields it knows, no others.

A request is judged as `check` judges it (`validation.SchemaChecker.judge`): errors (wrong
types, values out of range, a missing identity field) and deviations from the documented shape
(documented fields left out, undocumented ones added).  The spec does not say what a
controller does with a deviating request, and the vendor's own HMI sends partial sets (0x4801
without ``posRecordMode``, ``speed`` and ``track``; 0x4804 with only the fields of the chosen
detect type).  The sim's reading (sim/state.py):

- a request with an error is ignored whole: no reply, no state change;
- a set (a request whose spec name ends in ``_SET``: 0x4801, 0x4804, 0x4823, 0x4830, 0x483A)
  may leave out any documented field but its identity fields, and its undocumented fields (at
  any level) are ignored; the fields it carries are stored and the others keep their values
  (`merged`);
- every other request is answered only in its documented shape (an inquiry with an extra
  field is not answered).

Pure: payloads in, payloads out.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from ..protocol.catalog import MessageSpec

#: the fields that say whose state a set changes: never optional
IDENTITY = frozenset({"robot", "conveyorID"})


def is_set(spec: MessageSpec) -> bool:
    """A request that stores parameters (and so may carry only some of them)."""
    return spec.kind == "request" and spec.name.upper().endswith("_SET")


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
