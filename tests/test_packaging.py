"""`pip install .` (not only editable) ships the schemas and profiles, and the core keeps its layering."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import zipfile
from pathlib import Path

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


# modules of the pure core: no sockets, event loops, clocks, files of captures or test generators
CORE = [
    "wire/*.py",
    "protocol/*.py",
    "trace/*.py",
    "check/*.py",
    "check/kinds/*.py",
    "capture/flows.py",
    "capture/reassembly.py",
    "proxy/feed.py",
    "certify/expected.py",
    "certify/gate.py",
    "certify/plan.py",
    "certify/strategies.py",
    "sim/*.py",
    "replay/data.py",
    "replay/plan.py",
    "replay/compare.py",
]
SHELL_FILES = {"check/files.py", "sim/server.py", "protocol/resources.py"}
FORBIDDEN = {
    "socket",
    "asyncio",
    "selectors",
    "threading",
    "time",
    "mcap",
    "scapy",
    "hypothesis",
    "click",
    "subprocess",
}


def allowed(path: Path) -> set[str]:
    return {"hypothesis"} if path.name == "strategies.py" else set()


def core_files() -> list[Path]:
    return sorted({p for pattern in CORE for p in SRC.glob(pattern)} - {SRC / f for f in SHELL_FILES})


def imported_roots(path: Path) -> set[str]:
    roots: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_core_is_pure() -> None:
    files = core_files()
    assert SRC / "wire" / "frame.py" in files
    # strategies.py exists to build Hypothesis strategies: it is pure, Hypothesis is its point
    offenders = {str(p.relative_to(SRC)): sorted(imported_roots(p) & FORBIDDEN - allowed(p)) for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_core_never_imports_the_shells() -> None:
    shells = {
        "cli",
        "commands",
        "proxy",
        "client",
        "recording",
        "pcap",
        "sources",
        "certify",
        "replay",
        "pytest_plugin",
        "report",
        "server",
    }
    bad = {}
    for path in core_files():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                parts = set((node.module or "").split(".")) | {a.name for a in node.names}
                if parts & shells:
                    bad[str(path.relative_to(SRC))] = node.module
    assert bad == {}
