"""proto-probe sim: run the reference controller until interrupted."""

from __future__ import annotations

import argparse
import logging
import sys
from typing import TYPE_CHECKING

from ..errors import UsageError
from ._common import add_profile_option, warn_beyond_loopback

if TYPE_CHECKING:
    from ..sim.state import Controller
    from ..sim.variation import Variation

HELP = (
    "run the reference controller simulator (default 127.0.0.1:6001) until interrupted; "
    "--fault injects a named firmware defect, --list-faults names them; --vary switches on another "
    "legitimate reading of the spec, --list-variations names them"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=6001, help="port to listen on (default 6001; 0 picks one)")
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME",
        help="inject a named firmware defect (repeatable); see --list-faults",
    )
    parser.add_argument("--list-faults", action="store_true", help="print the known faults, one per line")
    parser.add_argument(
        "--from",
        dest="from_files",
        nargs="+",
        default=None,
        metavar="FILE",
        help="a mock controller answering as these recordings (.mcap, .pcap, .pcapng) did (docs/replay.md)",
    )
    parser.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help="switch on a legitimate variation, not a defect (repeatable), e.g. latency=0.3; see --list-variations",
    )
    parser.add_argument("--list-variations", action="store_true", help="print the known variations, one per line")
    parser.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        metavar="S",
        help="drop a connection silent for S seconds (default: the profile's, 6 s like the controller; 0 never)",
    )
    parser.add_argument(
        "--reply-delay",
        type=float,
        default=3.0,
        metavar="S",
        help="delay of the slow-reply fault, in seconds (default 3)",
    )
    parser.add_argument(
        "--poses", metavar="FILE", help="YAML or JSON scenario of the poses the operator jogs to before each sample"
    )
    parser.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="log every frame received and sent, and every ignored input, on stderr",
    )
    add_profile_option(parser)


def run(args: argparse.Namespace) -> int:
    from ..sim.faults import FAULTS, FaultSet, fault_line
    from ..sim.variation import VARIATIONS, parse_variations, variation_line

    if args.list_faults or args.list_variations:
        for fault in FAULTS if args.list_faults else ():
            print(fault_line(fault))
        for spec in VARIATIONS if args.list_variations else ():
            print(variation_line(spec))
        return 0
    faults = FaultSet(args.fault)
    variation = parse_variations(args.vary)
    if args.idle_timeout is not None and args.idle_timeout < 0:
        raise UsageError(f"--idle-timeout must be >= 0 seconds, got {args.idle_timeout:g}")
    if args.reply_delay < 0:
        raise UsageError(f"--reply-delay must be >= 0 seconds, got {args.reply_delay:g}")
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be 0-65535, got {args.port}")

    import asyncio

    from ..sim.poses import DEFAULT_JOG, load_scenario
    from ..sim.server import make_controller

    jog = load_scenario(args.poses) if args.poses else DEFAULT_JOG
    if args.from_files:
        if faults:
            raise UsageError("--fault cannot be combined with --from: the mock answers as recorded")
        controller: Controller = _recorded(args.from_files, args.profile, variation)
    else:
        controller = make_controller(faults, jog, args.profile, variation)
    if args.idle_timeout is None:
        args.idle_timeout = float(controller.profile.heartbeat.get("idle_timeout_s", 6.0))
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s sim %(message)s"))
    logger = logging.getLogger("proto_probe.sim")
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if args.verbose else getattr(args, "log_level", logging.WARNING))  # or -v / -q
    logger.propagate = False  # its own timestamped lines, not the CLI's handler too
    return asyncio.run(_serve(controller, args))


def _recorded(paths: list[str], profile_name: str, variation: Variation) -> Controller:
    """The mock of ``sim --from``: every file's records, connections numbered apart."""
    from ..capture.sources import read_records
    from ..protocol.catalog import load_profile
    from ..sim.recorded import RecordedController
    from ..trace.records import Record

    profile = load_profile(profile_name)
    records: list[Record] = []
    for path in paths:
        base = max((r.conn for r in records), default=0)
        read = list(read_records(path, profile))
        first = len(records)
        records += [Record(first + i, r.t, r.conn + base, r.dir, r.item) for i, r in enumerate(read)]
    return RecordedController(profile, records, variation)


async def _serve(controller: Controller, args: argparse.Namespace) -> int:
    import asyncio
    import signal

    from ..sim.server import SimServer

    server = SimServer(controller, idle_timeout=args.idle_timeout, reply_delay=args.reply_delay)
    host, port = await server.start(args.host, args.port)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    warn_beyond_loopback(host, port)
    print(f"sim listening on {host}:{port}", flush=True)
    try:
        await stop.wait()
    finally:
        await server.close()
        summary = getattr(controller, "summary", None)
        if summary is not None:  # the mock of --from: what it answered, and what not
            print(f"sim --from: {summary()}", file=sys.stderr, flush=True)
    return 0
