"""proto-probe validate: check one payload against its command's schema.

A request is judged like `check` judges it: errors (wrong types, out-of-range or enum values, a
missing identity field) make it invalid, exit 1; documented fields left out and undocumented
fields added are deviations, printed as warnings, and leave it valid (exit 0).
"""

from __future__ import annotations

import argparse

from ._common import add_profile_option, parse_json_arg, profile_of, read_text_arg

HELP = (
    "validate PAYLOAD (JSON text, - for stdin, or a file path) against COMMAND's schema; exit 1 if invalid "
    "(a request's partial set or undocumented fields are warnings)"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("command_word", metavar="COMMAND", help="command word like 0x4802, or its spec name")
    parser.add_argument("payload", metavar="PAYLOAD", help="JSON text, - for stdin, or a file path")
    add_profile_option(parser)


def run(args: argparse.Namespace) -> int:
    spec = profile_of(args).resolve(args.command_word)
    value = parse_json_arg(read_text_arg(args.payload, what="payload"), what="payload")
    from ..protocol.validation import SchemaChecker  # here: the other commands' start-up does not load it

    verdict = SchemaChecker(spec).judge(value)
    issues, deviations = verdict.issues, verdict.deviations
    warned = f", {len(deviations)} warning(s)" if deviations else ""
    if issues:
        print(f"invalid: {spec.hex} {spec.name}: {len(issues)} error(s){warned}")
    else:
        print(f"valid: {spec.hex} {spec.name} ({spec.schema_file}){warned}")
    for issue in issues:
        print(f"  error: {issue}")
    for deviation in deviations:
        print(f"  warning: {deviation} ({'a partial set' if deviation.kind == 'missing' else 'undocumented'})")
    return 1 if issues else 0
