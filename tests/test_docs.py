"""RELIABILITY.md's reproduce commands name tests and benchmarks that exist (a renamed file
would leave a figure nobody can reproduce)."""

from __future__ import annotations

import re

from tests.helpers.cli import REPO


def test_every_reproduce_command_of_reliability_md_names_existing_files() -> None:
    text = (REPO / "RELIABILITY.md").read_text("utf-8")
    commands = re.findall(r"`(python [^`]+)`", text)
    assert len(commands) >= 10
    named = {
        word.split("::")[0]
        for command in commands
        for word in command.split()
        if word.startswith(("tests/", "bench/")) and word.endswith(".py")
    }
    assert {"tests/recording/test_hostile.py", "bench/fuzz_campaign.py", "tests/proxy/test_load.py"} <= named
    missing = sorted(path for path in named if not (REPO / path).is_file())
    assert missing == []
    for section in ("Hostile input", "Load and faults", "Security", "Scale"):
        assert f"## {section}" in text


def test_the_readme_links_reliability_md() -> None:
    assert "(RELIABILITY.md)" in (REPO / "README.md").read_text("utf-8")
