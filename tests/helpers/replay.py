"""Recordings for the replay tests: a commissioning session recorded through the real proxy in
front of a real sim (the MCAP the proxy writes), and the replay run in-process or by the CLI."""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from proto_probe.capture.sources import read_records
from proto_probe.protocol.catalog import load_profile
from proto_probe.proxy.thread import running_proxy
from proto_probe.sim.server import running_sim
from proto_probe.sim.variation import Variation
from proto_probe.trace.records import Record
from tests.helpers.sim_session import RecordingClient, commissioning, run_session

PROFILE = load_profile()


def record_session(
    path: Path,
    *,
    faults: Sequence[str] = (),
    script: Callable[[RecordingClient], None] = commissioning,
    connections: int = 1,
    **sim: Any,
) -> Path:
    """``script`` against a sim with ``faults``, through a recording proxy writing ``path``."""
    with running_sim(faults=faults, **sim) as s, running_proxy((s.host, s.port), path) as proxy:
        run_session((proxy.host, proxy.port), script, connections)
    return path


def main(*args: str) -> tuple[int, str, str]:
    """``proto-probe ARGS`` in this process (no interpreter start-up): exit code, stdout, stderr."""
    from proto_probe.cli import main as cli_main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli_main(list(args))
        except SystemExit as exc:  # argparse's own usage errors
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def records_of(path: Path) -> list[Record]:
    return list(read_records(path, PROFILE))


def replay_cli(
    tmp: Path,
    files: Sequence[Path],
    *args: str,
    faults: Sequence[str] = (),
    variation: Variation | None = None,
    **sim: Any,
) -> tuple[int, dict[str, Any], str]:
    """``proto-probe replay FILES --target <a fresh sim>`` in-process: exit code, JSON report, stderr."""
    report = tmp / "replay.json"
    with running_sim(faults=faults, variation=variation, **sim) as s:
        code, out, err = main("replay", *map(str, files), "--target", s.address, "--report", str(report), *args)
    assert "Traceback" not in err, err
    doc = json.loads(report.read_text()) if report.exists() else {}
    return code, doc, out + err


def diffs(doc: dict[str, Any], severity: str = "error") -> list[dict[str, Any]]:
    return [f for f in doc["findings"] if f["rule"].startswith("REPLAY-") and f["severity"] == severity]
