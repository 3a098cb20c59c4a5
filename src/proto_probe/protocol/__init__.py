"""The protocol as data: a firmware profile (command words, kinds, schemas), message validation,
the domain of valid input and the one numeric comparison policy.
"""

from __future__ import annotations

from .catalog import MessageSpec, Profile, load_profile
from .domain import Domain, load_domain
from .numeric import FieldPath, Tolerance, differences, render, same
from .validation import SchemaChecker, Verdict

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
