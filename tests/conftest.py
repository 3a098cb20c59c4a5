"""Shared test settings: deterministic Hypothesis runs in CI."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

from tests.helpers.cli import CliRunner, run_cli

settings.register_profile(
    "ci", derandomize=True, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else os.environ.get("HYPOTHESIS_PROFILE", "dev"))


@pytest.fixture
def cli() -> CliRunner:
    """Run ``proto-probe ARGS...`` as a real process on this checkout's sources."""
    return run_cli
