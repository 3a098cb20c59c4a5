"""The caller's mistakes.  Wire errors are values (`frame.DecodeError`); conformance problems
are findings; only a usage error is raised, and the CLI turns it into one line and exit 2."""

from __future__ import annotations


class UsageError(Exception):
    """A bad option, unknown command name, unreadable file or unreachable target."""
