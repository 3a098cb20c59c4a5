"""The CLI's outputs on the sample captures are pinned byte for byte (`tests/golden/`).

decode (text, jsonl) and check (terminal, JSON, Markdown, HTML, JUnit) of `captures/` must not
change unless a change means to: then regenerate with ``PROTO_PROBE_GOLDEN=update`` and review the
diff like code.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.helpers.cli import REPO, CliRunner

GOLDEN = Path(__file__).resolve().parent / "golden"
CAPTURES = ["sim-calc-early.pcapng", "sim-scenarios.mcap"]
REPORTS = ["json", "md", "html"]


def outputs(cli: CliRunner, capture: str, tmp: Path) -> dict[str, str]:
    path = f"captures/{capture}"
    out: dict[str, str] = {}
    for fmt in ("text", "jsonl"):
        proc = cli("decode", path, "--format", fmt)
        assert proc.returncode == 0, proc.stderr
        out[f"decode.{fmt}"] = proc.stdout
    for ext in REPORTS:
        report = tmp / f"report.{ext}"
        junit = tmp / "report.xml"
        proc = cli("check", path, "--report", str(report), "--junit", str(junit))
        assert proc.returncode in (0, 1), proc.stderr
        out["check.terminal"] = f"exit {proc.returncode}\n{proc.stdout}"
        out[f"check.{ext}"] = report.read_text(encoding="utf-8")
        out["check.xml"] = junit.read_text(encoding="utf-8")
    return out


@pytest.mark.parametrize("capture", CAPTURES)
def test_decode_and_check_outputs_are_unchanged(cli: CliRunner, capture: str, tmp_path: Path) -> None:
    assert (REPO / "captures" / capture).is_file()
    for name, text in outputs(cli, capture, tmp_path).items():
        text = text.replace(str(tmp_path), "TMP")
        golden = GOLDEN / f"{capture}.{name}"
        if os.environ.get("PROTO_PROBE_GOLDEN") == "update":
            golden.write_text(text, encoding="utf-8")
        assert golden.is_file(), f"{golden.name} missing: regenerate with PROTO_PROBE_GOLDEN=update"
        assert text == golden.read_text(encoding="utf-8"), f"{golden.name} changed"


def test_encode_and_hex_decode_are_unchanged(cli: CliRunner) -> None:
    encoded = cli("encode", "0x4811", '{"robot":1}')
    good = cli("decode", "--hex", encoded.stdout.strip())
    bad = cli("decode", "--hex", "4e66000248110000")
    golden = GOLDEN / "hex.text"
    text = "".join(f"exit {p.returncode}\n{p.stdout}{p.stderr}" for p in (encoded, good, bad))
    if os.environ.get("PROTO_PROBE_GOLDEN") == "update":
        golden.write_text(text, encoding="utf-8")
    assert text == golden.read_text(encoding="utf-8")
