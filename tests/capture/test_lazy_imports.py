"""`decode` and `check` of a classic pcap load none of the heavy libraries they do not use
(start-up is part of their times against tshark: docs/performance.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from proto_probe.native import NATIVE
from tests.helpers.captures import write_pcap
from tests.helpers.cli import REPO, SRC
from tests.helpers.traces import clean_session

_CHILD = """
import json, runpy, sys
sys.argv = ["proto-probe", *sys.argv[1:]]
try:
    runpy.run_module("proto_probe", run_name="__main__", alter_sys=True)
except SystemExit as end:
    code = end.code
heavy = ("hypothesis", "jsonschema", "mcap", "scapy")
print(json.dumps({"code": code, "loaded": [m for m in heavy if m in sys.modules]}), file=sys.stderr)
"""


@pytest.mark.parametrize("command", [["decode", "--format", "jsonl"], ["check"]], ids=["decode", "check"])
def test_a_classic_pcap_is_read_without_hypothesis_jsonschema_or_mcap(command: list[str], tmp_path: Path) -> None:
    pcap = write_pcap(clean_session(heartbeat=True).records, tmp_path / "s.pcap")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    argv = [command[0], str(pcap), *command[1:]]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, *argv], capture_output=True, text=True, env=env, cwd=REPO, timeout=120
    )
    if command[0] == "decode":
        assert proc.stdout.count("\n") >= 4, proc.stderr  # the frames were decoded
    else:
        assert "PASS" in proc.stdout, proc.stdout + proc.stderr  # the session was checked
    result = json.loads(proc.stderr.strip().splitlines()[-1])
    assert result["code"] in (0, None)
    # scapy reads the file only where the native record scan is not built
    expected = [] if NATIVE is not None else ["scapy"]
    assert result["loaded"] == expected
