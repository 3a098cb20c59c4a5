"""The sim's IO shell: an asyncio TCP server around the pure `state.Controller`.

One `ResyncDecoder` per connection (payload JSON checked, never stalled by a bogus header); every frame goes to the one
controller shared by all connections, with ``time.time()`` as its clock.  Anything malformed
or invalid is logged and ignored; the decoder resynchronises and the connection goes on.
A connection from which nothing arrived for ``idle_timeout`` seconds is closed, like the real
controller does after about 6 s.

Wire-level faults live here: a corrupted CRC, a delayed reply, replies split into single
bytes or coalesced, a connection closed on a malformed frame.

`running_sim()` runs a server in a background thread (its own event loop) for tests and for
the certifier's built-in target.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading
import time
from collections.abc import Awaitable, Callable, Iterator, Sequence
from dataclasses import dataclass, field

from ..errors import UsageError
from ..protocol.catalog import DEFAULT_PROFILE, hexword, load_profile
from ..wire.frame import DecodeError, Frame, encode, parse_payload
from .faults import BY_NAME, FaultSet
from .poses import DEFAULT_JOG, JogScript
from .reply import Reply
from .state import Controller
from .variation import Variation
from .wire import ResyncDecoder

log = logging.getLogger("proto_probe.sim")

#: a split reply pauses this long after its first byte and then every `SPLIT_BURST` bytes, so that
#: a reader sees the pieces (every byte is its own write, hence its own TCP segment, anyway)
SPLIT_GAP = 0.001
SPLIT_BURST = 64
#: coalesced replies are held back this long, then written together in one write
COALESCE_WINDOW = 0.05
_READ_SIZE = 65536
#: replies queued for a client that does not read; beyond this the sim stops reading from it
_MAX_QUEUED = 256
_LOG_PAYLOAD = 400  #: payload characters shown per frame in the log
#: shutting down: the loop iterations connections accepted meanwhile have to get their transport,
#: then rounds of aborting the connections, and how long each waits for the handlers
_CLOSE_ROUNDS = 3
_CLOSE_WAIT = 1.0
_ACCEPT_STEPS = 8


def _shown(payload: bytes) -> str:
    text = payload.decode("utf-8", "replace")
    return text if len(text) <= _LOG_PAYLOAD else text[:_LOG_PAYLOAD] + "..."


def corrupt_crc(frame: bytes) -> bytes:
    """The frame with its CRC's lowest bit flipped (the bad-reply-crc fault)."""
    return frame[:-1] + bytes([frame[-1] ^ 0x01])


@dataclass(slots=True)
class _Outbox:
    """Serialises one connection's writes (a split reply is never interleaved with another).

    Each queued write carries the loop time it is due at; with a latency every reply waits for
    its own due time, and since they are queued in order they also go out in order.
    """

    writer: asyncio.StreamWriter
    split: bool
    coalesce: bool
    latency: float = 0.0
    queue: asyncio.Queue[tuple[float, bytes] | None] = field(default_factory=asyncio.Queue)
    timers: set[asyncio.TimerHandle] = field(default_factory=set)

    def put(self, data: bytes) -> None:
        self.queue.put_nowait((asyncio.get_running_loop().time() + self.latency, data))

    def put_later(self, delay: float, data: bytes) -> None:
        """Queue ``data`` after ``delay`` seconds (plus the latency): later replies overtake it."""
        loop = asyncio.get_running_loop()

        def fire() -> None:
            self.timers.discard(handle)
            self.queue.put_nowait((loop.time(), data))

        handle = loop.call_later(delay + self.latency, fire)
        self.timers.add(handle)

    def cancel_timers(self) -> None:
        for handle in self.timers:
            handle.cancel()
        self.timers.clear()

    async def pump(self) -> None:
        """Write queued replies, each at its due time, until a None arrives (the end of the connection)."""
        loop = asyncio.get_running_loop()
        while True:
            item = await self.queue.get()
            if item is None:
                return
            due, data = item
            stop = False
            if self.coalesce:
                await asyncio.sleep(COALESCE_WINDOW)
                while not self.queue.empty():
                    more = self.queue.get_nowait()
                    self.queue.task_done()
                    if more is None:
                        stop = True
                        break
                    due = max(due, more[0])
                    data += more[1]
            wait = due - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            if self.split:
                for i in range(len(data)):
                    self.writer.write(data[i : i + 1])
                    await self.writer.drain()
                    await asyncio.sleep(SPLIT_GAP if i % SPLIT_BURST == 0 else 0)
            else:
                self.writer.write(data)
                await self.writer.drain()
            self.queue.task_done()
            if stop:
                return


