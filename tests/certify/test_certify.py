"""``proto-probe certify`` end to end against the real sim: the clean sim passes, every fault of the
sim is reported on its command word, the same seed sends the same requests, failures are shrunk
into reproduction files that re-find them, only the allowed ids are ever touched, Ctrl-C still
writes the report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from proto_probe.capture.sources import read_records
from proto_probe.protocol.catalog import hexword, load_profile
from proto_probe.sim.faults import FAULTS, Fault
from proto_probe.sim.server import running_sim
from proto_probe.trace.records import Direction, Record
from proto_probe.wire.frame import HEADER_SIZE, SYNC, DecodeError, Frame, parse_payload
from tests.helpers.cli import REPO, SRC, CliRunner
from tests.helpers.processes import c2s_payloads, certify_proc

PROFILE = load_profile()
#: small runs: every phase, a few examples, a short idle (the sweep's own heartbeat checks 0x7266)
QUICK = ("--seed", "1", "--examples", "3", "--idle", "0.2")


@contextmanager
def sim_target(*faults: str, **kw: Any) -> Iterator[str]:
    with running_sim(faults=faults, **kw) as sim:
        yield sim.address


def run_against(tmp: Path, name: str, faults: tuple[str, ...], *args: str) -> tuple[int, dict[str, Any], str]:
    report = tmp / f"{name}.json"
    with sim_target(*faults) as address:
        proc = certify_proc(address, *args, "--record", str(tmp / f"{name}.mcap"), "--report", str(report))
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, json.loads(report.read_text()), proc.stderr


# -- the clean sim ----------------------------------------------------------------------------------


def test_the_default_run_passes_the_built_in_sim(tmp_path: Path) -> None:
    report, junit, md = tmp_path / "r.json", tmp_path / "r.xml", tmp_path / "r.md"
    work = tmp_path / "work"
    work.mkdir()
    proc = certify_proc("--seed", "7", "--report", str(report), "--junit", str(junit), cwd=work)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    [recording] = work.iterdir()  # the timestamped recording, and nothing else (no .hypothesis)
    assert recording.name.startswith("certify-") and recording.suffix == ".mcap"
    heartbeats = [r for r in read_records(recording, PROFILE) if r.dir == Direction.C2S and r.command == 0x7266]
    assert len(heartbeats) >= 4  # across the keep-alive idle (3 s, the built-in sim drops at 2 s)
    assert "seed 7" in proc.stderr.splitlines()[0]  # printed at the start
    doc = json.loads(report.read_text())
    assert [f for f in doc["findings"] if f["severity"] == "error"] == []
    assert (doc["tool"], doc["command"], doc["profile"], doc["seed"], doc["verdict"]) == (
        "proto-probe",
        "certify",
        "rtl-22.07",
        7,
        "pass",
    )
    assert doc["builtin_sim"] is True and doc["target"].startswith("127.0.0.1:")
    assert {p: v["status"] for p, v in doc["phases"].items()} == dict.fromkeys(
        ("scenarios", "exploration", "robustness"), "done"
    )
    # each phase's first record in the recording (the HTML timeline marks it), in the phases' order
    firsts = [v["first_record"] for v in doc["phases"].values()]
    seqs = {r.seq for r in read_records(recording, PROFILE)}
    assert firsts == sorted(set(firsts)) and all(n in seqs for n in firsts), firsts
    assert doc["budget"]["cut"] == {} and doc["exploration"]["examples"] >= 100  # the time budget cuts nothing
    sent = {k for k, v in doc["coverage"]["commands"].items() if v.get("sent")}
    requests = {m.hex for m in PROFILE if m.kind == "request" and not m.moves_robot}
    assert requests <= sent  # every request the robot allows was exercised
    assert doc["coverage"]["rules"]["MODEL-SET-INQUIRE"]["checked"] > 0
    assert doc["coverage"]["rules"]["PAIR-REPLY"]["checked"] > 1000
    units = {u["id"]: u["status"] for u in doc["units"]}
    assert units["move-to-taught"] == "skipped" and units["heartbeat-keepalive"] == "pass"
    suite = ET.parse(junit).getroot()
    assert suite.tag == "testsuites" and int(suite.get("failures", "-1")) == 0
    assert {c.get("name") for c in suite.iter("testcase")} >= {"REPLY-SCHEMA", "MODEL-COPY", "ROBUST-STATE"}
    assert (
        certify_proc(
            "--seed",
            "7",
            "--phases",
            "scenarios",
            "--scenario",
            "sweep",
            "--record",
            str(tmp_path / "m.mcap"),
            "--report",
            str(md),
        ).returncode
        == 0
    )
    assert md.read_text().startswith("#")


def test_robustness_needs_no_new_connection_after_an_ignored_invalid_request(tmp_path: Path) -> None:
    # the sim ignores every invalid request; the read-back right after asks the same inquiry
    # again on the same connection: its reply is its own, nothing fails, nothing is unsolicited
    report, record = tmp_path / "r.json", tmp_path / "r.mcap"
    proc = certify_proc(
        "--seed", "3", "--phases", "robustness", "--strict", "--record", str(record), "--report", str(report)
    )
    doc = json.loads(report.read_text())
    assert proc.returncode == 0 and doc["findings"] == [], doc["findings"]
    records = list(read_records(record, PROFILE))
    assert {r.conn for r in records} == {1}
    assert doc["coverage"]["rules"]["PAIR-REPLY"]["failed"] == 0
    ignored = [c for c in doc["robustness"] if c["reaction"] == "ignored it" and "with" in c["case"]]
    assert len(ignored) > 10


# -- every fault of the sim -------------------------------------------------------------------------

DEFECTS = [f for f in FAULTS if not f.stress]
STRESSES = [f for f in FAULTS if f.stress]


def _fault_args(fault: Fault) -> tuple[str, ...]:
    if fault.name == "coalesce-replies":  # each reply held back 50 ms: fewer requests, every phase
        return (*QUICK, "--scenario", "sweep", "--scenario", "copy-clear", "--examples", "1", "--steps", "10")
    return QUICK


@pytest.fixture(scope="module")
def fault_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[int, dict[str, Any], str]]:
    """One certify run per fault of the sim, four at a time (each in its own process and sim)."""
    tmp = tmp_path_factory.mktemp("faults")
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {f.name: pool.submit(run_against, tmp, f.name, (f.name,), *_fault_args(f)) for f in FAULTS}
        return {name: future.result() for name, future in futures.items()}


@pytest.mark.parametrize("fault", DEFECTS, ids=lambda f: f.name)
def test_every_fault_is_reported_on_its_command(fault: Fault, fault_runs: dict[str, Any]) -> None:
    code, doc, _ = fault_runs[fault.name]
    findings = doc["findings"]
    if fault.command is None:  # close-on-malformed: named by the malformed frame certify sent
        closed = [f for f in findings if f["rule"] in ("CONN-CLOSED-ON-MALFORMED", "ROBUST-DISCONNECT")]
        assert closed, findings
        assert any(f["command"] == "0x4812" for f in closed)  # the bad-CRC 0x4812 frame
        assert all(f["severity"] == "warning" for f in closed) and code == 0  # undocumented: a warning
        strict = [f for f in findings if f["severity"] == "error"]
        assert strict == [], strict
        return
    named = [f for f in findings if f["command"] == hexword(fault.command)]
    assert named, (fault.name, findings)
    assert code == (1 if any(f["severity"] == "error" for f in findings) else 0)
    for f in named:
        assert f["evidence"]["frames"] and f["evidence"]["recording"].endswith(f"{fault.name}.mcap")


@pytest.mark.parametrize("fault", STRESSES, ids=lambda f: f.name)
def test_stresses_are_not_defects(fault: Fault, fault_runs: dict[str, Any]) -> None:
    code, doc, _ = fault_runs[fault.name]
    assert (code, doc["verdict"], doc["findings"]) == (0, "pass", [])


def test_evidence_frames_are_in_the_recording(fault_runs: dict[str, Any], tmp_path_factory: Any) -> None:
    _, doc, _ = fault_runs["reply-wrong-type"]
    [finding] = [f for f in doc["findings"] if f["command"] == "0x4808"]
    records = {r.seq: r for r in read_records(finding["evidence"]["recording"], PROFILE)}
    shown = [records[n] for n in finding["evidence"]["frames"]]
    assert any(r.dir == Direction.S2C and r.command == 0x4808 for r in shown)


# -- seeds and reproduction -------------------------------------------------------------------------


def test_the_same_seed_sends_the_same_requests(tmp_path: Path) -> None:
    args = ("--examples", "6", "--phases", "exploration,robustness", "--idle", "0.2")
    runs = {}
    for name, seed in (("a", "11"), ("b", "11"), ("c", "12")):
        code, _, _ = run_against(tmp_path, name, (), "--seed", seed, *args)
        assert code == 0
        runs[name] = c2s_payloads(tmp_path / f"{name}.mcap")
    assert len(runs["a"]) > 300
    assert runs["a"] == runs["b"]
    assert runs["a"] != runs["c"]


def test_a_failure_is_shrunk_and_its_reproduction_refinds_it(tmp_path: Path) -> None:
    exploration = ("--seed", "3", "--phases", "exploration", "--examples", "60", "--max-time", "0")

    def reproduction(name: str, *args: str) -> tuple[dict[str, Any], Path]:
        code, doc, _ = run_against(tmp_path, name, ("copy-noop",), *exploration, *args)
        assert code == 1
        path = Path(doc["reproduction"])
        repro: dict[str, Any] = json.loads(path.read_text())
        assert repro["kind"] == "certify-reproduction" and repro["seed"] == 3
        return repro, path

    # the same seed finds the same failing example; without time to shrink it stays as found
    unshrunk = reproduction("unshrunk", "--shrink-time", "0")[0]["cases"][0]
    repro, repro_path = reproduction("found", "--shrink-time", "120")
    [case] = repro["cases"]
    assert case["name"] == "exploration (shrunk)" and any(f["command"] == "0x4835" for f in case["findings"])

    # shrinking is budgeted by time, so how far it gets depends on the machine: shorter it must be, in the
    # requests the example chose (the keep-alive's heartbeats among its steps come with the clock: a
    # loaded machine's slower run holds more of them)
    def chosen(steps: list[dict[str, Any]]) -> int:
        return sum(s["command"] != "0x7266" for s in steps)

    assert chosen(case["steps"]) < chosen(unshrunk["steps"]), (len(case["steps"]), len(unshrunk["steps"]))
    again, redoc, _ = run_against(tmp_path, "again", ("copy-noop",), "--reproduce", str(repro_path))
    assert again == 1 and redoc["seed"] == 3
    assert any(f["command"] == "0x4835" and f["rule"] in ("STATE-COPY", "MODEL-COPY") for f in redoc["findings"])
    sent = [(c, p) for c, p in c2s_payloads(tmp_path / "again.mcap")]
    assert sent == [(int(s["command"], 16), s["payload"]) for s in case["steps"] if s["command"] != "0x7266"]
    clean, _, _ = run_against(tmp_path, "clean", (), "--reproduce", str(repro_path))
    assert clean == 0


def test_a_bad_reproduction_file_is_a_usage_error(tmp_path: Path, cli: CliRunner) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "something else"}')
    proc = cli("certify", "127.0.0.1:1", "--reproduce", str(bad))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "not a certify reproduction" in proc.stderr
    other = tmp_path / "other.json"
    other.write_text(
        json.dumps(
            {
                "kind": "certify-reproduction",
                "version": 1,
                "profile": "rtl-22.07",
                "cases": [{"name": "x", "steps": [{"command": "0x4836", "payload": {"robot": 1, "conveyorID": 3}}]}],
            }
        )
    )
    with sim_target() as address:
        proc = cli("certify", address, "--reproduce", str(other), "--record", str(tmp_path / "o.mcap"))
    assert proc.returncode == 2 and "conveyorID 3" in proc.stderr and "Traceback" not in proc.stderr


# -- safety -----------------------------------------------------------------------------------------


def _ids_of(record: Record) -> tuple[int, Any]:
    """A c2s record's command and payload; for broken frames the payload their header declares."""
    item = record.item
    if isinstance(item, Frame):
        return item.command, parse_payload(item)[0]
    assert isinstance(item, DecodeError)
    raw = item.raw
    if raw[:2] != SYNC or len(raw) < HEADER_SIZE:
        assert SYNC[:1] not in raw  # garbage never holds a sync byte
        return -1, None
    length = int.from_bytes(raw[2:4], "big")
    try:
        payload = json.loads(raw[HEADER_SIZE : HEADER_SIZE + length])
    except ValueError:
        payload = None
    return int.from_bytes(raw[4:6], "big"), payload


