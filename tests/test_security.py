"""Security: listeners on loopback unless told otherwise (and saying so when not), no eval/pickle/shell on
any input, reproduction files validated before anything is sent, no path from a recording ever written to."""

from __future__ import annotations

import json
import logging
import re
import shutil
import signal
import socket
from pathlib import Path

import pytest

from proto_probe.certify.driver import Sent
from proto_probe.certify.reproduction import ReproCase, Reproduction, _misfit, read_reproduction
from proto_probe.cli import build_parser
from proto_probe.commands._common import is_loopback, warn_beyond_loopback
from proto_probe.errors import UsageError
from tests.helpers.cli import REPO, CliRunner
from tests.helpers.hostile import attachment, mcap_file, metadata
from tests.helpers.processes import start_sim

# -- no eval, pickle or shell ---------------------------------------------------------------------------------

#: what no module may do with input: run it as code, unpickle it, hand it to a shell
FORBIDDEN = re.compile(
    r"\beval\(|\bexec\(|shell\s*=\s*True|os\.system\(|os\.popen\(|\bmarshal\b|yaml\.load\(|yaml\.unsafe_load|"
    r"yaml\.(Full|Unsafe)?Loader\b|\bpickle\b|__import__\("
)
#: the one exception, and why: the proxy's relay and its own recorder process (a child it forked) pass their
#: replies (counts, records already decoded) as pickles through a private pipe; no byte from a peer or a file
#: is ever unpickled (the relay's sockets go to the recorder as raw bytes in the shared buffer, feed.py)
#: and the one YAML call with an explicit loader: `protocol.resources.load_yaml`, whose loader is fixed at import
#: to PyYAML's CSafeLoader or SafeLoader (tested below)
ALLOWED = {("proxy/feed.py", "pickle"), ("protocol/resources.py", "yaml.load(")}


def forbidden_uses(root: Path) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for match in FORBIDDEN.finditer(line):
                if (rel, match.group(0)) not in ALLOWED:
                    out.append(f"{rel}:{number}: {line.strip()}")
    return out


def test_no_module_evals_unpickles_or_shells_out() -> None:
    assert forbidden_uses(REPO / "src" / "proto_probe") == []


def test_the_pickle_exception_reads_only_the_private_pipe() -> None:
    text = (REPO / "src" / "proto_probe" / "proxy" / "feed.py").read_text(encoding="utf-8")
    assert text.count("pickle.loads(") == 1 and "class ReplyReader" in text


