"""The certification run's shell: what it reads from the environment for the pure parts."""

from __future__ import annotations

from pathlib import Path

from hypothesis.configuration import storage_directory

from proto_probe.certify.run import hypothesis_storage


def home() -> Path:
    """Where Hypothesis keeps its caches now (a Path, or an object holding one in newer releases)."""
    found = storage_directory()
    return Path(str(getattr(found, "path", found)))


def test_hypothesis_caches_go_to_a_temporary_folder_unless_the_environment_says_where(tmp_path: Path) -> None:
    before = home()
    with hypothesis_storage(None):
        inside = home()
        assert inside.name.startswith("proto-probe-hypothesis-") and inside.is_dir()
    assert home() == before and not inside.exists()
    with hypothesis_storage(str(tmp_path)):  # Hypothesis reads HYPOTHESIS_STORAGE_DIRECTORY itself
        assert home() == before
