"""Exports loaded on first use (PEP 562): a package's ``__getattr__`` and ``__dir__`` from a table.

A package's ``__init__`` names where each public name lives; importing the package then loads none of
them, so that a submodule (the CLI's options, ``check.findings``, a capture's reader) loads alone::

    __getattr__, __dir__ = lazy_exports(__name__, {"RuleEngine": "engine"}, globals())
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, MutableMapping
from importlib import import_module
from typing import Any


def lazy_exports(
    package: str, homes: Mapping[str, str], namespace: MutableMapping[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: ``homes`` maps a public name to its module
    (relative to the package); a name is imported on first use and kept in ``namespace``."""

    def __getattr__(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{home}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *homes})

    return __getattr__, __dir__