def test_the_one_yaml_load_uses_a_safe_loader() -> None:
    import yaml

    from proto_probe.protocol import resources

    assert resources._LOADER in (yaml.SafeLoader, getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    with pytest.raises(yaml.YAMLError):
        resources.load_yaml("!!python/object/apply:os.system ['true']")


def test_the_grep_finds_what_it_looks_for(tmp_path: Path) -> None:
    tree = tmp_path / "proto_probe"
    shutil.copytree(REPO / "src" / "proto_probe", tree, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
    for i, planted in enumerate(["eval(text)", "subprocess.run(cmd, shell=True)", "import pickle", "os.system(x)"]):
        (tree / "wire" / f"planted{i}.py").write_text(planted + "\n")
    assert len(forbidden_uses(tree)) == 4


# -- listeners --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.0.0.2", True),
        ("::1", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("::", False),
        ("192.168.1.5", False),
        ("fe80::1%eth0", False),
        ("10.0.0.2", False),
    ],
)
def test_what_counts_as_loopback(host: str, loopback: bool, caplog: pytest.LogCaptureFixture) -> None:
    assert is_loopback(host) is loopback
    with caplog.at_level(logging.WARNING, logger="proto_probe"):
        warn_beyond_loopback(host, 6001)
    warned = [r.getMessage() for r in caplog.records]
    assert warned == ([] if loopback else [warned[0]])
    if not loopback:
        assert warned[0].startswith(f"warning: listening on {host}:6001, beyond the loopback interface")


@pytest.mark.parametrize(
    ("command", "option", "default"), [("sim", "host", "127.0.0.1"), ("proxy", "listen", "127.0.0.1:6001")]
)
def test_listeners_default_to_loopback(command: str, option: str, default: str) -> None:
    args = ["--upstream", "127.0.0.1:1", "--record", "x.mcap"] if command == "proxy" else []
    assert getattr(build_parser().parse_args([command, *args]), option) == default


def test_a_sim_on_loopback_says_nothing_on_stderr() -> None:
    proc, address = start_sim()
    try:
        assert address.startswith("127.0.0.1:")
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert "beyond the loopback" not in err


# -- reproduction files are validated before anything is sent -------------------------------------------------


def valid_reproduction() -> dict[str, object]:
    steps = (
        Sent(0x4836, {"robot": 1, "conveyorID": 1}),
        Sent(0x4801, {"robot": 1}, invalid=True),
        Sent(raw=bytes.fromhex("4e66000148"), label="a cut frame"),
        Sent(idle=3.0),
    )
    return Reproduction("rtl-22.07", 3, "127.0.0.1:6001", {"robot": 1}, (ReproCase("x", steps),)).to_json()


def test_what_certify_writes_fits_the_schema() -> None:
    assert _misfit(valid_reproduction()) is None


def step(**fields: object) -> dict[str, object]:
    doc = valid_reproduction()
    doc["cases"] = [{"name": "x", "steps": [fields]}]
    return doc


@pytest.mark.parametrize(
    ("doc", "said"),
    [
        (step(idle=1e308), "at cases/0/steps/0"),  # a wait of forever
        (step(idle=-1), "at cases/0/steps/0"),
        (step(command="0x4802; rm -rf /", payload={}), "at cases/0/steps/0"),
        (step(raw="zz"), "at cases/0/steps/0"),
        (step(command="0x4802", payload={}, expect={"severity": "fatal"}), "at cases/0/steps/0"),
        ({**valid_reproduction(), "profile": "../../etc"}, "at profile"),
        ({**valid_reproduction(), "cases": {"name": "x"}}, "at cases"),
        ({**valid_reproduction(), "cases": [{"name": "x", "steps": ["0x4802"]}]}, "at cases/0/steps/0"),
    ],
)
def test_a_misfit_reproduction_is_refused_saying_where(doc: dict[str, object], said: str, tmp_path: Path) -> None:
    path = tmp_path / "repro.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(UsageError) as err:
        read_reproduction(path)
    assert "does not fit its schema" in str(err.value) and said in str(err.value) and "\n" not in str(err.value)


def test_a_misfit_reproduction_is_one_line_exit_2_and_nothing_is_sent(tmp_path: Path, cli: CliRunner) -> None:
    path = tmp_path / "repro.json"
    path.write_text(json.dumps(step(idle=1e308)))
    with socket.create_server(("127.0.0.1", 0)) as controller:
        controller.setblocking(False)
        port = controller.getsockname()[1]
        proc = cli("certify", f"127.0.0.1:{port}", "--reproduce", str(path), "--record", str(tmp_path / "r.mcap"))
        with pytest.raises(BlockingIOError):
            controller.accept()  # no connection was ever made
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "does not fit its schema" in proc.stderr


def test_a_reproduction_nested_too_deep_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    text = json.dumps(step(command="0x4802", payload="HOLE")).replace('"HOLE"', "[" * 100_000 + "]" * 100_000)
    path.write_text(text)
    with pytest.raises(UsageError, match=r"not JSON|nested too deep"):
        read_reproduction(path)


# -- no path from a recording or capture is written to ----------------------------------------------------------


def test_names_and_paths_inside_a_recording_are_never_written_to(tmp_path: Path, cli: CliRunner) -> None:
    victims = [tmp_path / "victim" / name for name in ("meta", "attachment", "value", "record.mcap", "report.json")]
    recording = tmp_path / "hostile.mcap"
    recording.write_bytes(
        mcap_file(
            metadata("proto-probe", {"record": str(victims[3]), "report": str(victims[4]), "profile": "rtl-22.07"}),
            metadata(str(victims[0]), {"path": str(victims[2])}),
            attachment(str(victims[1]), b"written?"),
            attachment("../../" + victims[1].name, b"written?"),
            finished=True,
        )
    )
    report = tmp_path / "out" / "report.json"
    report.parent.mkdir()
    for args in (("decode", str(recording), "--format", "jsonl"), ("check", str(recording), "--report", str(report))):
        proc = cli(*args)
        assert proc.returncode in (0, 1), proc.stderr
    assert not (tmp_path / "victim").exists()
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["hostile.mcap", "report.json"]
