"""`pip install .` (not only editable) ships the schemas and profiles, and the package keeps its import contracts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "proto_probe"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and "No module named 'hatchling'" in proc.stderr:
        pytest.fail("hatchling missing: install the dev extra (pip install -e '.[dev]')")
    assert proc.returncode == 0, proc.stderr
    (whl,) = out.glob("proto_probe-*.whl")
    return whl


def test_wheel_ships_every_schema_and_profile(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for schema in (REPO / "schemas").rglob("*.json"):
        assert f"proto_probe/_data/schemas/{schema.relative_to(REPO / 'schemas').as_posix()}" in names
    for data in (REPO / "conformance").rglob("*"):
        if data.is_file():
            assert f"proto_probe/_data/conformance/{data.relative_to(REPO / 'conformance').as_posix()}" in names
    assert any(n.endswith("entry_points.txt") for n in names)
    assert "proto_probe/wireshark/nrc.lua" in names  # the dissector's template (`proto-probe dissector`)
    assert {"proto_probe/report/assets/report.js", "proto_probe/report/assets/report.css"} <= names  # the HTML page's
    if os.environ.get("CI"):  # CI has a C compiler: the wheel carries the native fast path, built
        assert any(n.startswith("proto_probe/native/_native.") and n.endswith((".so", ".pyd")) for n in names), names


def test_installed_layout_finds_its_data(wheel: Path, tmp_path: Path) -> None:
    """Unpacked away from the checkout, the package loads the catalog from its own _data."""
    zipfile.ZipFile(wheel).extractall(tmp_path)
    code = (
        "import proto_probe.protocol.resources as r, proto_probe.protocol.catalog as c;"
        "p = c.load_profile(); print(r.data_root()); print(len(p.messages))"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    root, count = proc.stdout.split()
    assert Path(root) == tmp_path / "proto_probe" / "_data"
    assert int(count) == 47


LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(root: Path, *contracts: str) -> subprocess.CompletedProcess[str]:
    """lint-imports on the package in ``root``/src with the contracts of ``root``/pyproject.toml (those named)."""
    if not LINT_IMPORTS.exists():
        pytest.fail("lint-imports missing: install the dev extra (pip install -e '.[dev]')")
    env = {**os.environ, "PYTHONPATH": str(root / "src")}  # that copy of proto_probe, not the installed one
    args = [a for c in contracts for a in ("--contract", c)]
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", "--no-logo", *args],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_import_contracts_hold() -> None:
    """The layers, the pure core and no cycles, as pyproject.toml's [tool.importlinter] states them."""
    proc = lint_imports(REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    """A copy of the package and its contracts, to break on purpose."""
    shutil.copytree(SRC, tmp_path / "src" / "proto_probe", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("wire/frame.py", "import socket", "pure-core"),
        ("check/kinds/schema.py", "import mcap", "pure-core"),
        ("certify/plan.py", "import hypothesis", "pure-core"),  # only strategies builds strategies
        ("capture/flows.py", "from . import pcap", "pure-core"),  # indirectly: pcap reads with scapy
        ("sim/state.py", "from . import server", "core-shells"),  # the shell's own IO imports are allowed
        ("check/engine.py", "from . import files", "core-shells"),
        ("wire/streams.py", "from ..native import NATIVE", "layers"),  # what the wire imported once
        ("trace/records.py", "from ..recording import reader", "layers"),
        ("recording/layout.py", "from . import reader", "no-cycles"),  # the reader imports the layout
        ("wire/frame.py", "from . import streams", "no-cycles"),
    ],
)
def test_lint_imports_catches_a_broken_contract(package_copy: Path, module: str, line: str, contract: str) -> None:
    assert lint_imports(package_copy, contract).returncode == 0  # the copy as it is keeps it
    path = package_copy / "src" / "proto_probe" / module
    head = "from __future__ import annotations\n"
    path.write_text(path.read_text(encoding="utf-8").replace(head, f"{head}{line}\n", 1), encoding="utf-8")
    proc = lint_imports(package_copy, contract)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "1 broken" in proc.stdout, proc.stdout


# -- the version, written once ------------------------------------------------------------


def test_pyproject_takes_its_version_from_the_package() -> None:
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text("utf-8"))
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["hatch"]["version"]["path"] == "src/proto_probe/__init__.py"


def test_the_wheel_is_versioned_as_the_package(wheel: Path) -> None:
    from email.parser import HeaderParser

    from proto_probe import __version__

    with zipfile.ZipFile(wheel) as whl:
        (name,) = [n for n in whl.namelist() if n.endswith(".dist-info/METADATA")]
        metadata = HeaderParser().parsestr(whl.read(name).decode("utf-8"))
    assert metadata["Version"] == __version__
    assert wheel.name.startswith(f"proto_probe-{__version__}-")


# -- pre-commit: the checks of .ci/run, from the project's own environment ------------------

PRE_COMMIT_HOOKS = {"ruff-check", "ruff-format", "mypy", "lint-imports"}


def pre_commit_config() -> dict[str, Any]:
    import yaml

    config = yaml.safe_load((REPO / ".pre-commit-config.yaml").read_text("utf-8"))
    assert isinstance(config, dict)
    return config


def pre_commit_hooks() -> dict[str, dict[str, Any]]:
    return {hook["id"]: hook for repo in pre_commit_config()["repos"] for hook in repo["hooks"]}


def test_pre_commit_fetches_no_hook_repository() -> None:
    """Only PyPI is reachable from where the project is built: every hook is a local one."""
    assert [repo["repo"] for repo in pre_commit_config()["repos"]] == ["local"]


def test_pre_commit_runs_ruff_mypy_and_the_import_contracts() -> None:
    assert set(pre_commit_hooks()) == PRE_COMMIT_HOOKS


def test_pre_commit_hooks_are_the_project_venvs_tools() -> None:
    hooks = pre_commit_hooks()
    assert {hook["language"] for hook in hooks.values()} == {"system"}
    assert all(hook["entry"].startswith(".venv/bin/") for hook in hooks.values())


def test_pre_commit_checks_whole_trees_where_the_tool_needs_them() -> None:
    """mypy follows imports across the tree and lint-imports reads the whole graph: neither is
    given the changed files alone."""
    hooks = pre_commit_hooks()
    assert hooks["mypy"]["entry"].split()[1:] == ["src", "tests"] and hooks["mypy"]["pass_filenames"] is False
    assert hooks["lint-imports"]["pass_filenames"] is False


def test_the_dev_extra_installs_pre_commit() -> None:
    import tomllib

    dev = tomllib.loads((REPO / "pyproject.toml").read_text("utf-8"))["project"]["optional-dependencies"]["dev"]
    assert any(requirement.startswith("pre-commit") for requirement in dev)
