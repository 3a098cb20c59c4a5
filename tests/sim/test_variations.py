"""The sim's variations (sim/variation.py): legitimate readings of the spec other than the sim's
own.  Each one's effect on the wire is tested here; the matrix (certify and check against every
variation and a few combinations, every fault still caught under each) follows below."""

from __future__ import annotations

import json
import math
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from proto_probe.certify.options import CertifyOptions
from proto_probe.certify.run import Certification
from proto_probe.check.files import check_files
from proto_probe.check.findings import Finding
from proto_probe.errors import UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.sim.faults import FAULTS
from proto_probe.sim.reply import EXTRA_FIELD, Reply
from proto_probe.sim.server import running_sim
from proto_probe.sim.variation import BY_NAME, VARIATIONS, Variation, VariationSpec, parse_variations
from tests.helpers.captures import write_mcap
from tests.helpers.cli import CliRunner
from tests.helpers.sim_session import CHECK_TIMEOUT, EXPECTED, MALFORMED, commissioning, run_session
from tests.helpers.simclient import HEARTBEAT, HEARTBEAT_REPLY, SimClient, ids

# -- the registry and its spelling ------------------------------------------------------------------


def test_parse_variations_spells_every_switch() -> None:
    assert parse_variations([]) == Variation()
    assert parse_variations(["latency=0.3", "pretty"]) == Variation(latency=0.3, pretty=True)
    assert parse_variations(["partial-sets"]).partial_sets == "reject"
    assert parse_variations(["degrees=ratio"]).names == ("degrees=ratio",)
    for bad in (["nope"], ["latency=x"], ["latency=-1"], ["pretty=yes"], ["degrees=grad"], ["latency"]):
        if bad == ["latency"]:
            assert parse_variations(bad).latency == 0.3  # a bare name means the switched value
            continue
        with pytest.raises(UsageError):
            parse_variations(bad)


def test_the_cli_lists_and_refuses_variations(cli: CliRunner) -> None:
    listed = cli("sim", "--list-variations")
    assert listed.returncode == 0
    assert [line.split()[0].split("=")[0] for line in listed.stdout.splitlines()] == [v.name for v in VARIATIONS]
    bad = cli("sim", "--vary", "nope", "--port", "0")
    assert bad.returncode == 2 and "unknown variation 'nope'" in bad.stderr and "Traceback" not in bad.stderr


def test_the_sim_process_takes_variations() -> None:
    """``proto-probe sim --vary``: the latency and the pretty replies end to end, from the process."""
    from tests.helpers.processes import start_sim

    proc, address = start_sim("--vary", "latency=0.2", "--vary", "pretty")
    try:
        with SimClient(address) as client:
            start = time.monotonic()
            client.send(HEARTBEAT, {"time": 5})
            got = client.read()
            elapsed = time.monotonic() - start
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    assert got.frame.payload == b'{\n  "time": 5\n}\n' and elapsed >= 0.2
    assert proc.returncode == 0


# -- each variation on the wire ---------------------------------------------------------------------


def test_latency_delays_every_reply_and_keeps_their_order() -> None:
    latency = 0.2
    with running_sim(variation=Variation(latency=latency)) as sim, SimClient(sim.address) as client:
        start = time.monotonic()
        client.send(0x4802, ids())
        client.send(HEARTBEAT, {"time": 7})
        client.send(0x4805, ids())
        got = [client.read() for _ in range(3)]
        elapsed = time.monotonic() - start
    assert [g.command for g in got] == [0x4803, HEARTBEAT_REPLY, 0x4806]
    assert elapsed >= latency


def _reply(variation: Variation, command: int = 0x4806) -> bytes:
    payload = {"conveyorID": 2, "detectSrc": {"type": 0, "visionID": 1}, "robot": 1, "speed": 1.5}
    return Reply(command, payload).text(variation)


PLAIN = _reply(Variation())


