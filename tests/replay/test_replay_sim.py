"""Replay end to end on real sockets: a commissioning session recorded through the proxy in front
of the sim, replayed against fresh sims: the clean sim and every legitimate variation show no
difference; every reply-changing fault of the sim's registry shows a difference on its command
and nowhere else; a recording of a faulty sim replayed against the clean one is "fixed"."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from proto_probe.sim.faults import FAULTS, Fault
from proto_probe.sim.variation import DEFAULT, VARIATIONS, VariationSpec
from tests.helpers.captures import write_pcap
from tests.helpers.replay import diffs, record_session, records_of, replay_cli
from tests.helpers.sim_session import RecordingClient, commissioning

#: where a reply is meant to be missing, the test waits this long for it; elsewhere the profile's
#: 2 s, so that a reply slowed by a busy machine is never taken for a missing one
TIMEOUT = ("--timeout", "1")


def with_malformed(c: RecordingClient) -> None:
    commissioning(c, malformed=True)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The commissioning session (with the client's one malformed frame) against the clean sim."""
    yield record_session(tmp_path_factory.mktemp("rec") / "clean.mcap", script=with_malformed)


def errors(doc: dict[str, Any]) -> list[dict[str, Any]]:
    return [f for f in doc["findings"] if f["severity"] == "error"]


def test_a_clean_session_replays_against_a_fresh_sim_with_no_difference(recording: Path, tmp_path: Path) -> None:
    code, doc, out = replay_cli(tmp_path, [recording])
    assert code == 0, out
    assert doc["findings"] == [], out
    assert doc["command"] == "replay" and doc["verdict"] == "pass"
    assert doc["changes"] == {"fixed": [], "still_failing": [], "new": []}
    [conn] = doc["connections"]
    assert conn["replayed"] and conn["sent"] == conn["frames"] - 2  # 0x4837 and 0x483F skipped
    assert {s["command"] for s in doc["skipped"]} == {"0x4837", "0x483F"}
    assert doc["coverage"]["rules"]["REPLAY-DIFF"]["checked"] > 60


def _switched(spec: VariationSpec) -> Any:
    if spec.name == "latency":
        return 0.02  # every reply late, in order; small so that the test stays fast
    return spec.value(None)


@pytest.mark.parametrize("spec", VARIATIONS, ids=lambda s: s.name)
def test_a_legitimate_variation_is_no_difference(spec: VariationSpec, recording: Path, tmp_path: Path) -> None:
    variation = dataclasses.replace(DEFAULT, **{spec.field: _switched(spec)})
    code, doc, out = replay_cli(tmp_path, [recording], variation=variation)
    assert code == 0, out
    assert errors(doc) == [], out
    warnings = {(f["rule"], f["command"]) for f in doc["findings"]}
    if spec.name == "extra-field":
        # an added reply field: an observation of the replay (and the engine's own warning), never an error
        assert {r for r, _ in warnings} == {"REPLAY-DIFF", "REPLY-EXTRA-FIELD"}
        assert all("vendorExtension" in f["message"] for f in doc["findings"] if f["rule"] == "REPLAY-DIFF")
    else:
        assert warnings == set(), out


#: fault -> the command words its differences (and the new session's rule breaks) are on.  A
#: reply-layer fault shows on its reply; a state fault (the request swallowed) shows on the replies
#: of the inquiries after it; a missing or re-worded reply on the request
SHOWS_ON: dict[str, set[str | None]] = {
    "reply-wrong-type": {"0x4808"},
    "reply-missing-field": {"0x4803"},
    "reply-wrong-command": {"0x4805"},
    "no-reply": {"0x4807"},
    "calc-early": {"0x4810", "0x3C02"},
    "set-not-persisted": {"0x483A", "0x483C"},
    "copy-noop": {"0x4835", "0x4803", "0x4806", "0x4817", "0x4832", "0x483C"},
    "bad-reply-crc": {"0x4831", "0x4832"},
    "wrong-conveyor-id": {"0x4817"},
    "no-heartbeat": {"0x7266"},
    "deg-mismatch": {"0x480F"},
    # the connection ends at the malformed frame: REPLAY-CONN (no command) and the heartbeat after it
    "close-on-malformed": {None, "0x4802"},
    # a timing fault: a reply later than the timeout arrives while the next 0x4831 of the same ids
    # waits, and the pairing policy gives it to that one (benefit of the doubt); the replay's
    # differences stay on 0x4831/0x4832, the state rules judging the misplaced reply fail too
    "slow-reply": {"0x4831", "0x4832"},
    "wrong-robot": {"0x4806"},
    "heartbeat-wrong-time": {"0x7266", "0x7267"},
    "clear-noop": {"0x4836", "0x4803", "0x4806", "0x4817", "0x4832", "0x483C"},
}


