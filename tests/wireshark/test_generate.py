"""The generator: the template plus the catalog, nothing else; every message of the profile in it, and a
profile's change (data) in the dissector without a change of code."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from proto_probe import __version__
from proto_probe import cli as cli_module
from proto_probe.protocol.catalog import load_profile
from proto_probe.wireshark import dissector_lua
from proto_probe.wireshark.lua import conveyor_fields, lua_string, template_text, wireshark_ports
from tests.helpers.cli import CliRunner

PROFILE = load_profile()


def test_every_message_of_the_catalog_is_in_the_dissector_with_its_spec_name_and_replies() -> None:
    text = dissector_lua(PROFILE, "1.2.3")
    for spec in PROFILE:
        line = next(line for line in text.splitlines() if line.startswith(f"    [{spec.hex}] = "))
        assert f'name = "{spec.name}", kind = "{spec.kind}"' in line
        if spec.replies_by is None and spec.replies:
            assert f"replies = {{{', '.join(f'0x{r:04X}' for r in spec.replies)}}}" in line
    assert '[0x4820] = {name = "TRACK_CONVEYOR_SENSORPOS_CALIBRATION_CLEAR"' in text  # spec name as spelled
    assert 'replies_by = {"type", {[0] = 0x4819, [1] = 0x481D}}' in text
    assert '[0x4812] = {name = "RACK_CONVEYOR_CALIBRATION_INQUIRE"' in text  # the spec's typo, kept
    assert "proto-probe 1.2.3" in text and '"rtl-22.07"' in text
    assert "@@" not in text


def test_the_output_is_the_template_plus_data() -> None:
    template = template_text()
    text = dissector_lua(PROFILE, __version__)
    pieces = re.split(r"@@[A-Z_0-9]+@@", template)
    position = 0
    for piece in pieces:  # every piece of the template, in order, unchanged
        found = text.find(piece, position)
        assert found >= 0
        position = found + len(piece)


def test_the_documented_ports_and_conveyor_fields_come_from_the_profile() -> None:
    assert wireshark_ports(PROFILE) == (6000, 6001, 7000, 5000)
    assert conveyor_fields(PROFILE) == ("conveyorID", "srcConveyorID", "dstConveyorID")
    text = dissector_lua(PROFILE, "x")
    assert 'local DEFAULT_PORTS = "6000,6001,7000,5000"' in text
    assert 'local CONVEYOR_FIELDS = {"conveyorID", "srcConveyorID", "dstConveyorID"}' in text


def test_a_message_added_to_a_profile_is_in_its_dissector() -> None:
    spec = dataclasses.replace(PROFILE.messages[0x4802], command=0x8202, name="NEW_LINE_INQUIRE", replies=(0x8203,))
    later = dataclasses.replace(PROFILE, messages={**PROFILE.messages, 0x8202: spec}, settings={"wireshark_ports": [9]})
    text = dissector_lua(later, "x")
    assert '[0x8202] = {name = "NEW_LINE_INQUIRE", kind = "request", replies = {0x8203}}' in text
    assert 'local DEFAULT_PORTS = "9"' in text


def test_a_template_slot_without_a_value_is_refused() -> None:
    with pytest.raises(ValueError, match="template slots without a value: NOPE"):
        dissector_lua(PROFILE, "x", template="local x = @@NOPE@@")


@pytest.mark.parametrize(
    ("text", "literal"),
    [
        ("plain", '"plain"'),
        ('a "b" \\ c', '"a \\"b\\" \\\\ c"'),
        ("line\nbreak", '"line\\010break"'),
        ("传送带", '"传送带"'),
    ],
)
def test_lua_string_literals(text: str, literal: str) -> None:
    assert lua_string(text) == literal


def test_the_command_writes_the_generated_file(cli: CliRunner, tmp_path: Path) -> None:
    out = tmp_path / "nrc.lua"
    proc = cli("dissector", "--out", str(out))
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, "", "")
    assert out.read_text(encoding="utf-8") == dissector_lua(PROFILE, __version__)
    to_stdout = cli("dissector", "--profile", "rtl-22.07", "--out", "-")
    assert to_stdout.returncode == 0 and to_stdout.stdout == out.read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--out", "/nonexistent/dir/nrc.lua"), "cannot write /nonexistent/dir/nrc.lua"),
        (("--profile", "rtl-99.99", "--out", "x.lua"), "unknown profile 'rtl-99.99'"),
        ((), "the following arguments are required: --out"),
    ],
)
def test_the_command_s_usage_errors(args: tuple[str, ...], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = cli_module.main(["dissector", *args])
    except SystemExit as stop:  # argparse's own errors
        code = int(stop.code or 0)
    assert code == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
