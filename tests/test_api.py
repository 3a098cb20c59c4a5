"""The public API: `proto_probe` exports a small set of names, each subpackage its own (`__all__`)."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import pytest

import proto_probe
from tests.helpers.cli import SRC

PACKAGES = sorted(m.name for m in pkgutil.iter_modules(proto_probe.__path__) if m.ispkg)


def test_the_top_level_names_are_the_objects_of_their_modules() -> None:
    for name in proto_probe.__all__:
        value = getattr(proto_probe, name)
        if name != "__version__":
            assert value.__name__ == name
            assert importlib.import_module(value.__module__) is not proto_probe
    assert set(proto_probe.__all__) <= set(dir(proto_probe))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = proto_probe.nope


def test_importing_the_package_loads_none_of_its_layers() -> None:
    code = "import sys, proto_probe; print(sorted(m for m in sys.modules if m.startswith('proto_probe.')))"
    env = {"PYTHONPATH": str(SRC)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert proc.stdout.strip() == "['proto_probe.lazy']"  # the first-use loader, no layer


@pytest.mark.parametrize("package", PACKAGES)
def test_each_layer_says_what_it_is_for_and_exports_what_it_names(package: str) -> None:
    module = importlib.import_module(f"proto_probe.{package}")
    assert module.__doc__ and len(module.__doc__.strip()) > 40
    if package in ("commands", "report", "native"):
        return  # commands are run by the CLI by name; report and native export through their modules
    assert module.__all__, package
    for name in module.__all__:
        assert getattr(module, name) is not None