@pytest.mark.parametrize("motion", [False, True], ids=["no-motion", "allow-motion"])
def test_only_the_given_ids_are_ever_touched(motion: bool, tmp_path: Path) -> None:
    args = ["--seed", "5", "--examples", "8", "--idle", "0.2", "--robot", "2", "--conveyor", "3", "--conveyor", "5"]
    code, doc, _ = run_against(tmp_path, "safe", (), *args, *(["--allow-motion"] if motion else []))
    assert code == 0, doc["findings"]
    fields = {f for m in PROFILE for f in m.conveyor_fields}
    seen: set[int] = set()
    for record in read_records(tmp_path / "safe.mcap", PROFILE):
        if record.dir != Direction.C2S or not isinstance(record.item, Frame | DecodeError):
            continue
        command, payload = _ids_of(record)
        seen.add(command)
        if isinstance(payload, dict):
            assert payload.get("robot", 2) == 2, (record.seq, payload)
            for key in fields & payload.keys():
                assert payload[key] in (3, 5), (record.seq, payload)
        elif command >= 0:  # a broken payload: only read-only inquiries, and they still spell our ids
            assert command in (0x4812, 0x4802), record
    moving = {m.command for m in PROFILE if m.moves_robot}
    assert (moving <= seen) if motion else not (moving & seen)


