"""Where the checkout is, and how the ``cli`` fixture (conftest.py) runs proto-probe."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "src"

CliRunner = Callable[..., subprocess.CompletedProcess[str]]


def run_cli(*args: str, input: str | None = None, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """``proto-probe ARGS...`` as a real process on this checkout's sources (what the ``cli`` fixture
    gives; a module-scoped fixture that runs a command once for several tests calls it directly)."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    env.pop("PROTO_PROBE_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "proto_probe", *args],
        input=input,
        text=True,
        capture_output=True,
        timeout=timeout,
        env=env,
        cwd=REPO,
    )
