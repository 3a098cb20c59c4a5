"""Where the data files live: inside the installed package, or at the top of a checkout."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import yaml


@cache
def data_root() -> Path:
    """The folder holding ``schemas/`` and ``conformance/``.

    A wheel ships them as ``proto_probe/_data``; a checkout (editable install, tests with
    ``src`` on the path) has them at the repository's top.
    """
    package = Path(__file__).resolve().parents[1]  # proto_probe/
    here = package
    for root in (package / "_data", package.parents[1]):
        if (root / "schemas").is_dir() and (root / "conformance").is_dir():
            return root
    raise FileNotFoundError(f"proto-probe data files (schemas/, conformance/) not found near {here}")


def schemas_dir() -> Path:
    return data_root() / "schemas"


def conformance_dir() -> Path:
    return data_root() / "conformance"


def load_yaml(text: str) -> Any:
    """``yaml.safe_load(text)``, parsed by libyaml when PyYAML has it (its wheels do: five times
    faster on the profile and rules files, a tenth of a command's start-up); the same values, the
    same safe constructors and resolvers (PyYAML's own), errors of the same classes."""
    return yaml.load(text, Loader=_LOADER)  # a safe loader: CSafeLoader or SafeLoader


_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
