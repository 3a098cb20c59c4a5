"""The foundation's CLI as a user runs it: exit codes 0/1/2/3, one-line errors, never a traceback;
warnings on stderr as one line each, ``-v`` / ``-q`` before the command."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from proto_probe import cli as cli_module
from proto_probe.commands import catalog
from tests.helpers.cli import REPO, SRC, CliRunner

V4802 = "4e66001a48027b22726f626f74223a312c22636f6e7665796f724944223a317dbc32da21"


def no_traceback(proc: object) -> None:
    assert "Traceback" not in getattr(proc, "stderr", "")


def test_catalog_table_lists_every_message(cli: CliRunner) -> None:
    proc = cli("catalog")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ["command", "name", "kind", "replies", "schema"]
    assert "47 messages in profile rtl-22.07" in lines[-1]
    row = next(line for line in lines if line.startswith("0x4820"))
    assert "0x4819 if type=0, 0x481D if type=1" in row
    assert next(line for line in lines if line.startswith("0x4812")).split()[1] == "RACK_CONVEYOR_CALIBRATION_INQUIRE"


def test_catalog_json(cli: CliRunner) -> None:
    doc = json.loads(cli("catalog", "--json").stdout)
    by = {m["command"]: m for m in doc["messages"]}
    assert by["0x4810"]["replies"] == ["0x3C02"]
    assert by["0x4822"]["replies"] == [] and by["0x4822"]["kind"] == "request"
    assert by["0x4820"]["replies_by"] == {"field": "type", "map": {"0": "0x4819", "1": "0x481D"}}
    assert by["0x4837"]["moves_robot"] is True
    assert by["0x7267"]["kind"] == "reply" and by["0x2B03"]["kind"] == "push"
    for m in doc["messages"]:
        assert (Path(__file__).resolve().parents[1] / m["schema"]).is_file()


def test_unknown_profile_is_a_usage_error(cli: CliRunner) -> None:
    proc = cli("catalog", "--profile", "rtl-99.99")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "unknown profile 'rtl-99.99'" in proc.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("0x4802", '{"robot":1,"conveyorID":1}'), V4802),
        (("TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE", '{"robot":1,"conveyorID":1}'), V4802),
        (("4815",), "4e66000048157439fefa"),
        (("0x3c02", '{"result":true}'), "4e66000f3c027b22726573756c74223a747275657d28881408"),
    ],
)
def test_encode_prints_the_vector(cli: CliRunner, args: tuple[str, ...], expected: str) -> None:
    proc = cli("encode", *args)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == expected


def test_encode_from_stdin_keeps_the_newline(cli: CliRunner) -> None:
    proc = cli("encode", "0x4802", "-", input='{"robot":1,"conveyorID":1}\n')
    assert proc.returncode == 0
    assert bytes.fromhex(proc.stdout.strip())[2:4] == b"\x00\x1b"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("encode", "NOT_A_COMMAND"), "unknown command 'NOT_A_COMMAND'"),
        (("encode", "0x4802", "{robot: 1}"), "invalid JSON in payload"),
        (("validate", "0x9999", "{}"), "unknown command '0x9999'"),
        (("validate", "0x4802", "{oops"), "invalid JSON in payload"),
        (("decode", "--hex", "4e6g"), "malformed hex: non-hex character 'g'"),
        (("decode", "--hex", "4e6"), "malformed hex: odd number of hex digits"),
        (("decode",), "nothing to decode"),
        (("catalog", "--bogus"), "unrecognized arguments: --bogus"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli: CliRunner, args: tuple[str, ...], needle: str) -> None:
    proc = cli(*args)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert needle in proc.stderr
    assert proc.stderr.count("\n") == 1
    no_traceback(proc)


def test_encode_raw_allows_invalid_payloads(cli: CliRunner) -> None:
    proc = cli("encode", "0x4802", "{robot", "--raw")
    assert proc.returncode == 0
    assert bytes.fromhex(proc.stdout.strip())[6:-4] == b"{robot"


def test_validate_valid_and_invalid(cli: CliRunner, tmp_path: Path) -> None:
    ok = cli("validate", "0x4802", '{"robot":1,"conveyorID":1}')
    assert ok.returncode == 0 and ok.stdout.startswith("valid: 0x4802")
    bad = cli("validate", "0x4802", '{"robot":0,"conveyorID":"1","extra":true}')
    assert bad.returncode == 1
    lines = bad.stdout.splitlines()
    assert lines[0] == "invalid: 0x4802 TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE: 2 error(s), 1 warning(s)"
    assert "  error: robot: 0 is less than the minimum of 1" in lines
    assert "  error: conveyorID: '1' is not of type 'integer'" in lines
    assert "  warning: extra not documented (undocumented)" in lines
    path = tmp_path / "p.json"
    path.write_text('{"robot":1,"conveyorID":1}')
    assert cli("validate", "0x4802", str(path)).returncode == 0
    missing = cli("validate", "0x4802", str(tmp_path / "nope.json"))
    assert missing.returncode == 2 and "invalid JSON" in missing.stderr


def test_validate_lists_a_partial_set_as_warnings_and_exits_0(cli: CliRunner) -> None:
    partial = cli("validate", "0x4830", '{"robot":1,"conveyorID":1,"position":{"trackStartXPoint":1.5},"x":1}')
    assert partial.returncode == 0, partial.stdout
    lines = partial.stdout.splitlines()
    assert lines[0] == "valid: 0x4830 TRACK_CONVEYOR_POSITION_SET (rtl-22.07/0x4830.json), 7 warning(s)"
    assert "  warning: position.receLatestPos left out (a partial set)" in lines
    assert "  warning: x not documented (undocumented)" in lines
    no_identity = cli("validate", "0x4811", '{"robot":1,"conveyorID":1}')
    assert no_identity.returncode == 1
    assert "  error: 'posNum' is a required property" in no_identity.stdout.splitlines()


def test_decode_hex_text_and_jsonl(cli: CliRunner) -> None:
    text = cli("decode", "--hex", V4802)
    assert text.returncode == 0
    assert '0x4802 TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE {"robot":1,"conveyorID":1}' in text.stdout
    jl = cli("decode", "--hex", "ff " + V4802 + " 4e66", "--format", "jsonl")
    assert jl.returncode == 1  # the input held bytes that form no frame
    rows = [json.loads(line) for line in jl.stdout.splitlines()]
    assert [r["command"] for r in rows] == [None, "0x4802", None]
    assert rows[0]["raw"] == "ff" and rows[0]["error"].startswith("no sync")
    assert rows[1]["payload"] == {"robot": 1, "conveyorID": 1} and rows[1]["error"] is None
    assert rows[2]["raw"] == "4e66" and rows[2]["error"].startswith("truncated frame")
    assert all(set(r) >= {"t", "conn", "dir", "command", "name", "payload", "error"} for r in rows)


def test_decode_hex_reports_invalid_json_with_the_command(cli: CliRunner) -> None:
    frame = cli("encode", "0x4802", "{oops", "--raw").stdout.strip()
    row = json.loads(cli("decode", "--hex", frame, "--format", "jsonl").stdout)
    assert row["command"] == "0x4802" and row["payload"] is None
    assert row["error"].startswith("payload not JSON")


def test_no_command_prints_help_and_exits_2(cli: CliRunner) -> None:
    proc = cli()
    assert proc.returncode == 2 and "COMMAND" in proc.stderr


def test_every_listed_command_exists_and_shows_in_the_help(cli: CliRunner) -> None:
    proc = cli("--help")
    assert proc.returncode == 0
    for name in cli_module.COMMANDS:
        assert name in proc.stdout
        assert cli(name, "--help").returncode == 0


# -- internal errors: exit 3, one line, the traceback on request -----------------------------------


def _division_by_zero(args: object) -> int:
    return 1 // 0  # the bug


def test_an_internal_error_is_one_line_and_exit_3(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("PROTO_PROBE_DEBUG", raising=False)
    monkeypatch.setattr(catalog, "run", _division_by_zero)
    assert cli_module.main(["catalog"]) == 3
    err = capsys.readouterr().err
    assert err == (
        "proto-probe catalog: internal error: ZeroDivisionError: integer division or modulo by zero "
        "(set PROTO_PROBE_DEBUG=1 for the traceback)\n"
    )
    monkeypatch.setenv("PROTO_PROBE_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        cli_module.main(["catalog"])


def test_an_internal_error_of_a_real_process_shows_no_traceback_unless_asked(tmp_path: Path) -> None:
    (tmp_path / "sitecustomize.py").write_text(
        "import proto_probe.commands.catalog as catalog\n"
        "def run(args):\n"
        "    return {}['no such key']  # the bug\n"
        "catalog.run = run\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(tmp_path), str(SRC)))}
    env.pop("PROTO_PROBE_DEBUG", None)

    def run(**extra: str) -> subprocess.CompletedProcess[str]:
        command = [sys.executable, "-m", "proto_probe", "catalog"]
        return subprocess.run(command, capture_output=True, text=True, env={**env, **extra}, cwd=REPO, timeout=60)

    plain = run()
    assert plain.returncode == 3 and plain.stdout == ""
    assert plain.stderr == (
        "proto-probe catalog: internal error: KeyError: 'no such key' (set PROTO_PROBE_DEBUG=1 for the traceback)\n"
    )
    debug = run(PROTO_PROBE_DEBUG="1")
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "KeyError: 'no such key'" in debug.stderr


# -- logging: one line per warning on stderr, -v and -q before the command --------------------------


@pytest.fixture
def cut_recording(tmp_path: Path) -> Path:
    """A recording cut off before its first whole chunk: decoding it warns, and exits 0."""
    path = tmp_path / "cut.mcap"
    path.write_bytes((REPO / "captures" / "sim-scenarios.mcap").read_bytes()[:3000])
    return path


def test_a_warning_is_one_line_naming_the_command(cli: CliRunner, cut_recording: Path) -> None:
    proc = cli("decode", str(cut_recording))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == (
        f"proto-probe decode: warning: {cut_recording} is truncated (recording killed?): "
        "read 0 messages up to the last whole chunk\n"
    )


def test_quiet_silences_warnings(cli: CliRunner, cut_recording: Path) -> None:
    loud, quiet = cli("decode", str(cut_recording)), cli("-q", "decode", str(cut_recording))
    assert quiet.returncode == loud.returncode == 0
    assert quiet.stderr == "" and quiet.stdout == loud.stdout
    assert cli("--quiet", "decode", str(cut_recording)).stderr == ""


def test_verbose_shows_debug_messages(cli: CliRunner, tmp_path: Path) -> None:
    def certify(*options: str) -> subprocess.CompletedProcess[str]:
        scenario = ("--phases", "scenarios", "--scenario", "wait-point", "--record", str(tmp_path / "w.mcap"))
        return cli(*options, "certify", *scenario)

    verbose, plain = certify("-v"), certify()
    assert verbose.returncode == plain.returncode == 0, verbose.stderr
    # the built-in sim's log: every frame it receives, as debug messages
    assert "proto-probe certify: debug: conn 1: recv 0x4836 " in verbose.stderr
    assert "debug:" not in plain.stderr and "info:" not in plain.stderr


@pytest.mark.parametrize(
    ("argv", "level", "own"),
    [
        (["check", "x.mcap", "--quiet"], logging.WARNING, ("quiet", True)),
        (["-q", "check", "x.mcap"], logging.ERROR, ("quiet", False)),
        (["-q", "certify", "--quiet"], logging.ERROR, ("quiet", True)),
        (["--verbose", "sim"], logging.DEBUG, ("verbose", False)),
        (["sim", "-v"], logging.WARNING, ("verbose", True)),
        (["-v", "sim", "--verbose"], logging.DEBUG, ("verbose", True)),
    ],
)
def test_global_verbose_and_quiet_leave_the_commands_own_options_alone(
    argv: list[str], level: int, own: tuple[str, bool]
) -> None:
    args = cli_module.build_parser().parse_args(argv)
    assert args.log_level == level
    assert getattr(args, own[0]) is own[1]


def test_verbose_and_quiet_together_are_a_usage_error(cli: CliRunner) -> None:
    proc = cli("-v", "-q", "catalog")
    assert proc.returncode == 2 and "not allowed with argument" in proc.stderr and proc.stderr.count("\n") == 1


def test_main_leaves_the_logger_as_it_found_it(cut_recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    logger = logging.getLogger("proto_probe")
    handlers, level = list(logger.handlers), logger.level
    assert cli_module.main(["decode", str(cut_recording)]) == 0
    assert "proto-probe decode: warning: " in capsys.readouterr().err
    assert logger.handlers == handlers and logger.level == level
