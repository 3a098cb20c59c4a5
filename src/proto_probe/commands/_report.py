"""What ``--report F.html`` needs beside the report: the sessions' records and the command line to run again.

The JSON, Markdown and JUnit outputs need neither, so the records are read (again, from the files
the command judged) only when the report is HTML.
"""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from ..capture.sources import read_records
from ..protocol.catalog import Profile
from ..report import report_format
from ..report.page import RunContext
from ..trace.records import Record

#: options that say where output goes, not what the run does: left out of the command line shown
OUTPUT_OPTIONS = frozenset({"report", "junit", "quiet", "record", "save_reproduction"})


def command_line(
    command: str,
    configure: Callable[[argparse.ArgumentParser], None],
    args: argparse.Namespace,
    overrides: Mapping[str, Any] | None = None,
) -> str:
    """``proto-probe COMMAND ...`` with every option that differs from its default (``overrides``:
    values the run settled, e.g. certify's drawn seed), quoted for a POSIX shell."""
    parser = argparse.ArgumentParser(add_help=False)
    configure(parser)
    values = {**vars(args), **(overrides or {})}
    words = ["proto-probe", command]
    for action in parser._actions:
        dest = action.dest
        if dest in OUTPUT_OPTIONS or dest not in values:
            continue
        value = values[dest]
        if not action.option_strings:
            words += [str(v) for v in value] if isinstance(value, list) else ([] if value is None else [str(value)])
            continue
        if value is None or value == action.default or value is False:
            continue
        flag = action.option_strings[-1]
        if value is True:
            words.append(flag)
        elif isinstance(value, list | tuple):
            for v in value:
                words += [flag, str(v)]
        else:
            words += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return shlex.join(words)


def html_context(
    report_path: str | None,
    profile: Profile,
    files: Iterable[str],
    *,
    command_line: str,
    reply_timeout: float | None = None,
    extra: Mapping[str, list[Record]] | None = None,
) -> RunContext | None:
    """The HTML page's context (each file's records, then ``extra`` sessions), or None for another format."""
    if report_path is None or report_format(report_path) != "html":
        return None
    sessions: dict[str, list[Record]] = {}
    for path in files:
        if Path(path).is_file():
            sessions[str(path)] = list(read_records(path, profile))
    sessions.update(extra or {})
    return RunContext(profile, sessions, command_line, reply_timeout)