def _pretty() -> None:
    text = _reply(Variation(pretty=True))
    assert text.endswith(b"}\n") and b'\n  "detectSrc": {\n    "type": 0,' in text
    assert json.loads(text) == json.loads(PLAIN)
    with running_sim(variation=Variation(pretty=True)) as sim, SimClient(sim.address) as client:
        client.send(0x4802, ids())
        got = client.read()  # decoded by FrameDecoder: the declared length counts the newline
    assert got.frame.payload.endswith(b"\n") and got.payload["robot"] == 1 and not client.errors


def _key_order() -> None:
    text = _reply(Variation(key_order=True))
    assert text == b'{"speed":1.5,"robot":1,"detectSrc":{"visionID":1,"type":0},"conveyorID":2}'
    assert json.loads(text) == json.loads(PLAIN)


def _float_ints() -> None:
    text = _reply(Variation(float_ints=True))
    assert text == b'{"conveyorID":2.0,"detectSrc":{"type":0.0,"visionID":1.0},"robot":1.0,"speed":1.5}'
    with running_sim(variation=Variation(float_ints=True)) as sim, SimClient(sim.address) as client:
        client.send(0x7266, {"time": 12})
        assert client.read().frame.payload == b'{"time":12.0}'  # the echo too


def _extra_field() -> None:
    doc = json.loads(_reply(Variation(extra_field=True)))
    assert doc.pop(EXTRA_FIELD[0]) == EXTRA_FIELD[1] and doc == json.loads(PLAIN)
    assert EXTRA_FIELD[0] not in load_profile().messages[0x4806].schema["properties"]


def _latency() -> None:
    test_latency_delays_every_reply_and_keeps_their_order()


#: a wait point inside the schema but outside the domain (an angle of 4 rad, beyond pi)
OUTSIDE_WAIT = {**ids(), "delayDetectTime": 0.5, "isWait": True, "pos": [1.0, 2.0, 3.0, 4.0, 0.0, 0.0]}


def _ignore_outside_domain() -> None:
    for variation, stored in ((Variation(), True), (Variation(ignore_outside_domain=True), False)):
        with running_sim(variation=variation) as sim, SimClient(sim.address) as client:
            client.assert_unanswered(0x483A, OUTSIDE_WAIT)
            got = client.request(0x483B, ids(), 0x483C)
        assert (got["isWait"] is True) == stored, (variation, got)


def _partial_sets() -> None:
    partial = {**ids(), "conveyor": {"userCoord": 6}}
    for variation, stored in ((Variation(), True), (Variation(partial_sets="reject"), False)):
        with running_sim(variation=variation) as sim, SimClient(sim.address) as client:
            client.assert_unanswered(0x4801, partial)
            got = client.request(0x4802, ids(), 0x4803)
        assert (got["conveyor"]["userCoord"] == 6) == stored, (variation, got)


def _degrees() -> None:
    angle = 0.1  # 5.729577951308233 by math.degrees, 5.729577951308232 by x * 180 / pi
    assert math.degrees(angle) != angle * 180 / math.pi
    for variation, expected in (
        (Variation(), math.degrees(angle)),
        (Variation(degrees="ratio"), angle * 180 / math.pi),
    ):
        with running_sim(variation=variation) as sim, SimClient(sim.address) as client:
            client.send(0x4823, {**ids(), "sensorPos": {"X": 0.0, "Y": 0.0, "Z": 0.0, "A": angle, "B": 0.0, "C": 0.0}})
            got = client.request(0x4816, ids(), 0x4817)
        assert got["sensorPosDeg"]["A"] == expected


#: each variation's effect on the wire; a variation added to the registry without one fails below
ON_THE_WIRE: dict[str, Callable[[], None]] = {
    "pretty": _pretty,
    "key-order": _key_order,
    "float-ints": _float_ints,
    "extra-field": _extra_field,
    "latency": _latency,
    "ignore-outside-domain": _ignore_outside_domain,
    "partial-sets": _partial_sets,
    "degrees": _degrees,
}


