"""`--report F` writes JSON, Markdown or HTML for check, certify and replay: every help text and every
page of the documentation says all three."""

from __future__ import annotations

import re

import pytest

from proto_probe.cli import build_parser
from proto_probe.report import report_format
from tests.helpers.cli import REPO

FORMATS = {".json": "json", ".md": "md", ".html": "html"}


def help_text(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args([command, "--help"])
    assert stop.value.code == 0
    return " ".join(capsys.readouterr().out.split())  # argparse wraps lines where the terminal ends


@pytest.mark.parametrize("command", ["check", "certify", "replay"])
def test_the_help_names_every_report_format(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    text = help_text(command, capsys)
    assert "--report F write the report: JSON for .json, Markdown for .md, self-contained HTML for .html" in text
    for suffix, fmt in FORMATS.items():
        assert suffix in text and report_format(f"r{suffix}") == fmt


def _paragraphs() -> list[tuple[str, str]]:
    pages = [REPO / "README.md", REPO / "ARCHITECTURE.md", *sorted((REPO / "docs").glob("*.md"))]
    return [(p.name, para) for p in pages for para in re.split(r"\n\s*\n", p.read_text(encoding="utf-8"))]


def test_no_page_says_the_report_is_json_or_markdown_only() -> None:
    told = [(name, para) for name, para in _paragraphs() if "JSON" in para and "Markdown" in para]
    assert len(told) >= 5  # README (twice), INTERFACE.md, check.md, certify.md
    assert [(name, para) for name, para in told if "HTML" not in para] == []
