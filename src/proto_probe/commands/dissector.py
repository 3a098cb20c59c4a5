"""proto-probe dissector: write the Wireshark Lua dissector generated from the profile's catalog."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .. import __version__
from ..errors import UsageError
from ._common import add_profile_option, profile_of

HELP = (
    "write a Wireshark Lua dissector generated from the profile's catalog (spec names, reply pairing, "
    "ports) to --out FILE.lua"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        metavar="FILE.lua",
        required=True,
        help="where to write it (- for stdout); install it into ~/.local/lib/wireshark/plugins/",
    )
    add_profile_option(parser)


def run(args: argparse.Namespace) -> int:
    from ..wireshark import dissector_lua  # here: the other commands' start-up does not load it

    text = dissector_lua(profile_of(args), __version__)
    if args.out == "-":
        sys.stdout.write(text)
        return 0
    try:
        Path(args.out).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    return 0
