"""Where the checkout is, and the type of the ``cli`` fixture (conftest.py) that runs proto-probe."""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "src"

CliRunner = Callable[..., subprocess.CompletedProcess[str]]
