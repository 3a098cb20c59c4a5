"""proto-probe check: recorded sessions (.mcap, .pcap, .pcapng) against the profile's rules."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..check.findings import JUDGES
from ..errors import UsageError
from ._common import REPORT_HELP, add_profile_option, collector_spaced, profile_of, seconds

HELP = "check recorded sessions (.mcap, .pcap, .pcapng) against the profile's rules"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", metavar="FILE", nargs="+", help=".mcap recordings, .pcap or .pcapng captures")
    add_profile_option(parser)
    parser.add_argument("--report", metavar="F", help=REPORT_HELP)
    parser.add_argument("--junit", metavar="F", help="write JUnit XML: one test case per rule, a failure per finding")
    parser.add_argument("--strict", action="store_true", help="warnings fail too (exit 1 on any finding)")
    parser.add_argument(
        "--judge",
        choices=JUDGES,
        default="both",
        help="whose findings set the verdict and the exit code: the controller's, the client's "
        "or both (default); the report carries both sides' verdicts",
    )
    parser.add_argument(
        "--timeout",
        metavar="S",
        type=seconds,
        default=None,
        help="reply timeout in seconds (default: the profile's, 2 s for rtl-22.07)",
    )
    parser.add_argument(
        "--rules",
        metavar="F",
        default=None,
        help="a rules file instead of the profile's conformance/<profile>/rules.yaml",
    )
    parser.add_argument("--quiet", action="store_true", help="print only the verdict line")


def run(args: argparse.Namespace) -> int:
    from ..check.files import check_files
    from ..report import report_format, write_junit, write_report
    from ..report.terminal import render_terminal

    profile = profile_of(args)
    if args.report is not None:
        report_format(args.report)  # a bad extension is a usage error before any work
    for out in (args.report, args.junit):
        if out is not None and not Path(out).resolve().parent.is_dir():
            raise UsageError(f"cannot write {out}: no such directory")
    if args.rules is not None and not _is_file(args.rules):
        raise UsageError(f"cannot read rules file {args.rules}: no such file")
    with collector_spaced():
        result = check_files(
            args.files, profile, reply_timeout=args.timeout, rules=args.rules, strict=args.strict, judge=args.judge
        )
    report = result.report
    text = render_terminal(report, result.rules, records=result.records)
    print(text.splitlines()[-1] if args.quiet else text, end="\n" if args.quiet else "")
    if args.report is not None:
        from ._report import command_line, html_context

        context = html_context(
            args.report,
            profile,
            args.files,
            command_line=command_line("check", configure, args),
            reply_timeout=args.timeout,
        )
        write_report(report, args.report, result.rules, context)
    if args.junit is not None:
        write_junit(report, args.junit, result.rules)
    return report.exit_code


def _is_file(path: str) -> bool:
    try:
        return Path(path).is_file()
    except OSError:
        return False
