"""A recording proxy running in a background thread, for the duration of a ``with`` block: what the
tests use, and whatever needs a proxy in-process (`proxy.serve` on an event loop of its own)."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable, Coroutine, Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import UsageError
from ..protocol.catalog import Profile, load_profile
from ..trace.observer import ProxyStats, RecordSink
from .relay import Address, Relay, addr_text, new_event_loop, serve

__all__ = ["RunningProxy", "running_proxy"]


def _quiet(line: str) -> None:
    pass


@dataclass
class RunningProxy:
    host: str
    port: int
    relay: Relay

    @property
    def stats(self) -> ProxyStats:
        return self.relay.stats


@contextlib.contextmanager
def running_proxy(
    upstream: Address,
    record: Path | str | None = None,
    *,
    listen: Address = ("127.0.0.1", 0),
    profile: Profile | None = None,
    sinks: list[RecordSink] | None = None,
    log: Callable[[str], None] = _quiet,
    connect_timeout: float = 5.0,
    max_payload: int | None = None,
) -> Iterator[RunningProxy]:
    """A proxy running in a background thread for the duration of the ``with`` block."""
    profile = profile or load_profile()
    loop = new_event_loop()
    ready = threading.Event()
    holder: dict[str, object] = {}

    async def main() -> None:
        stop = asyncio.Event()
        holder["stop"] = stop

        def started(relay: Relay) -> None:
            holder["relay"] = relay
            ready.set()

        try:
            await serve(
                listen,
                upstream,
                None if record is None else Path(record),
                profile,
                stop=stop,
                log=log,
                sinks=sinks,
                started=started,
                connect_timeout=connect_timeout,
                max_payload=max_payload,
            )
        except BaseException as exc:
            holder["error"] = exc
            ready.set()
            raise

    thread = threading.Thread(target=lambda: _run(loop, main()), name="proto-probe-proxy", daemon=True)
    thread.start()
    ready.wait(10)
    if "error" in holder or "relay" not in holder:
        thread.join(5)
        error = holder.get("error")
        if isinstance(error, UsageError):
            raise UsageError(str(error))
        if isinstance(error, OSError):
            raise UsageError(f"cannot listen on {addr_text(listen)}: {error.strerror or error}")
        raise RuntimeError(f"proxy did not start: {error!r}")
    relay = holder["relay"]
    assert isinstance(relay, Relay)
    try:
        yield RunningProxy(relay.address[0], relay.address[1], relay)
    finally:
        stop = holder["stop"]
        assert isinstance(stop, asyncio.Event)
        loop.call_soon_threadsafe(stop.set)
        thread.join(10)


def _run(loop: asyncio.AbstractEventLoop, coro: Coroutine[object, object, None]) -> None:
    asyncio.set_event_loop(loop)
    try:
        with contextlib.suppress(BaseException):  # the caller sees the error through ``holder``
            loop.run_until_complete(coro)
    finally:
        loop.close()