class SimServer:
    """The simulated controller's TCP server (asyncio); state shared by all connections."""

    def __init__(
        self,
        controller: Controller,
        *,
        idle_timeout: float = 6.0,
        reply_delay: float = 3.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.controller = controller
        self.faults: FaultSet = controller.faults
        self.idle_timeout = idle_timeout
        self.reply_delay = reply_delay
        self.clock = clock
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._conns: set[_Connection] = set()
        #: every open transport, also of a connection whose handler has not started yet
        self.transports: set[asyncio.Transport] = set()
        self._next_conn = 1
        #: set by `close()`: connections stop at their next step, new ones are cut off at once
        self.closing = False

    @property
    def address(self) -> tuple[str, int]:
        if self._server is None or not self._server.sockets:
            raise RuntimeError("the sim is not listening")
        host, port = self._server.sockets[0].getsockname()[:2]
        return str(host), int(port)

    async def start(self, host: str = "127.0.0.1", port: int = 6001) -> tuple[str, int]:
        """Listen on host:port (port 0 picks a free one); UsageError when that is impossible."""
        loop = asyncio.get_running_loop()

        def protocol() -> _Protocol:
            return _Protocol(self, asyncio.StreamReader(loop=loop), self._accept, loop)

        try:
            self._server = await loop.create_server(protocol, host, port, reuse_address=True)
        except (OSError, OverflowError) as exc:
            raise UsageError(
                f"cannot listen on {host}:{port}: {exc.strerror or exc}"
                if isinstance(exc, OSError)
                else f"cannot listen on {host}:{port}: {exc}"
            ) from None
        log.info(
            "listening on %s:%d, faults: %s, variations: %s",
            *self.address,
            ", ".join(self.faults.names) or "none",
            ", ".join(self.controller.variation.names) or "none",
        )
        return self.address

    async def close(self) -> None:
        """Stop accepting, cut every connection off and wait for their handlers to finish.

        Never waits on a client: each transport is aborted (nothing more is read or written,
        unsent replies are dropped), so a client that keeps sending cannot keep its handler
        busy; a cancellation alone is not enough (``wait_for`` can swallow it when the read it
        waits on completes at the same moment, which a hammering client makes likely).
        """
        self.closing = True
        if self._server is not None:
            # stop accepting first, and let the connections accepted meanwhile get their transport
            # (cut off by `_Protocol`): closing the server under an accept in flight leaks its socket
            loop = asyncio.get_running_loop()
            for sock in self._server.sockets:
                with contextlib.suppress(NotImplementedError, ValueError, OSError):
                    loop.remove_reader(sock.fileno())
            for _ in range(_ACCEPT_STEPS):
                await asyncio.sleep(0)
            self._server.close()
        for _ in range(_CLOSE_ROUNDS):
            for transport in list(self.transports):
                transport.abort()
            for connection in list(self._conns):
                connection.abort()
            for task in list(self._tasks):
                task.cancel()
            if self._tasks:
                await asyncio.wait(list(self._tasks), timeout=_CLOSE_WAIT)
            if not self._tasks and not self.transports:
                break
            await asyncio.sleep(0)  # the aborted transports report their loss
        if self._tasks:
            log.warning("%d connection handler(s) did not end", len(self._tasks))
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self.closing:  # accepted just before the server stopped listening
            writer.transport.abort()
            return
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        conn = self._next_conn
        self._next_conn += 1
        connection = _Connection(self, conn, reader, writer)
        self._conns.add(connection)
        try:
            await connection.run()
        except asyncio.CancelledError:
            pass
        finally:
            self._conns.discard(connection)
            self._tasks.discard(task)


class _Protocol(asyncio.StreamReaderProtocol):
    """The streams protocol, keeping the server's list of open transports."""

    def __init__(
        self,
        server: SimServer,
        reader: asyncio.StreamReader,
        handler: Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]],
        loop: asyncio.AbstractEventLoop,
    ) -> None:
        super().__init__(reader, handler, loop=loop)
        self._sim = server
        self._tracked: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        if isinstance(transport, asyncio.Transport):
            self._tracked = transport
            self._sim.transports.add(transport)
            if self._sim.closing:  # accepted while shutting down
                transport.abort()
        super().connection_made(transport)

    def connection_lost(self, exc: Exception | None) -> None:
        if self._tracked is not None:
            self._sim.transports.discard(self._tracked)
        super().connection_lost(exc)


