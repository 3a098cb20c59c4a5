"""proto-probe validate: check one payload against its command's schema."""

from __future__ import annotations

import argparse

from ._common import add_profile_option, parse_json_arg, profile_of, read_text_arg

HELP = "validate PAYLOAD (JSON text, - for stdin, or a file path) against COMMAND's schema; exit 1 if invalid"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("command_word", metavar="COMMAND", help="command word like 0x4802, or its spec name")
    parser.add_argument("payload", metavar="PAYLOAD", help="JSON text, - for stdin, or a file path")
    add_profile_option(parser)


def run(args: argparse.Namespace) -> int:
    spec = profile_of(args).resolve(args.command_word)
    value = parse_json_arg(read_text_arg(args.payload, what="payload"), what="payload")
    issues = spec.validate(value)
    if not issues:
        print(f"valid: {spec.hex} {spec.name} ({spec.schema_file})")
        return 0
    print(f"invalid: {spec.hex} {spec.name}: {len(issues)} error(s)")
    for issue in issues:
        print(f"  {issue}")
    return 1