@pytest.mark.parametrize("spec", VARIATIONS, ids=[v.name for v in VARIATIONS])
def test_each_variation_on_the_wire(spec: VariationSpec) -> None:
    assert spec.name in ON_THE_WIRE, f"variation {spec.name} has no test of its effect on the wire"
    ON_THE_WIRE[spec.name]()


# -- the matrix: certify and check against every variation, every fault caught under each -----------
#
# Each run (a certify run, or a commissioning session against faulty sims recorded and checked, the
# path of tests/check/test_check_sim.py) gets a process of its own: the runs mostly wait on the wire, so
# they go side by side, and in separate processes none slows another's replies down (split-replies
# writes a byte at a time) nor shares Hypothesis between threads.
#
# To keep faults x variations affordable, faults that cannot meet share a session (SHARED_SESSIONS):
# their expected findings are distinct, so each one is seen to be caught (not another fault of its
# session), and no error beyond theirs may appear.  tests/check/test_check_sim.py runs each fault alone.

#: the latency the matrix runs with: small, so that the matrix stays fast
MATRIX_LATENCY = 0.02
WORKERS = 4


def switched(spec: VariationSpec) -> dict[str, Any]:
    """The `Variation` fields of one registry entry switched on (latency kept small)."""
    return {spec.field: MATRIX_LATENCY if spec.name == "latency" else spec.value(None)}


COMBINATIONS = (
    ("pretty", "float-ints", "extra-field"),
    ("key-order", "latency"),
    ("degrees", "partial-sets", "ignore-outside-domain"),
)
MATRIX: dict[str, Variation] = {
    **{spec.name: Variation(**switched(spec)) for spec in VARIATIONS},
    **{
        "+".join(names): Variation(**{k: v for n in names for k, v in switched(BY_NAME[n]).items()})
        for names in COMBINATIONS
    },
}
#: certify, reduced: a fixed seed, few examples and steps, a short keep-alive idle
CERTIFY: dict[str, Any] = {"seed": 11, "examples": 3, "steps": 10, "idle": 0.2}


#: faults that can share a session: on unrelated command words, with distinct expected findings,
#: and none breaking a reply that another's rule reads (STATE-COPY and STATE-CLEAR read every
#: inquiry of the copied or cleared conveyor, so those two keep clear of reply-breaking faults
#: and of each other).  A fault named in no group runs alone (a new fault too).
SHARED_SESSIONS = (
    (
        "reply-wrong-type",
        "reply-missing-field",
        "wrong-conveyor-id",
        "heartbeat-wrong-time",
        "set-not-persisted",
        "close-on-malformed",
    ),
    ("no-reply", "reply-wrong-command", "bad-reply-crc", "no-heartbeat"),
    ("wrong-robot", "slow-reply"),
    ("copy-noop", "deg-mismatch", "calc-early"),
)


def fault_groups() -> list[tuple[str, ...]]:
    """The sessions every variation is tried with: the shared ones, then each other fault alone."""
    grouped = {name for group in SHARED_SESSIONS for name in group}
    return [*SHARED_SESSIONS, *((f.name,) for f in FAULTS if f.name not in grouped)]


GROUPS = fault_groups()
BY_FAULT = {f.name: f for f in FAULTS}


def test_the_matrix_switches_every_variation_on() -> None:
    for spec in VARIATIONS:
        assert spec.active(MATRIX[spec.name]), spec.name
    assert all(len(MATRIX[name].names) == name.count("+") + 1 for name in MATRIX)


def errors(findings: list[Finding], *, side: str | None = None) -> list[str]:
    """The error findings, as text; with ``side``, only those of that side (a finding without a
    side counts for every side: nothing is left out by a missing field)."""
    return [
        f"{f.rule} {f.command}: {f.message}"
        for f in findings
        if f.severity == "error" and (side is None or getattr(f, "side", side) == side)
    ]


