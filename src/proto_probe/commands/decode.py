"""proto-probe decode: frames and decode errors of recordings, captures or one hex string."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable

from ..errors import UsageError
from ..protocol.catalog import Profile
from ..trace.records import JsonlRows, Record, decode_stream, record_json, record_text
from ._common import add_profile_option, collector_spaced, parse_hex, profile_of

HELP = (
    "decode .mcap, .pcap and .pcapng files, or one hex string with --hex; exit 1 when the input "
    "held bytes that form no frame or missing data"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", metavar="FILE", nargs="*", help=".mcap, .pcap or .pcapng files")
    parser.add_argument("--hex", metavar="HEX", help="decode one hex string (spaces and colons allowed)")
    parser.add_argument("--format", choices=("text", "jsonl"), default="text", help="output format")
    parser.add_argument(
        "--dir", choices=("c2s", "s2c"), default="c2s", help="direction to label --hex bytes with (default c2s)"
    )
    add_profile_option(parser)


def emit(records: Iterable[Record], profile: Profile, fmt: str) -> bool:
    """Print the records; true when every one was clean (no decode error, no gap)."""
    if fmt == "jsonl":
        from ..native import NATIVE

        rows = JsonlRows(
            profile, None if NATIVE is None else NATIVE.frame_row, None if NATIVE is None else NATIVE.frame_rows
        )
        return rows.write(records, sys.stdout.write)
    clean = True
    for record in records:
        if record_json(record, profile)["error"] is not None:
            clean = False
        print(record_text(record, profile))
    return clean


def run(args: argparse.Namespace) -> int:
    profile = profile_of(args)
    if args.hex is not None and args.files:
        raise UsageError("give either --hex HEX or FILE..., not both")
    if args.hex is not None:
        from ..trace.records import Direction

        data = parse_hex(args.hex)
        records = decode_stream(data, direction=Direction(args.dir), max_payload=profile.max_payload)
        return 0 if emit(records, profile, args.format) else 1
    if not args.files:
        raise UsageError("nothing to decode: give FILE... or --hex HEX")
    from ..capture.sources import file_kind, read_records

    for path in args.files:  # every file is checked before anything is printed
        file_kind(path)
    clean = True
    with collector_spaced():
        for path in args.files:
            clean &= emit(read_records(path, profile), profile, args.format)
    return 0 if clean else 1
