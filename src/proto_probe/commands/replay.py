"""proto-probe replay: re-send recorded client requests to a controller, report what differs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import UsageError
from ._common import REPORT_HELP, add_profile_option, profile_of, seconds

HELP = (
    "re-send the recorded client requests (MCAP, pcap, pcapng) to another controller and report every "
    "reply that differs, and which old findings are fixed"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", metavar="FILE", nargs="+", help=".mcap recordings, .pcap or .pcapng captures")
    parser.add_argument("--target", metavar="HOST:PORT", required=True, help="the controller to replay against")
    add_profile_option(parser)
    parser.add_argument("--report", metavar="F", help=REPORT_HELP)
    parser.add_argument(
        "--junit", metavar="F", help="write JUnit XML: a test case per recorded connection and per command word"
    )
    parser.add_argument("--record", metavar="F.mcap", help="record the replayed session")
    parser.add_argument(
        "--ignore",
        metavar="PATH",
        action="append",
        default=[],
        help="a reply field never compared, e.g. conveyor.userCoord or pos[3] (repeatable)",
    )
    parser.add_argument(
        "--map-conveyor", metavar="A=B", action="append", default=[], help="send conveyor id A as B (repeatable)"
    )
    parser.add_argument(
        "--map-robot", metavar="A=B", action="append", default=[], help="send robot A as B (repeatable)"
    )
    parser.add_argument(
        "--timing",
        choices=("fast", "recorded"),
        default="fast",
        help="fast: each request as soon as the previous one is answered (default); recorded: the recorded pace",
    )
    parser.add_argument("--allow-motion", action="store_true", help="also send the requests that move the robot")
    parser.add_argument(
        "--mask-poses",
        action="store_true",
        help="do not compare the fields taken from the robot's pose (a recording made where the robot stood elsewhere)",
    )
    parser.add_argument("--skip-malformed", action="store_true", help="do not re-send recorded malformed frames")
    parser.add_argument(
        "--timeout", metavar="S", type=seconds, default=None, help="reply timeout (default: the profile's, 2 s)"
    )
    parser.add_argument("--strict", action="store_true", help="warnings fail too")
    parser.add_argument("--quiet", action="store_true", help="print only the verdict line")


def run(args: argparse.Namespace) -> int:
    from ..recording.writer import McapWriter
    from ..replay.junit import render_replay_junit
    from ..replay.plan import PlanOptions, parse_map
    from ..replay.run import ReplayOptions, run_replay
    from ..replay.text import summary_text
    from ..report import report_format, write_report, write_text
    from ..report.terminal import render_terminal
    from .certify import parse_target

    profile = profile_of(args)
    host, port = parse_target(args.target)
    if args.report is not None:
        report_format(args.report)
    for out in (args.report, args.junit, args.record):
        if out is not None and not Path(out).resolve().parent.is_dir():
            raise UsageError(f"cannot write {out}: no such directory")
    try:
        plan = PlanOptions(
            map_conveyor=parse_map(args.map_conveyor, "conveyor"),
            map_robot=parse_map(args.map_robot, "robot"),
            allow_motion=args.allow_motion,
            skip_malformed=args.skip_malformed,
            mask_poses=args.mask_poses,
            ignore=tuple(_ignore_path(p) for p in args.ignore),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    options = ReplayOptions(tuple(args.files), host, port, plan, args.timeout, args.timing, args.strict)
    result = run_replay(options, profile)
    if args.record is not None:
        with McapWriter(args.record, profile, {"command": "replay", "target": args.target}) as writer:
            for record in result.records:
                writer.add(record)
    report = result.report
    text = summary_text(result) + render_terminal(report, result.rules)
    print(text.rstrip().splitlines()[-1] if args.quiet else text, end="\n" if args.quiet else "")
    if args.report is not None:
        from ._report import command_line, html_context

        context = html_context(
            args.report,
            profile,
            args.files,
            command_line=command_line("replay", configure, args),
            reply_timeout=args.timeout,
            extra={"replay": result.records},
        )
        write_report(report, args.report, result.rules, context)
    if args.junit is not None:
        write_text(args.junit, render_replay_junit(result))
    if result.aborted is not None:
        print(f"proto-probe replay: {result.aborted}", file=sys.stderr)
    return result.exit_code


def _ignore_path(text: str) -> tuple[str | int, ...]:
    from ..protocol.numeric import read_path as parse

    try:
        path = parse(text)
    except ValueError:
        raise ValueError(f"--ignore {text!r}: expected a field path like conveyor.userCoord or pos[3]") from None
    if not path or any(p == "" for p in path):
        raise ValueError(f"--ignore {text!r}: expected a field path like conveyor.userCoord or pos[3]")
    return path