def test_ids_outside_the_profile_range_are_refused(cli: CliRunner) -> None:
    for args, needle in (
        (("--conveyor", "10"), "--conveyor 10 is out of range 1-9"),
        (("--robot", "5"), "--robot 5 is out of range 1-4"),
        (("--conveyor", "8", "--conveyor", "8"), "each only once"),
        (("--phases", "bogus"), "unknown phase(s) bogus"),
    ):
        proc = cli("certify", "127.0.0.1:1", *args)
        assert proc.returncode == 2 and needle in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


# -- the command line -------------------------------------------------------------------------------


def test_an_unreachable_target_is_one_line_and_exit_2(cli: CliRunner, tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    record = tmp_path / "never.mcap"
    proc = cli("certify", f"127.0.0.1:{port}", "--record", str(record))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert f"cannot connect to 127.0.0.1:{port}" in proc.stderr and not record.exists()
    for target in ("nohost", "host:0", "host:99999", ":6001"):
        proc = cli("certify", target)
        assert proc.returncode == 2 and "expected HOST:PORT" in proc.stderr


def test_ctrl_c_stops_and_still_writes_the_report(tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "proto_probe",
            "certify",
            "--seed",
            "1",
            "--examples",
            "100000",
            "--record",
            str(tmp_path / "i.mcap"),
            "--report",
            str(report),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )
    assert proc.stderr is not None
    for line in proc.stderr:  # wait until exploration is under way
        if "exploration: example 10" in line:
            break
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    doc = json.loads(report.read_text())
    assert doc["interrupted"] is True and doc["phases"]["exploration"]["status"] == "interrupted"
    assert doc["phases"]["scenarios"]["status"] == "done" and "robustness" not in doc["phases"]
    assert sum(1 for _ in read_records(tmp_path / "i.mcap", PROFILE)) > 500
    assert "verdict:" in out


def test_a_target_that_goes_away_ends_the_run_with_a_report(tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    sim = subprocess.Popen(
        [sys.executable, "-m", "proto_probe", "sim", "--port", "0"], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert sim.stdout is not None
        address = sim.stdout.readline().split()[-1]  # "sim listening on HOST:PORT"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "proto_probe",
                "certify",
                address,
                "--seed",
                "1",
                "--examples",
                "100000",
                "--idle",
                "0.2",
                "--record",
                str(tmp_path / "g.mcap"),
                "--report",
                str(report),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
        )
        assert proc.stderr is not None
        for line in proc.stderr:
            if "exploration: example 10" in line:
                break
    finally:
        sim.kill()  # a controller switched off: the connection resets, new ones are refused
        sim.wait()
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert "refuses a new one" in err.splitlines()[-1] and "Traceback" not in err
    doc = json.loads(report.read_text())
    assert "target_lost" in doc and doc["phases"]["exploration"]["status"] == "target lost"
    assert "verdict:" in out
