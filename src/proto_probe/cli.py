"""Command line entry point: parses options, runs one command, maps errors to exit codes.

Exit codes (INTERFACE.md, `errors`): 0 success / conformant, 1 not conformant or invalid, 2 usage
error, unusable input, unreadable file or unreachable target, 3 internal error (a bug of ours),
130 interrupted; an error is always one line on stderr, with no traceback unless
``PROTO_PROBE_DEBUG=1`` asks for the one of an internal error.

The ``proto_probe`` logger (the warnings of the capture and recording readers, the built-in sim's
log) is configured here, once per run: one line each on stderr, ``proto-probe COMMAND: warning:
...``; ``-v`` shows debug messages too, ``-q`` errors only.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import NoReturn

from . import __version__
from .errors import (
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    InputError,
    UsageError,
    debug_requested,
    internal_error_line,
)

#: the subcommands, each a module in proto_probe.commands with HELP, configure() and run()
COMMANDS = ("catalog", "encode", "decode", "validate", "sim", "proxy", "check", "certify", "replay", "dissector")
LOGGER = "proto_probe"
#: the kinds a log message may already name itself by (``log.warning("note: ...")``)
LABELS = ("debug: ", "info: ", "note: ", "warning: ", "error: ")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="proto-probe",
        description="Conformance test harness and recorder for the NRC conveyor-tracking "
        "protocol (command words 0x4801-0x483F).",
    )
    parser.add_argument("--version", action="version", version=f"proto-probe {__version__}")
    # own dests: check's and certify's --quiet, sim's --verbose are options of those commands
    level = parser.add_mutually_exclusive_group()
    level.add_argument(
        "-v",
        "--verbose",
        dest="log_level",
        action="store_const",
        const=logging.DEBUG,
        default=logging.WARNING,
        help="log debug messages too, on stderr (before the command: proto-probe -v decode ...)",
    )
    level.add_argument(
        "-q",
        "--quiet",
        dest="log_level",
        action="store_const",
        const=logging.ERROR,
        help="log errors only: no warnings on stderr (before the command)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"proto_probe.commands.{name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.configure(p)
        p.set_defaults(run=module.run)
    return parser


class _LineFormatter(logging.Formatter):
    """``proto-probe COMMAND: warning: message``: who speaks, the kind (unless the message names
    its own, as the readers' ``note: ...`` do), the message, on one line."""

    def __init__(self, command: str) -> None:
        super().__init__()
        self.prefix = f"proto-probe {command}: "

    def format(self, record: logging.LogRecord) -> str:
        message = " ".join(record.getMessage().splitlines())
        if not message.startswith(LABELS):
            message = f"{record.levelname.lower()}: {message}"
        return self.prefix + message


@contextmanager
def logging_to_stderr(command: str, level: int) -> Iterator[None]:
    """The ``proto_probe`` logger's one handler for the run of ``command``; undone afterwards
    (so that ``main`` may run more than once in one process)."""
    logger = logging.getLogger(LOGGER)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LineFormatter(command))
    previous = logger.level
    logger.addHandler(handler)
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "run", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    with logging_to_stderr(args.command, args.log_level):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.run(args))
    except KeyboardInterrupt:
        print(f"proto-probe {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader went away (| head): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except (UsageError, InputError) as exc:
        print(f"proto-probe {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # a bug of ours (an `InternalError` or any other): one line, the traceback on request
        if debug_requested(os.environ):
            raise
        print(f"proto-probe {args.command}: {internal_error_line(exc)}", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
