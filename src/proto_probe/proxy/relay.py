"""The passive recording proxy: relays bytes unchanged both ways and records what it sees.

For each client it accepts, the proxy opens one connection to the upstream (the controller)
and relays bytes as they come, both ways, unchanged and undelayed: each chunk is written to
the other side first, then handed to the recorder process (`recorder.Recorder`), which
decodes it and records its frames and decode errors off the relay's critical path.  Garbage,
bad CRCs, partial frames and invalid JSON are relayed like everything else and recorded as
errors.

Connection semantics, as TCP has them:

- EOF (FIN) from one side is passed on as a half-close (``shutdown(SHUT_WR)``) to the other;
  the other direction goes on until it ends too.
- An abrupt end (RST, or an error) on one side aborts the other with an RST (SO_LINGER 0).
- An upstream that cannot be reached records a ``refused`` event and closes the client; the
  proxy keeps serving.
- Flow control: a side that cannot take more data pauses reading from the other; a recorder
  that falls behind pauses reading from every side (nothing is dropped, memory is bounded).

`Relay` is the asyncio core; `serve()` is what ``proto-probe proxy`` runs (and what
`proxythread.running_proxy()` runs in a background thread, for tests and whatever needs a
proxy in-process).
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import os
import socket
import struct
import time
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import cast

from ..protocol.catalog import Profile
from ..recording.writer import open_recording
from ..trace.observer import ConnStats, ProxyStats, RecordSink
from ..trace.records import Direction
from .feed import Pin
from .recorder import Recorder, RecorderConfig

C2S, S2C = Direction.C2S, Direction.S2C
Address = tuple[str, int]
__all__ = ["ProxyStats", "RecordSink", "Relay", "new_event_loop", "serve"]

#: why a side is not being read (a bit each)
PEER_FULL, RECORDER_BEHIND, CONNECTING = 1, 2, 4


def _quiet(line: str) -> None:
    pass


def new_event_loop() -> asyncio.AbstractEventLoop:
    """uvloop's event loop when it is installed, else asyncio's; ``PROTO_PROBE_UVLOOP=0`` chooses
    asyncio's.  An optional accelerator, not a dependency (its loop is cheaper, but most of the
    relay's cost per chunk is the socket calls, so the gain is small): the proxy behaves the same
    on both, and the tests run on whichever is there."""
    if os.environ.get("PROTO_PROBE_UVLOOP", "1") != "0":
        try:
            uvloop = importlib.import_module("uvloop")
        except ImportError:
            pass
        else:
            loop: asyncio.AbstractEventLoop = uvloop.new_event_loop()
            return loop
    return asyncio.new_event_loop()


def addr_text(addr: Address) -> str:
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _reset(transport: asyncio.BaseTransport | None) -> None:
    """Close with an RST (SO_LINGER 0), to pass an abrupt end on as one."""
    if transport is None or transport.is_closing():
        return
    sock = transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    transport.abort()  # type: ignore[attr-defined]


class _Link:
    """One relayed connection: the client's transport and the upstream's."""

    def __init__(self, relay: Relay, conn: int) -> None:
        self.relay = relay
        self.conn = conn
        self.client: asyncio.Transport | None = None
        self.upstream: asyncio.Transport | None = None
        self.eof = {C2S: False, S2C: False}
        self.holds = {C2S: 0, S2C: 0}  #: per direction, why its source is not read (bits)
        self.pins: dict[Direction, Pin | None] = {C2S: None, S2C: None}  #: per direction, its destination's
        self.early: list[tuple[float, bytes]] = []  #: client bytes received before the upstream was connected
        self.lost = 0
        self.finished = False
        self.done = asyncio.Event()
        self.started = time.monotonic()

    def other(self, direction: Direction) -> asyncio.Transport | None:
        return self.upstream if direction is C2S else self.client

    def source(self, direction: Direction) -> asyncio.Transport | None:
        return self.client if direction is C2S else self.upstream

    def hold(self, direction: Direction, why: int) -> None:
        """Stop reading the bytes of ``direction`` (for reason ``why``) until `release`."""
        was = self.holds[direction]
        self.holds[direction] = was | why
        src = self.source(direction)
        if not was and src is not None and not src.is_closing():
            src.pause_reading()

    def release(self, direction: Direction, why: int) -> None:
        was = self.holds[direction]
        self.holds[direction] = was & ~why
        src = self.source(direction)
        if was and not self.holds[direction] and src is not None and not src.is_closing():
            src.resume_reading()

    def relay_data(self, direction: Direction, n: int) -> None:
        """``n`` bytes of ``direction`` were read into the recorder's buffer: relay them, then observe them."""
        t = time.time()
        recorder = self.relay.recorder
        data = recorder.filled(n)
        dest = self.other(direction)
        if dest is None and self.holds[C2S] & CONNECTING:
            # the client's first bytes, before the upstream is connected: uvloop reads them even
            # when paused in connection_made (asyncio does not); they wait, and reading stops now
            self.early.append((t, bytes(data)))
            if self.client is not None:
                self.client.pause_reading()
            return
        pin = None
        if dest is not None and not dest.is_closing():
            dest.write(data)  # relay first ...
            if dest.get_write_buffer_size():  # the transport keeps (a view of) the rest for later
                pin = self.pins[direction] = self.pins[direction] or Pin()
        recorder.received(t, self.conn, direction, data, pin)  # ... then hand it to the recorder

    def drained(self, direction: Direction) -> None:
        """The transport taking ``direction``'s bytes has written all it held (or is gone)."""
        pin, self.pins[direction] = self.pins[direction], None
        if pin is not None:
            pin.held = False
            self.relay.recorder.unpinned()

    def upstream_connected(self, transport: asyncio.Transport) -> None:
        self.upstream = transport
        if self.holds[S2C]:
            transport.pause_reading()
        early, self.early = self.early, []
        for t, data in early:
            transport.write(data)
            self.relay.recorder.data(t, self.conn, C2S, data)
        self.release(C2S, CONNECTING)
        # FINs that came before the upstream was connected, passed on now: the client's, with its
        # first bytes; the upstream's, when uvloop delivers its bytes and FIN before create_connection
        # returns.  Both are passed on before a connection with both ends closed is finished.
        held = [d for d in (C2S, S2C) if self.eof[d]]
        for direction in held:
            self.eof[direction] = False
        for direction in held:
            self.relay_eof(direction)

    def relay_eof(self, direction: Direction) -> None:
        if self.upstream is None and self.holds[C2S] & CONNECTING:
            self.eof[direction] = True  # passed on once the upstream is connected
            return
        self.eof[direction] = True
        self.relay.recorder.end(time.time(), self.conn, direction)
        dest = self.other(direction)
        if dest is not None and not dest.is_closing() and dest.can_write_eof():
            dest.write_eof()
        if self.eof[C2S] and self.eof[S2C]:
            self.finish("closed")
            for tr in (self.client, self.upstream):
                if tr is not None:
                    tr.close()

    def lost_side(self, direction: Direction, exc: Exception | None) -> None:
        """The transport carrying ``direction``'s bytes is gone."""
        self.lost += 1
        if not self.finished and (exc is not None or not self.eof[direction]):
            # gone without a FIN of its own: an abrupt end, passed on as one
            who = "client" if direction is C2S else "controller"
            self.finish(f"reset by {who}" + (f": {exc}" if exc is not None else ""))
            _reset(self.other(direction))
        if self.lost >= 2 or (self.upstream is None and direction is C2S):
            self.finish("closed")
            self.done.set()

    def finish(self, detail: str, *, refused: bool = False) -> None:
        if self.finished:
            return
        self.finished = True
        relay = self.relay
        relay.links.pop(self.conn, None)
        if refused:
            relay.stats.refused += 1
        how = f"refused ({detail})" if refused else "closed" if detail == "closed" else f"closed ({detail})"
        took = f"{time.monotonic() - self.started:.1f} s"

        def closed(per: ConnStats | None) -> None:  # once the recorder has seen all of it
            if per is None:
                relay.log(f"conn {self.conn} {how}: {took} (not recorded)")
                return
            relay.stats.add(per)
            relay.log(
                f"conn {self.conn} {how}: c2s {per.frames[C2S]} frames, s2c {per.frames[S2C]} frames, "
                f"{per.errors} errors, {took}"
            )

        relay.recorder.close(time.time(), self.conn, detail, refused, closed)


