"""proto-probe encode: print the frame of one command as hex."""

from __future__ import annotations

import argparse
import logging

from ..errors import UsageError
from ..protocol.catalog import hexword
from ..wire.frame import MAX_PAYLOAD, encode
from ._common import add_profile_option, parse_json_arg, profile_of, read_text_arg

HELP = (
    "print the frame for COMMAND (a spec name, or any 16-bit word in hex: one the profile does not know is "
    "encoded too, with a note) with PAYLOAD (JSON text, - for stdin) as hex"
)

log = logging.getLogger(__name__)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "command_word", metavar="COMMAND", help="command word 0x0000-0xFFFF like 0x4802, or a spec name of the profile"
    )
    parser.add_argument(
        "payload",
        metavar="PAYLOAD",
        nargs="?",
        default="",
        help="JSON text sent byte for byte, - for stdin, a file path; empty when omitted",
    )
    parser.add_argument(
        "--raw", action="store_true", help="send PAYLOAD even when it is not JSON (to craft invalid frames)"
    )
    parser.add_argument("--spaced", action="store_true", help="separate bytes with spaces")
    add_profile_option(parser)


def run(args: argparse.Namespace) -> int:
    profile = profile_of(args)
    command, spec = profile.lookup(args.command_word)
    if spec is None:
        log.warning("note: command word %s is not in profile %s: encoded as given", hexword(command), profile.name)
    text = read_text_arg(args.payload, what="payload") if args.payload else ""
    if text and not args.raw:
        parse_json_arg(text, what="payload")
    data = text.encode("utf-8")
    if len(data) > MAX_PAYLOAD:
        raise UsageError(f"payload too long: expected at most {MAX_PAYLOAD} bytes, got {len(data)}")
    frame = encode(command, data)
    print(frame.hex(" ") if args.spaced else frame.hex())
    return 0
