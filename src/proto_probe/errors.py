"""What can go wrong, in kinds, and the exit code of each.

Every exception proto-probe raises on purpose is a `ProtoProbeError` of one kind:

- `UsageError`: the caller's mistake: a bad option, an unknown name (command, profile, scenario,
  rule kind), an unreadable file, an unreachable or lost target, a request the safety gate
  refuses.  Exit 2, one line on stderr.
- `InputError`: input data that cannot be used: a profile, rules, domain, poses or reproduction
  file (or a schema of the profile) that does not fit what it describes.  Exit 2 too, one line:
  the loaders that read such a file mostly say which file in a `UsageError` of their own.
- `InternalError`: a bug of ours.  Exit 3, one line; ``PROTO_PROBE_DEBUG=1`` shows the
  traceback.  Any other exception that reaches the CLI is one too.
- `NotConformant`: no error at all, but findings handed to a test runner (a Hypothesis example,
  a pytest item) as the failure it expects; it never leaves that runner (the CLI's exit 1 comes
  from the report), so one that reaches the CLI is a bug like any other exception.

Two things are not exceptions: the peer breaking the wire format is a `wire.frame.DecodeError`
value that observers record, and a conformance finding is a `check.findings.Finding`.  Ctrl-C is
Python's `KeyboardInterrupt` (certify raises its own at the next safe point after the first one):
exit 130.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

EXIT_OK = 0  #: success; for check / certify: no finding that fails the judged side
EXIT_NOT_CONFORMANT = 1  #: at least one failing finding (validate / decode: invalid input found)
EXIT_USAGE = 2  #: usage error, unusable input, unreachable target
EXIT_INTERNAL = 3  #: a bug of ours
EXIT_INTERRUPTED = 130  #: Ctrl-C (128 + SIGINT, as a shell reports it)

#: set (to anything but the empty string) to see the traceback of an internal error
DEBUG_ENV = "PROTO_PROBE_DEBUG"


class ProtoProbeError(Exception):
    """The base of every exception proto-probe raises on purpose; ``exit_code`` is what the
    command line exits with when one ends a command."""

    exit_code: ClassVar[int] = EXIT_INTERNAL


class UsageError(ProtoProbeError):
    """The caller's mistake: a bad option, unknown name, unreadable file or unreachable target."""

    exit_code = EXIT_USAGE


class InputError(ProtoProbeError):
    """Input data that cannot be used: a data file or schema that does not fit what it describes."""

    exit_code = EXIT_USAGE


class InternalError(ProtoProbeError):
    """A bug of ours: a state the code should never reach."""

    exit_code = EXIT_INTERNAL


class NotConformant(ProtoProbeError):
    """Findings that fail a test runner's test (a Hypothesis example, a pytest item): how such a
    runner is told, and nowhere else an exception.  Each runner's subclass carries its findings."""


def debug_requested(environ: Mapping[str, str]) -> bool:
    """Whether ``environ`` asks for the traceback of internal errors (``PROTO_PROBE_DEBUG=1``)."""
    return bool(environ.get(DEBUG_ENV))


def internal_error_line(exc: BaseException) -> str:
    """The one line an internal error is told in (without who tells it)."""
    return f"internal error: {type(exc).__name__}: {exc} (set {DEBUG_ENV}=1 for the traceback)"