@dataclass(frozen=True)
class Run:
    """One run of the matrix: certify against a variation (no faults), or a group's session."""

    variation: str
    faults: tuple[str, ...]
    folder: Path


@dataclass(frozen=True)
class Outcome:
    findings: list[Finding]  #: certify's findings, or check's findings of the faults' session
    checked: list[Finding]  #: check's findings of certify's recording (certify runs only)


def run(job: Run) -> Outcome:
    """One run, in a process of its own (module-level, so that a process pool can call it)."""
    variation = MATRIX[job.variation]
    job.folder.mkdir(parents=True, exist_ok=True)
    if not job.faults:
        record = job.folder / "certify.mcap"
        with running_sim(variation=variation) as sim:
            options = CertifyOptions(target=(sim.host, sim.port), record=record, **CERTIFY)
            with Certification(options) as cert:
                report = cert.run()
        return Outcome(report.findings, check_files([record], load_profile()).report.findings)
    malformed = bool(MALFORMED & set(job.faults))
    with running_sim(faults=job.faults, reply_delay=1.5, variation=variation) as sim:
        records = run_session((sim.host, sim.port), lambda c: commissioning(c, malformed=malformed))
    path = write_mcap(records, job.folder / f"{'_'.join(job.faults)}.mcap")
    return Outcome(check_files([path], load_profile(), reply_timeout=CHECK_TIMEOUT).report.findings, [])


@pytest.fixture(scope="module")
def matrix(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, tuple[str, ...]], Outcome]:
    root = tmp_path_factory.mktemp("matrix")
    jobs = [Run(name, (), root / name.replace("+", "_")) for name in MATRIX]  # the longest first
    jobs += [Run(name, group, root / name.replace("+", "_")) for name in MATRIX for group in GROUPS]
    with ProcessPoolExecutor(WORKERS, mp_context=multiprocessing.get_context("spawn")) as pool:
        return {(job.variation, job.faults): outcome for job, outcome in zip(jobs, pool.map(run, jobs), strict=True)}


@pytest.mark.parametrize("name", list(MATRIX))
def test_certify_gives_no_error_against_the_variation(name: str, matrix: dict[Any, Outcome]) -> None:
    assert errors(matrix[(name, ())].findings) == []


@pytest.mark.parametrize("name", list(MATRIX))
def test_check_of_the_certify_recording_gives_the_controller_no_error(name: str, matrix: dict[Any, Outcome]) -> None:
    assert errors(matrix[(name, ())].checked, side="controller") == []


def test_the_sessions_hold_every_fault_once_and_tell_them_apart() -> None:
    assert sorted(name for group in GROUPS for name in group) == sorted(f.name for f in FAULTS)
    for group in GROUPS:
        keys = [key for fault in group for key in EXPECTED[fault]]
        assert len(keys) == len(set(keys)), group
        assert len(group) == 1 or not any(BY_FAULT[f].stress for f in group), group


@pytest.mark.parametrize("name", list(MATRIX))
def test_every_fault_is_still_caught_under_the_variation(name: str, matrix: dict[Any, Outcome]) -> None:
    problems = []
    for group in GROUPS:
        findings = matrix[(name, group)].findings
        explained = set().union(*(EXPECTED[fault] for fault in group))
        found = {(f.rule, f.command) for f in findings}
        for fault in group:
            missing = EXPECTED[fault] - found
            if missing:
                problems.append(f"{fault}: {sorted(missing)} not found")
        unexplained = [
            f"{f.rule} {f.command}: {f.message}"
            for f in findings
            if f.severity == "error" and (f.rule, f.command) not in explained
        ]
        if unexplained:
            problems.append(f"{'+'.join(group)}: errors no fault of the session explains: {unexplained}")
    assert problems == []
