"""`proto-probe encode` of any 16-bit command word: the spec page's own test vectors byte for byte, a note
on stderr for a word the profile does not know, a usage error for what is no 16-bit word.

Run in process (`cli.main`), but for one run as a real process."""

from __future__ import annotations

import io

import pytest

from proto_probe import cli as cli_module
from tests.helpers.cli import CliRunner
from tests.wire.test_frame import IDS, VECTORS

NOTE = "proto-probe encode: note: command word 0x2001 is not in profile rtl-22.07: encoded as given\n"
V2001 = "4e66001620017b22726f626f74223a312c22737461747573223a307d53ddeb72\n"


def encode(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = cli_module.main(["encode", *args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(("command", "payload", "hexframe"), VECTORS, ids=IDS)
def test_every_vector_of_the_spec_page_encodes_byte_for_byte(
    command: int,
    payload: bytes,
    hexframe: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(payload.decode("utf-8")))
    assert encode(capsys, f"{command:#06x}", "-", "--spaced") == (0, hexframe + "\n", NOTE if command == 0x2001 else "")


def test_a_word_the_profile_does_not_know_encodes_with_a_note_on_stderr(cli: CliRunner) -> None:
    proc = cli("encode", "2001", '{"robot":1,"status":0}')
    assert (proc.returncode, proc.stdout, proc.stderr) == (0, V2001, NOTE)


def test_the_note_is_a_warning_that_quiet_silences(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_module.main(["-q", "encode", "0x2001", '{"robot":1,"status":0}']) == 0
    assert capsys.readouterr() == (V2001, "")


@pytest.mark.parametrize("word", ["0x0000", "0xffff", "0xFFFF", "ffff", "0X4802"])
def test_the_whole_16_bit_range_encodes(word: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = encode(capsys, word)
    assert code == 0
    assert bytes.fromhex(out)[4:6] == int(word, 16).to_bytes(2, "big")


@pytest.mark.parametrize(
    ("word", "needle"),
    [
        ("0x10000", "command word out of range: expected 0x0000-0xFFFF, got '0x10000'"),
        ("123456", "command word out of range"),
        ("-1", "unknown command '-1'"),
        ("-0x1", "unknown command '-0x1'"),
        ("0x", "unknown command '0x'"),
        ("48_02", "unknown command '48_02'"),
        ("NOT_A_COMMAND", "unknown command 'NOT_A_COMMAND'"),
    ],
)
def test_what_is_no_16_bit_word_stays_a_usage_error(word: str, needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = encode(capsys, "--", word)
    assert (code, out) == (2, "")
    assert needle in err and err.count("\n") == 1