@pytest.mark.parametrize("fault", FAULTS, ids=lambda f: f.name)
def test_each_fault_is_a_difference_on_its_command_and_nothing_else(
    fault: Fault, recording: Path, tmp_path: Path
) -> None:
    code, doc, out = replay_cli(tmp_path, [recording], *TIMEOUT, faults=[fault.name], reply_delay=1.3)
    if fault.stress:  # not a defect: replies split or coalesced must make no difference
        assert code == 0 and doc["findings"] == [], out
        return
    assert fault.name in SHOWS_ON, f"fault {fault.name} has no expectation here"
    assert code == 1, out
    found = {f["command"] for f in errors(doc)}
    replay_found = {f["command"] for f in diffs(doc)}
    assert replay_found, out  # the replay itself saw it, not only the rule engine
    if fault.name == "slow-reply":
        assert diffs(doc)[0]["command"] == "0x4831" and "now no reply" in diffs(doc)[0]["message"]
        found = replay_found
    assert found <= SHOWS_ON[fault.name], out
    assert all(f["evidence"]["recording"] == str(recording) for f in diffs(doc))


@pytest.mark.parametrize("fault", ["wrong-conveyor-id", "reply-missing-field", "calc-early"])
def test_a_recording_of_a_fault_replayed_against_the_clean_sim_is_fixed(fault: str, tmp_path: Path) -> None:
    faulty = record_session(tmp_path / f"{fault}.mcap", faults=[fault])
    code, doc, out = replay_cli(tmp_path, [faulty])
    assert code == 0, out
    assert errors(doc) == [], out
    fixed = {(f["rule"], f["command"]) for f in doc["changes"]["fixed"]}
    assert fixed and fixed <= {
        ("PAIR-ECHO", "0x4817"),
        ("REPLY-SCHEMA", "0x4803"),
        ("WF-CALC-3POINTS", "0x4810"),
    }, out
    assert doc["changes"]["still_failing"] == doc["changes"]["new"] == []
    # the exchanges that changed are the fixed ones (a field now there is the fix itself, not an addition)
    assert all("fixed now" in f["message"] for f in diffs(doc, "warning")), out
    assert "fixed: " + ", ".join(f"{r} {c}" for r, c in fixed) in out


def test_mcap_and_pcap_of_the_same_session_give_the_same_result(recording: Path, tmp_path: Path) -> None:
    pcap = write_pcap(records_of(recording), tmp_path / "clean.pcap")

    def outcome(path: Path) -> tuple[int, list[tuple[str, str, str | None, str]], list[Any]]:
        code, doc, _ = replay_cli(tmp_path, [path], *TIMEOUT, faults=["deg-mismatch", "wrong-robot"])
        found = sorted((f["rule"], f["severity"], f["command"], f["message"]) for f in doc["findings"])
        conns = [{k: v for k, v in c.items() if k != "recording"} for c in doc["connections"]]
        return code, found, conns

    from_mcap, from_pcap = outcome(recording), outcome(pcap)
    assert from_mcap[0] == 1 and from_mcap[1]
    assert from_mcap == from_pcap


CAPTURES = Path(__file__).resolve().parents[2] / "captures"


def test_the_sample_captures_replay_as_their_check_says(tmp_path: Path) -> None:
    # certify's recording of its scenarios against the clean sim: nothing differs
    code, doc, out = replay_cli(tmp_path, [CAPTURES / "sim-scenarios.mcap"], "--timeout", "1")
    assert code == 0 and doc["findings"] == [], out
    # a dumpcap capture of a sim with calc-early, against the clean sim: fixed
    code, doc, out = replay_cli(tmp_path, [CAPTURES / "sim-calc-early.pcapng"], "--timeout", "1")
    assert code == 0 and errors(doc) == [], out
    assert [(f["rule"], f["command"]) for f in doc["changes"]["fixed"]] == [("WF-CALC-3POINTS", "0x4810")]
    assert {f["command"] for f in diffs(doc, "warning")} == {"0x3C02"}
