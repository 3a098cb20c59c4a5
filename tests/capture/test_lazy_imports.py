"""`decode` of a classic pcap loads none of the heavy libraries it does not use (start-up is part
of its time against tshark: docs/performance.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from proto_probe.native import NATIVE
from tests.helpers.captures import write_pcap
from tests.helpers.cli import REPO, SRC
from tests.helpers.traces import clean_session

_CHILD = """
import json, runpy, sys
sys.argv = ["proto-probe", "decode", sys.argv[1], "--format", "jsonl"]
try:
    runpy.run_module("proto_probe", run_name="__main__", alter_sys=True)
except SystemExit as end:
    code = end.code
heavy = ("hypothesis", "jsonschema", "mcap", "scapy")
print(json.dumps({"code": code, "loaded": [m for m in heavy if m in sys.modules]}), file=sys.stderr)
"""


def test_decode_of_a_classic_pcap_loads_no_hypothesis_jsonschema_or_mcap(tmp_path: Path) -> None:
    pcap = write_pcap(clean_session(heartbeat=True).records, tmp_path / "s.pcap")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(pcap)], capture_output=True, text=True, env=env, cwd=REPO, timeout=120
    )
    assert proc.stdout.count("\n") >= 4, proc.stderr  # the frames were decoded
    result = json.loads(proc.stderr.strip().splitlines()[-1])
    assert result["code"] in (0, None)
    # scapy reads the file only where the native record scan is not built
    expected = [] if NATIVE is not None else ["scapy"]
    assert result["loaded"] == expected