class _Side(asyncio.BufferedProtocol):
    """The protocol of one transport; ``direction`` is the direction of the bytes it receives.  It reads
    into the recorder's buffer (shared with the recorder process), and relays from there."""

    def __init__(self, link: _Link, direction: Direction) -> None:
        self.link = link
        self.direction = direction
        self.recorder = link.relay.recorder

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # told of every byte it keeps, so that it is told when it has written them all out (`drained`)
        cast(asyncio.WriteTransport, transport).set_write_buffer_limits(high=0, low=0)

    def get_buffer(self, sizehint: int) -> memoryview:
        return self.recorder.buffer()

    def buffer_updated(self, nbytes: int) -> None:
        self.link.relay_data(self.direction, nbytes)

    def eof_received(self) -> bool:
        self.link.relay_eof(self.direction)
        return True  # keep the transport: the other direction may still carry data

    def connection_lost(self, exc: Exception | None) -> None:
        self.link.drained(self.direction.other)
        self.link.lost_side(self.direction, exc)

    # flow control: while this side's peer has not taken all it was given, stop reading from the other side
    def pause_writing(self) -> None:
        self.link.hold(self.direction.other, PEER_FULL)
        self.link.relay.stats.pauses += 1

    def resume_writing(self) -> None:
        self.link.release(self.direction.other, PEER_FULL)
        self.link.drained(self.direction.other)


