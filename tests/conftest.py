"""Shared test settings: deterministic Hypothesis runs in CI."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, settings

from tests.helpers.cli import REPO, SRC, CliRunner

settings.register_profile(
    "ci", derandomize=True, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "dev"))


@pytest.fixture
def cli() -> CliRunner:
    """Run ``proto-probe ARGS...`` as a real process on this checkout's sources."""

    def run(*args: str, input: str | None = None, timeout: float = 60) -> subprocess.CompletedProcess[str]:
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

    return run
