"""Small helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import gc
import ipaddress
import json
import logging
import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

from ..errors import UsageError
from ..protocol.catalog import DEFAULT_PROFILE, Profile, load_profile

#: ``--report F``'s help, for check, certify and replay (the formats of `report.report_format`)
REPORT_HELP = "write the report: JSON for .json, Markdown for .md, self-contained HTML for .html"

log = logging.getLogger("proto_probe")

#: allocations between two passes of the cyclic collector over its youngest generation while a
#: capture or recording is read (`collector_spaced`; Python's default is 700)
YOUNG_COLLECTION: Final = 50_000


@contextmanager
def collector_spaced(young: int = YOUNG_COLLECTION) -> Iterator[None]:
    """The cyclic garbage collector's youngest generation collected every ``young`` allocations
    instead of every 700 while the block runs (its thresholds restored after).

    Reading a capture makes a few objects per packet (segments, frames, records, messages) that
    form no cycles and are freed by reference counting as they pass; the batches in flight survive
    the collector's frequent young passes, and what survives triggers the older generations' and
    then full passes over every object of the process, finding nothing: about a tenth of `check`'s
    time and of `decode`'s (docs/performance.md).  Spaced passes still collect what cycles there
    are: memory stays bounded.
    """
    was = gc.get_threshold()
    if was[0] == 0:  # collection turned off by whoever runs us: left off
        yield
        return
    gc.set_threshold(young, *was[1:])
    try:
        yield
    finally:
        gc.set_threshold(*was)


def is_loopback(host: str) -> bool:
    """Whether a bound address is the loopback interface's (127.0.0.0/8, ::1): only this host can connect."""
    try:
        return ipaddress.ip_address(host.split("%", 1)[0]).is_loopback
    except ValueError:
        return host == "localhost"


def warn_beyond_loopback(host: str, port: int) -> None:
    """A listener bound beyond loopback says so on stderr: nothing authenticates the clients it accepts."""
    if not is_loopback(host):
        log.warning(
            "warning: listening on %s:%d, beyond the loopback interface: any host that can reach it can connect "
            "(proto-probe authenticates no client)",
            host,
            port,
        )


def seconds(text: str) -> float:
    """An option's positive, finite number of seconds (argparse ``type=``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def add_profile_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--profile", default=DEFAULT_PROFILE, metavar="P", help=f"firmware profile (default {DEFAULT_PROFILE})"
    )


def profile_of(args: argparse.Namespace) -> Profile:
    return load_profile(args.profile)


def read_text_arg(value: str, *, what: str) -> str:
    """A JSON argument: ``-`` reads stdin, an existing file path is read, else the text itself."""
    if value == "-":
        return sys.stdin.read()
    path = Path(value)
    if not value.lstrip().startswith(("{", "[", '"')) and _is_file(path):
        try:
            return path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"cannot read {what} file {value}: {exc}") from exc
    return value


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError:
        return False


def parse_json_arg(text: str, *, what: str) -> Any:
    try:
        return json.loads(text, parse_constant=_no_constant)
    except ValueError as exc:
        raise UsageError(f"invalid JSON in {what}: {exc}") from None


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def parse_hex(text: str) -> bytes:
    cleaned = "".join(text.split()).replace(":", "")
    if cleaned[:2].lower() == "0x":
        cleaned = cleaned[2:]
    try:
        return bytes.fromhex(cleaned)
    except ValueError:
        bad = next((c for c in cleaned if c not in "0123456789abcdefABCDEF"), None)
        why = f"non-hex character {bad!r}" if bad else "odd number of hex digits"
        raise UsageError(f"malformed hex: {why}") from None