class _ClientSide(_Side):
    def __init__(self, relay: Relay) -> None:
        relay.count += 1
        super().__init__(_Link(relay, relay.count), C2S)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        link = self.link
        link.client = cast(asyncio.Transport, transport)  # (uvloop's transports are not its subclasses)
        link.hold(C2S, CONNECTING)  # until the upstream is connected
        _nodelay(transport)
        relay = link.relay
        relay.links[link.conn] = link
        relay.stats.connections += 1
        if relay.recorder.held:
            link.hold(C2S, RECORDER_BEHIND)
            link.holds[S2C] |= RECORDER_BEHIND  # the upstream is paused as soon as it is connected
        peer = transport.get_extra_info("peername")
        relay.recorder.open(time.time(), link.conn, f"{addr_text(peer)} -> {addr_text(relay.upstream)}")
        relay.log(f"conn {link.conn} open: {addr_text(peer)} -> {addr_text(relay.upstream)}")
        relay.spawn(self._connect())

    async def _connect(self) -> None:
        link, relay = self.link, self.link.relay
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await asyncio.wait_for(
                loop.create_connection(lambda: _Side(link, S2C), *relay.upstream), relay.connect_timeout
            )
        except (OSError, TimeoutError) as exc:
            why = str(exc) or type(exc).__name__
            link.finish(f"upstream {addr_text(relay.upstream)} unreachable: {why}", refused=True)
            if link.client is not None:
                link.client.close()
            return
        if link.finished:  # the client went away (or the proxy stopped) meanwhile
            transport.close()
            return
        _nodelay(transport)
        link.upstream_connected(transport)


def _nodelay(transport: asyncio.BaseTransport) -> None:
    sock = transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


class Relay:
    """The asyncio proxy server: ``await start()``, then ``await stop()``."""

    def __init__(
        self,
        listen: Address,
        upstream: Address,
        recording: RecorderConfig,
        *,
        sinks: list[RecordSink] | None = None,
        log: Callable[[str], None] = _quiet,
        connect_timeout: float = 5.0,
    ) -> None:
        self.listen = listen
        self.upstream = upstream
        self.log = log
        self.connect_timeout = connect_timeout
        self.stats = ProxyStats()
        self.recorder = Recorder(recording, sinks=sinks, log=log, hold=self._recorder_behind)
        self.links: dict[int, _Link] = {}
        self.count = 0
        self.address: Address = listen
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    def _recorder_behind(self, behind: bool) -> None:
        """The recorder is behind (stop reading every side) or has caught up (read again)."""
        if behind:
            self.stats.waits += 1
        for link in list(self.links.values()):
            for direction in (C2S, S2C):
                if behind:
                    link.hold(direction, RECORDER_BEHIND)
                else:
                    link.release(direction, RECORDER_BEHIND)

    def spawn(self, coro: Coroutine[object, object, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def start(self) -> Address:
        await self.recorder.start()
        loop = asyncio.get_running_loop()
        try:
            self._server = await loop.create_server(lambda: _ClientSide(self), *self.listen)
        except BaseException:
            await self.recorder.finish()
            raise
        self.address = self._server.sockets[0].getsockname()[:2]
        return self.address

    async def stop(self, timeout: float = 2.0) -> None:
        """Stop accepting, end every connection (FIN to both sides), finish the recording."""
        if self._server is not None:
            self._server.close()
        links = list(self.links.values())
        for link in links:
            link.finish("proxy stopped")
            for tr in (link.client, link.upstream):
                if tr is not None:
                    tr.close()
        for task in list(self._tasks):
            task.cancel()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.gather(*(link.done.wait() for link in links)), timeout)
        if self._server is not None:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._server.wait_closed(), timeout)
        await self.recorder.finish()
        self.stats.records = self.recorder.records


async def serve(
    listen: Address,
    upstream: Address,
    record: Path | None,
    profile: Profile,
    *,
    stop: asyncio.Event,
    log: Callable[[str], None] = _quiet,
    sinks: list[RecordSink] | None = None,
    started: Callable[[Relay], None] | None = None,
    connect_timeout: float = 5.0,
    max_payload: int | None = None,
) -> ProxyStats:
    """Run a proxy until ``stop`` is set; the recording is finished properly whatever happens."""
    limit = profile.max_payload if max_payload is None else max_payload
    recording = RecorderConfig(
        profile.name,
        limit,
        record,
        None if record is None else open_recording(record),
        {"command": "proxy", "listen": addr_text(listen), "upstream": addr_text(upstream), "max_payload": str(limit)},
    )
    relay = Relay(listen, upstream, recording, sinks=sinks, log=log, connect_timeout=connect_timeout)
    await relay.start()
    try:
        if started is not None:
            started(relay)
        await stop.wait()
    finally:
        await relay.stop()
    return relay.stats