class _Connection:
    def __init__(
        self, server: SimServer, conn: int, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        self.server = server
        self.conn = conn
        self.reader = reader
        self.writer = writer
        self.faults = server.faults
        self.decoder = ResyncDecoder(server.controller.profile.max_payload, check_payload=True)
        self.outbox = _Outbox(
            writer,
            "split-replies" in self.faults,
            "coalesce-replies" in self.faults,
            server.controller.variation.latency,
        )
        self.pump: asyncio.Task[None] | None = None
        peer = writer.get_extra_info("peername")
        self.peer = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    async def run(self) -> None:
        log.info("conn %d: open from %s", self.conn, self.peer)
        self.pump = pump = asyncio.create_task(self.outbox.pump())
        why = "closed by the client"
        try:
            why = await self._read_loop()
        except (ConnectionError, OSError) as exc:
            why = f"connection error: {exc}"
        finally:
            self.outbox.cancel_timers()
            if self.server.closing:
                why = "the sim is shutting down"
                self.abort()
            else:  # the replies already queued still go out
                self.outbox.queue.put_nowait(None)
                try:
                    await asyncio.wait_for(pump, 5.0)
                except (TimeoutError, ConnectionError, OSError, asyncio.CancelledError):
                    pump.cancel()
            self.writer.close()
            with contextlib.suppress(ConnectionError, OSError, TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(self.writer.wait_closed(), 1.0)
            log.info("conn %d: %s", self.conn, why)

    def abort(self) -> None:
        """Cut the connection off now: no more reading, unsent replies dropped."""
        self.outbox.cancel_timers()
        if self.pump is not None:
            self.pump.cancel()
        self.writer.transport.abort()

    async def _read_loop(self) -> str:
        timeout = self.server.idle_timeout if self.server.idle_timeout > 0 else None
        while not self.server.closing:
            try:
                data = await asyncio.wait_for(self.reader.read(_READ_SIZE), timeout)
            except TimeoutError:
                return f"nothing received for {self.server.idle_timeout:g} s: dropped"
            items = self.decoder.feed(data) if data else self.decoder.close()
            for item in items:
                if isinstance(item, Frame):
                    try:
                        self._on_frame(item)
                    except Exception:  # a bug of the sim must not end the connection
                        log.exception("conn %d: internal error on %s", self.conn, hexword(item.command))
                else:
                    self._ignore_error(item)
                    if "close-on-malformed" in self.faults:
                        return f"closed on a malformed frame ({item.kind}), fault close-on-malformed"
            if not data:
                return "closed by the client"
            if self.outbox.queue.qsize() > _MAX_QUEUED and self.pump is not None and not self.pump.done():
                # the client does not read its replies: stop reading its requests until it does
                try:
                    await asyncio.wait_for(self.outbox.queue.join(), timeout)
                except TimeoutError:
                    return f"replies not read for {self.server.idle_timeout:g} s: dropped"
        return "the sim is shutting down"

    def _ignore_error(self, error: DecodeError) -> None:
        log.info("conn %d: ignored %s", self.conn, error)

    def _on_frame(self, frame: Frame) -> None:
        log.debug("conn %d: recv %s %s", self.conn, hexword(frame.command), _shown(frame.payload))
        payload, problem = parse_payload(frame)
        if problem is not None:  # cannot happen with check_payload, kept for safety
            self._ignore_error(problem)
            return
        outcome = self.server.controller.receive(frame.command, payload, self.server.clock())
        if outcome.ignored is not None:
            log.info("conn %d: ignored %s", self.conn, outcome.ignored)
        if outcome.note is not None:
            log.info("conn %d: %s", self.conn, outcome.note)
        for reply in outcome.replies:
            self._send(frame.command, reply)

    def _send(self, request: int, reply: Reply) -> None:
        body = reply.text(self.server.controller.variation)
        data = encode(reply.command, body)
        notes = []
        if "bad-reply-crc" in self.faults and reply.command == BY_NAME["bad-reply-crc"].command:
            data = corrupt_crc(data)
            notes.append("CRC corrupted")
        if "slow-reply" in self.faults and request == BY_NAME["slow-reply"].command:
            notes.append(f"delayed {self.server.reply_delay:g} s")
            self.outbox.put_later(self.server.reply_delay, data)
        else:
            self.outbox.put(data)
        log.debug(
            "conn %d: send %s %s%s",
            self.conn,
            hexword(reply.command),
            _shown(body),
            f" ({', '.join(notes)})" if notes else "",
        )


@dataclass(frozen=True, slots=True)
class RunningSim:
    """A sim running in a background thread: where it listens, and its (shared) controller."""

    host: str
    port: int
    controller: Controller

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def faults(self) -> tuple[str, ...]:
        return self.controller.faults.names

    @property
    def variation(self) -> Variation:
        return self.controller.variation


class _SimThread(threading.Thread):
    def __init__(self, server: SimServer, host: str, port: int) -> None:
        super().__init__(name=f"proto-probe-sim-{host}:{port}", daemon=True)
        self.server = server
        self.host, self.port = host, port
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.bound: tuple[str, int] | None = None
        self._event_loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported to the starting thread
            self.error = exc
        finally:
            self.ready.set()

    async def _main(self) -> None:
        self._event_loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        try:
            self.bound = await self.server.start(self.host, self.port)
        finally:
            self.ready.set()
        try:
            await self._stop_event.wait()
        finally:
            await self.server.close()

    def stop(self, timeout: float = 10.0) -> None:
        loop, stop = self._event_loop, self._stop_event
        if loop is not None and stop is not None and self.is_alive():
            with contextlib.suppress(RuntimeError):  # the loop already ended
                loop.call_soon_threadsafe(stop.set)
        self.join(timeout)
        if self.is_alive():
            raise RuntimeError("the sim thread did not stop in time")


def make_controller(
    faults: Sequence[str] | FaultSet = (),
    poses: Sequence[Sequence[float]] | JogScript | None = None,
    profile: str = DEFAULT_PROFILE,
    variation: Variation | None = None,
) -> Controller:
    """A controller with these faults, this jog scenario and variation; UsageError on unknown names."""
    fault_set = faults if isinstance(faults, FaultSet) else FaultSet(faults)
    if poses is None:
        jog = DEFAULT_JOG
    elif isinstance(poses, JogScript):
        jog = poses
    else:
        try:
            jog = JogScript.of(poses)
        except ValueError as exc:
            raise UsageError(f"bad poses: {exc}") from None
    return Controller(load_profile(profile), jog=jog, faults=fault_set, variation=variation)


@contextlib.contextmanager
def running_sim(
    faults: Sequence[str] | FaultSet = (),
    host: str = "127.0.0.1",
    port: int = 0,
    idle_timeout: float = 6.0,
    reply_delay: float = 3.0,
    poses: Sequence[Sequence[float]] | JogScript | None = None,
    profile: str = DEFAULT_PROFILE,
    variation: Variation | None = None,
) -> Iterator[RunningSim]:
    """Run a sim in a background thread for the duration of the ``with`` block.

    ``variation`` switches on legitimate readings of the spec other than the sim's own
    (sim/variation.py), e.g. ``Variation(latency=0.3)`` for replies 300 ms late.

    Start-up waits until the server listens (a bind failure is a UsageError); leaving the
    block stops accepting, cuts every connection off (`SimServer.close`) and joins the thread.
    """
    controller = make_controller(faults, poses, profile, variation)
    server = SimServer(controller, idle_timeout=idle_timeout, reply_delay=reply_delay)
    thread = _SimThread(server, host, port)
    thread.start()
    if not thread.ready.wait(30.0):
        thread.stop()
        raise RuntimeError("the sim did not start in time")
    if thread.bound is None:
        thread.join(10.0)
        error = thread.error
        if isinstance(error, UsageError):
            raise UsageError(str(error)) from None
        raise RuntimeError(f"the sim failed to start: {error!r}")
    try:
        yield RunningSim(thread.bound[0], thread.bound[1], controller)
    finally:
        thread.stop()
