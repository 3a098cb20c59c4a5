"""What a certification run is told (options) and what it says (events, unit results): plain data.

The defaults are the documented behaviour of ``proto-probe certify`` (see certify.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..check.findings import Finding
from ..protocol.catalog import DEFAULT_PROFILE

PHASES = ("scenarios", "exploration", "robustness")
DEFAULT_CONVEYORS = (8, 9)
DEFAULT_EXAMPLES = 100
DEFAULT_STEPS = 30
DEFAULT_SHRINK_TIME = 10.0
#: the whole run's time budget: within 5 minutes against a controller answering every request
#: 300 ms late (docs/certify.md); the default run against the built-in sim takes a small part of
#: it (docs/performance.md)
DEFAULT_MAX_TIME = 270.0
#: the built-in sim drops idle connections sooner than a controller (6 s), so the keep-alive
#: scenario can idle for longer than its timeout and the default run stays fast
BUILTIN_IDLE_TIMEOUT = 2.0
BUILTIN_IDLE = 3.0


@dataclass(frozen=True)
class CertifyOptions:
    target: tuple[str, int] | None = None  #: None: start the built-in sim and certify it
    profile: str = DEFAULT_PROFILE
    seed: int | None = None
    examples: int = DEFAULT_EXAMPLES
    steps: int = DEFAULT_STEPS
    robot: int = 1
    conveyors: tuple[int, ...] = DEFAULT_CONVEYORS
    allow_motion: bool = False
    strict: bool = False
    record: Path | None = None
    timeout: float | None = None
    rate: float | None = None
    idle: float | None = None  #: the keep-alive scenario's idle period (default timeout + 1 s)
    phases: tuple[str, ...] = PHASES
    scenarios: tuple[str, ...] | None = None  #: scenario ids to run (default all)
    shrink_time: float = DEFAULT_SHRINK_TIME
    reproduction: Path | None = None  #: where a failure's reproduction goes (default beside the recording)
    heartbeat_interval: float | None = None
    max_time: float | None = DEFAULT_MAX_TIME  #: the whole run's time budget in seconds (None: unbounded)


@dataclass(frozen=True, slots=True)
class RunEvent:
    """What a certification run says as it goes; the CLI and the pytest plugin render these."""

    kind: Literal["start", "phase", "progress", "finding", "done"]
    message: str
    phase: str = ""
    requests: int = 0
    findings: int = 0
    left: float | None = None  #: progress: the estimate, in seconds, of what is left of the run


@dataclass
class UnitResult:
    id: str
    title: str
    status: Literal["pass", "fail", "skipped"]
    reason: str = ""
    findings: list[Finding] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"id": self.id, "title": self.title, "status": self.status}
        if self.reason:
            doc["reason"] = self.reason
        doc["findings"] = [f"{f.rule} {f.command}" for f in self.findings]
        return doc


def default_recording(now: float | None = None) -> Path:
    return Path(time.strftime("certify-%Y%m%d-%H%M%S.mcap", time.localtime(now)))
