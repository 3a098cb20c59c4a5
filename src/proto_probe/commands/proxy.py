"""proto-probe proxy: the passive recording proxy (see proxy.py for what it does on the wire)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError, UsageError
from ._common import add_profile_option, profile_of, warn_beyond_loopback

HELP = (
    "passive recording proxy: relays bytes unchanged both ways between clients and the upstream "
    "controller and records every frame, decode error and connection event to an MCAP file"
)


def parse_address(text: str, *, what: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``[V6]:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1)."""
    value = text.strip()
    host, sep, port = value.rpartition(":")
    if not sep:
        host, port = "", value
    host = host.strip("[]") or default_host
    try:
        number = int(port)
    except ValueError:
        raise UsageError(f"bad {what} address {text!r}: expected HOST:PORT") from None
    if not 0 <= number <= 65535:
        raise UsageError(f"bad {what} address {text!r}: port must be 0-65535")
    return host, number


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        metavar="H:P",
        default="127.0.0.1:6001",
        help="address to accept clients on (default 127.0.0.1:6001; 0.0.0.0:P for every interface)",
    )
    parser.add_argument("--upstream", metavar="H:P", required=True, help="the controller to relay to")
    parser.add_argument("--record", metavar="FILE.mcap", required=True, help="MCAP recording to write")
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the upstream to accept a connection (default 5)",
    )
    parser.add_argument(
        "--max-payload",
        type=int,
        metavar="N",
        help="longest payload a frame may declare, in bytes (default: the profile's, 65535; one vendor page says 2000)",
    )
    add_profile_option(parser)


def _say(line: str) -> None:
    print(line, flush=True)


def run(args: argparse.Namespace) -> int:
    profile = profile_of(args)
    listen = parse_address(args.listen, what="--listen")
    upstream = parse_address(args.upstream, what="--upstream")
    record = Path(args.record)
    if args.connect_timeout <= 0:
        raise UsageError("--connect-timeout must be positive")
    if args.max_payload is not None and not 0 <= args.max_payload <= 65535:
        raise UsageError(f"--max-payload must be 0-65535, got {args.max_payload}")
    import asyncio
    import signal

    from ..proxy.relay import Relay, addr_text, new_event_loop, serve

    async def main() -> str:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def started(relay: Relay) -> None:
            running.append(relay)
            warn_beyond_loopback(*relay.address[:2])
            _say(
                f"proto-probe proxy: listening on {addr_text(relay.address)}, relaying to {addr_text(upstream)}, "
                f"recording to {record} (Ctrl-C to stop)"
            )

        try:
            stats = await serve(
                listen,
                upstream,
                record,
                profile,
                stop=stop,
                log=_say,
                started=started,
                connect_timeout=args.connect_timeout,
                max_payload=args.max_payload,
            )
        except OSError as exc:
            raise UsageError(f"cannot listen on {addr_text(listen)}: {exc.strerror or exc}") from None
        return stats.summary()

    running: list[Relay] = []
    with asyncio.Runner(loop_factory=new_event_loop) as runner:
        summary = runner.run(main())
    failed = running[0].recorder.failed if running else None
    _say(f"proto-probe proxy: stopped: {summary}; recording {record} {'stopped early' if failed else 'finished'}")
    sys.stdout.flush()
    if failed:  # relaying went on, but the recording is not whole: not a clean stop
        raise InputError(f"recording {record} stopped early ({failed}); it holds what was recorded before")
    return 0
