"""The protocol as data: a firmware profile (command words, kinds, schemas), message validation,
the domain of valid input and the one numeric comparison policy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .catalog import MessageSpec, Profile, load_profile
    from .domain import Domain, load_domain
    from .numeric import FieldPath, Tolerance, differences, render, same
    from .validation import SchemaChecker, Verdict

#: where each export lives: imported on first use, so that importing one module of the package loads
#: that module alone (a command's start-up)
_HOMES = {
    "MessageSpec": "catalog",
    "Profile": "catalog",
    "load_profile": "catalog",
    "Domain": "domain",
    "load_domain": "domain",
    "FieldPath": "numeric",
    "Tolerance": "numeric",
    "differences": "numeric",
    "render": "numeric",
    "same": "numeric",
    "SchemaChecker": "validation",
    "Verdict": "validation",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "Domain",
    "FieldPath",
    "MessageSpec",
    "Profile",
    "SchemaChecker",
    "Tolerance",
    "Verdict",
    "differences",
    "load_domain",
    "load_profile",
    "render",
    "same",
]
