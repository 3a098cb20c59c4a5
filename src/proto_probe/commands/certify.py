"""proto-probe certify: run the conformance suite against a live controller (or the built-in sim)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, TextIO

from ..errors import UsageError
from ._common import REPORT_HELP, add_profile_option

if TYPE_CHECKING:
    from ..certify.options import RunEvent

HELP = (
    "run the conformance suite against a live controller at HOST:PORT (default: the built-in sim) "
    "and record the session; touches only the given robot and conveyor ids"
)
EXIT_INTERRUPTED = 130
EXIT_UNREACHABLE = 2


def parse_target(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:6001`` for IPv6); UsageError otherwise."""
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"bad target {text!r}: expected HOST:PORT, e.g. 127.0.0.1:6001")
    return host, int(port)


def _number(kind: type, minimum: float, what: str) -> Any:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum or (isinstance(value, float) and math.isinf(value)):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    from ..certify.options import (
        BUILTIN_IDLE,
        DEFAULT_EXAMPLES,
        DEFAULT_MAX_TIME,
        DEFAULT_SHRINK_TIME,
        DEFAULT_STEPS,
        PHASES,
    )

    seconds = _number(float, 0.001, "a positive number of seconds")
    parser.add_argument(
        "target",
        metavar="HOST:PORT",
        nargs="?",
        help="the controller (port 6001 for host PCs); omitted: start the built-in sim and certify it",
    )
    add_profile_option(parser)
    parser.add_argument(
        "--seed",
        type=_number(int, 0, "a non-negative integer"),
        metavar="N",
        help="the same N gives the same requests again (default: random, printed)",
    )
    parser.add_argument(
        "--examples",
        type=_number(int, 1, "a positive integer"),
        default=DEFAULT_EXAMPLES,
        metavar="N",
        help=f"exploration examples (default {DEFAULT_EXAMPLES})",
    )
    parser.add_argument(
        "--steps",
        type=_number(int, 1, "a positive integer"),
        default=DEFAULT_STEPS,
        metavar="N",
        help=f"requests per exploration example at most (default {DEFAULT_STEPS})",
    )
    parser.add_argument(
        "--conveyor",
        type=_number(int, 1, "a conveyor id"),
        action="append",
        metavar="ID",
        help="a conveyor id certify may touch (repeatable; default 8 and 9)",
    )
    parser.add_argument(
        "--robot",
        type=_number(int, 1, "a robot number"),
        default=1,
        metavar="N",
        help="the robot certify may touch (default 1)",
    )
    parser.add_argument(
        "--allow-motion", action="store_true", help="also send the commands that move the robot (0x4837, 0x483F)"
    )
    parser.add_argument("--strict", action="store_true", help="every warning is a failure too")
    parser.add_argument("--record", metavar="F.mcap", help="the recording (default certify-YYYYmmdd-HHMMSS.mcap)")
    parser.add_argument("--report", metavar="F", help=REPORT_HELP)
    parser.add_argument("--junit", metavar="F", help="write JUnit XML: one test case per rule")
    parser.add_argument("--reproduce", metavar="FILE", help="re-send exactly the requests of a reproduction file")
    parser.add_argument(
        "--save-reproduction",
        metavar="FILE",
        help="where a failure's reproduction file goes (default beside the recording)",
    )
    parser.add_argument(
        "--timeout", type=seconds, metavar="S", help="per-request reply timeout (default the profile's)"
    )
    parser.add_argument(
        "--rate",
        type=_number(float, 0.001, "requests per second"),
        metavar="R",
        help="send at most R requests per second",
    )
    parser.add_argument(
        "--idle",
        type=seconds,
        metavar="S",
        help="the keep-alive scenario's idle period (default the controller's timeout + 1 s; "
        f"{BUILTIN_IDLE:g} s against the built-in sim)",
    )
    parser.add_argument(
        "--phases",
        metavar="LIST",
        default=",".join(PHASES),
        help=f"comma-separated phases to run (default {','.join(PHASES)})",
    )
    parser.add_argument("--scenario", action="append", metavar="ID", help="run only these scenarios (repeatable)")
    parser.add_argument(
        "--max-time",
        type=_number(float, 0.0, "seconds"),
        default=DEFAULT_MAX_TIME,
        metavar="S",
        help=f"the whole run's time budget: exploration gets what the other phases leave, and "
        f"each phase stops between two requests once it is spent (default {DEFAULT_MAX_TIME:g}; "
        "0: no limit)",
    )
    parser.add_argument(
        "--shrink-time",
        type=_number(float, 0.0, "seconds"),
        default=DEFAULT_SHRINK_TIME,
        metavar="S",
        help=f"time spent shrinking a failing example (default {DEFAULT_SHRINK_TIME:g})",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress; print only the verdict line")


def run(args: argparse.Namespace) -> int:
    from ..certify.options import CertifyOptions
    from ..certify.run import Certification
    from ..report import report_format, write_junit, write_report
    from ..report.terminal import render_terminal

    target = parse_target(args.target) if args.target else None
    if args.report is not None:
        report_format(args.report)
    for out in (args.report, args.junit, args.record, args.save_reproduction):
        if out is not None and not Path(out).resolve().parent.is_dir():
            raise UsageError(f"cannot write {out}: no such directory")
    seed = args.seed
    if args.reproduce is not None:
        from ..certify.reproduction import read_reproduction

        repro = read_reproduction(args.reproduce)  # a bad file is a usage error before connecting
        seed = repro.seed if seed is None else seed
    options = CertifyOptions(
        target=target,
        profile=args.profile,
        seed=seed,
        examples=args.examples,
        steps=args.steps,
        robot=args.robot,
        conveyors=tuple(args.conveyor or (8, 9)),
        allow_motion=args.allow_motion,
        strict=args.strict,
        record=Path(args.record) if args.record else None,
        timeout=args.timeout,
        rate=args.rate,
        idle=args.idle,
        phases=tuple(p.strip() for p in args.phases.split(",") if p.strip()),
        scenarios=tuple(args.scenario) if args.scenario else None,
        shrink_time=args.shrink_time,
        reproduction=Path(args.save_reproduction) if args.save_reproduction else None,
        max_time=args.max_time or None,
    )
    stop = threading.Event()
    progress = Progress(sys.stderr, quiet=args.quiet)
    previous = _install_interrupt(stop)
    try:
        with Certification(options, on_event=progress, stop=stop) as cert:
            report = cert.run(reproduce=args.reproduce)
            rules = cert.rules_info()
            interrupted = cert.interrupted
    finally:
        signal.signal(signal.SIGINT, previous)
        progress.end()
    text = render_terminal(report, rules)
    print(text.splitlines()[-1] if args.quiet else text, end="\n" if args.quiet else "")
    if not args.quiet:
        print(
            f"seed {report.seed}; recording {report.extra.get('recording')}"
            + (f"; reproduction {report.extra['reproduction']}" if "reproduction" in report.extra else "")
        )
    if args.report is not None:
        from ._report import command_line, html_context

        recording = report.extra.get("recording")
        context = html_context(
            args.report,
            cert.profile,
            [recording] if recording else [],
            command_line=command_line("certify", configure, args, {"seed": report.seed}),
            reply_timeout=args.timeout,
        )
        write_report(report, args.report, rules, context)
    if args.junit is not None:
        write_junit(report, args.junit, rules)
    if interrupted:
        print("proto-probe certify: interrupted; the report covers what ran", file=sys.stderr)
        return EXIT_INTERRUPTED
    if "target_lost" in report.extra:  # an unfinished run is no verdict: the target became unreachable
        print(f"proto-probe certify: {report.extra['target_lost']}", file=sys.stderr)
        return EXIT_UNREACHABLE
    return report.exit_code


def _install_interrupt(stop: threading.Event) -> Any:
    """The first Ctrl-C asks the run to stop at its next safe point; a second one stops it now."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    try:
        return signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: Ctrl-C keeps its default meaning
        return signal.getsignal(signal.SIGINT)


def _left(event: RunEvent) -> str:
    """The estimate of what is left, as a progress line says it: ", ~40 s left"."""
    left = getattr(event, "left", None)
    if left is None or math.isinf(left):
        return ""
    return f", ~{left / 60:.0f} min left" if left >= 600 else f", ~{left:.0f} s left"


class Progress:
    """Renders the certifier's events on the terminal (one updating line on a TTY)."""

    def __init__(self, stream: TextIO, *, quiet: bool = False) -> None:
        self.stream = stream
        self.quiet = quiet
        self.tty = stream.isatty()
        self._dirty = False

    def __call__(self, event: RunEvent) -> None:
        if self.quiet:
            return
        if event.kind == "finding":
            self._line(f"  finding: {event.message}")
        elif event.kind == "progress" and self.tty:
            self._status(
                f"[{event.phase}] {event.message}{_left(event)} ({event.requests} requests, {event.findings} findings)"
            )
        elif event.kind in ("start", "phase", "progress"):
            prefix = "" if event.kind == "start" else f"[{event.phase}] "
            counts = f"{_left(event)} ({event.requests} requests, {event.findings} findings)"
            self._line(f"{prefix}{event.message}" + (counts if event.kind == "progress" else ""))

    def _status(self, text: str) -> None:
        self.stream.write("\r\x1b[K" + text[:150])
        self.stream.flush()
        self._dirty = True

    def _line(self, text: str) -> None:
        if self._dirty:
            self.stream.write("\r\x1b[K")
            self._dirty = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self._dirty:
            self.stream.write("\n")
            self._dirty = False
