"""The relay's side of the recorder process: observation off the relay's critical path.

Decoding frames, checking their JSON and writing MCAP cost CPU time for every frame, the more
the larger it is (docs/performance.md); done on the relay's event loop, they delay every byte
relayed behind them.  So the relay only hands what it sees (`feed`) to a process of its own
(`recorder_child`), which decodes and records it on the other core:

- ``data()`` is a list append; the batch goes down the pipe every `SEND_INTERVAL` (or sooner
  when it is big, and with every connection event), one write for many chunks.
- Bounded memory and lag, nothing lost: when the recorder is `HIGH_WATER` bytes behind (the
  pipe's own buffer aside), or has not acknowledged what it was sent `MAX_LAG` seconds ago,
  ``hold(True)`` asks the relay to stop reading its sockets until the recorder has caught up
  (down to `LOW_WATER`, and to `MAX_LAG` / 2); TCP flow control then slows the peers down.
  The time bound is what bounds what a SIGKILL can lose: bytes alone would not (the recorder's
  work per byte grows as frames get smaller, and `HIGH_WATER` bytes of the smallest frames take
  it far longer than `MAX_LAG`: docs/performance.md).
- The bytes themselves are not sent down the pipe: the relay reads its sockets into a buffer it
  shares with the recorder (`buffer`, `filled`, `received`; see `feed.Ring`), and the pipe
  carries where they are.  Nothing is copied on the way, by either process; a transport that
  could not write its view at once pins it until it has.  When the buffer is full (or where
  there is none: no memfd, ``PROTO_PROBE_SHARED=0``) the bytes go down the pipe after all.
- The recorder's replies come back on a second pipe: per connection its frame and error
  counts (for the proxy's "closed" lines), the records themselves when the caller has sinks
  of its own (tests), and a failure (a full disk), after which the relay goes on without it.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import json
import mmap
import os
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final

from ..trace.observer import ConnStats, RecordSink
from ..trace.records import Direction
from . import feed
from .feed import Kind

HIGH_WATER: Final = 4 << 20  #: bytes the recorder may be behind (beyond the pipe) before the relay stops reading
LOW_WATER: Final = 3 << 20  #: ... and reads again from here (soon: the recorder goes on meanwhile)
MAX_LAG: Final = 0.25  #: seconds the recorder may be behind before the relay stops reading
PIPE_SIZE: Final = 1 << 20  #: asked of the kernel for the feed pipe (Linux; the default is 64 KiB)
SEND_INTERVAL: Final = 0.01  #: batch the feed this long: one pipe write (one recorder wake-up) per batch
SEND_NOW: Final = 256 << 10  #: ... unless this much is waiting
SHARED_SIZE: Final = 8 << 20  #: the buffer shared with the recorder
READ_MOST: Final = 256 << 10  #: a read into it takes at most this much ...
READ_LEAST: Final = 64 << 10  #: ... and at least this much room (else the bytes go inline)
INLINE_BELOW: Final = 2048  #: a read smaller than this is copied and sent inline: cheaper than a region for it
STARTUP_TIMEOUT: Final = 30.0
#: glibc's allocator, for the recorder process (unless set already): its chunk buffers (1 MiB
#: each, many a second) stay in the heap when freed instead of going back to the kernel, which
#: made every next one fault its pages in again (a share of throughput: docs/performance.md;
#: ignored by other allocators)
MALLOC: Final = {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)}
_F_SETPIPE_SZ: Final = 1031

ClosedCallback = Callable[[ConnStats | None], None]


@dataclass
class RecorderConfig:
    profile: str
    max_payload: int
    path: Path | None = None  #: the recording; None: decode and count only
    stream: IO[bytes] | None = None  #: the recording's file, opened by the caller (so that errors come early)
    metadata: dict[str, str] = field(default_factory=dict)
    flush_interval: float = 0.5
    #: relay the bytes through a buffer shared with the recorder (else down the pipe)
    shared: bool = field(default_factory=lambda: os.environ.get("PROTO_PROBE_SHARED", "1") != "0")


class Recorder:
    """``start()``; ``open()``, ``data()``, ``end()``, ``close()`` as things happen; ``finish()``."""

    def __init__(
        self,
        config: RecorderConfig,
        *,
        sinks: list[RecordSink] | None = None,
        log: Callable[[str], None],
        hold: Callable[[bool], None],
    ) -> None:
        self.config = config
        self.sinks = list(sinks or [])
        self.log = log
        self.hold = hold
        self.failed: str | None = None  #: why recording stopped (the relay goes on without it)
        self.held = False
        self.records = 0  #: records the recorder made (known once finished)
        self._full = False  #: the feed's buffer is over HIGH_WATER
        self._late = False  #: the recorder has not acknowledged what was sent MAX_LAG ago
        self._count = 0  #: messages in the batch
        self._sent = 0  #: messages written to the pipe
        self._unacked: deque[tuple[int, float]] = deque()  #: (messages sent up to a write, when)
        self._closing: dict[int, ClosedCallback] = {}
        self._batch: list[bytes] = []
        self._batch_size = 0
        self._timer: asyncio.TimerHandle | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._feed: asyncio.WriteTransport | None = None
        self._ready = asyncio.Event()
        self._done = asyncio.Event()
        self._replies = feed.ReplyReader()
        self._spare = memoryview(bytearray(READ_MOST))  #: read into when the shared buffer has no room
        self._shared: memoryview | None = None
        self._ring: feed.Ring | None = None
        self._room: tuple[int, int] | None = None  #: room in the shared buffer handed out to read into, not yet taken
        self._room_view: memoryview | None = None
        self._acked = 0
        self._ring_full = False  #: the recorder has not acknowledged HIGH_WATER bytes of the shared buffer
        self._in_ring: deque[tuple[int, int]] = deque()  #: (message, bytes) not yet acknowledged
        self._in_ring_bytes = 0
        #: reads kept in the shared buffer (and their bytes), copied from it (small ones), into the spare
        self.reads = {"shared": 0, "shared_bytes": 0, "small": 0, "spare": 0}

    async def start(self) -> None:
        config = self.config
        stream = config.stream
        args = {
            "profile": config.profile,
            "max_payload": config.max_payload,
            "metadata": config.metadata,
            "flush_interval": config.flush_interval,
            "records": bool(self.sinks),
            "path": None if config.path is None else str(config.path),
            "fd": None if stream is None else stream.fileno(),
        }
        shared_fd = self._share() if config.shared else None
        args["shared"] = None if shared_fd is None else [shared_fd, SHARED_SIZE]
        root = str(Path(__file__).resolve().parents[1])  # the child imports this very copy of the package
        env = {
            **MALLOC,
            **os.environ,
            "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p),
        }
        fds = tuple(fd for fd in (None if stream is None else stream.fileno(), shared_fd) if fd is not None)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "proto_probe.proxy.recorder_process", json.dumps(args)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
                start_new_session=True,
                pass_fds=fds,
            )
        finally:
            if stream is not None:
                stream.close()  # the child has its own copy of the descriptor
            if shared_fd is not None:
                os.close(shared_fd)  # the mapping stays
        assert self._proc.stdin is not None and self._proc.stdout is not None
        with contextlib.suppress(OSError):
            fcntl.fcntl(self._proc.stdin.fileno(), _F_SETPIPE_SZ, PIPE_SIZE)
        loop = asyncio.get_running_loop()
        self._feed, _ = await loop.connect_write_pipe(lambda: _FeedProtocol(self), self._proc.stdin)
        self._feed.set_write_buffer_limits(HIGH_WATER, LOW_WATER)
        await loop.connect_read_pipe(lambda: _ReplyProtocol(self), self._proc.stdout)
        try:  # the recording is started (or has failed) when the relay starts listening
            await asyncio.wait_for(self._ready.wait(), STARTUP_TIMEOUT)
        except TimeoutError:
            self._fail(f"the recorder process did not start within {STARTUP_TIMEOUT:.0f} s")
        self._send()

    def _share(self) -> int | None:
        """Make the shared buffer (a memfd, mapped here; the child maps it too); its descriptor."""
        create = getattr(os, "memfd_create", None)
        if create is None:
            return None
        try:
            fd: int = create("proto-probe-feed", getattr(os, "MFD_CLOEXEC", 1))
            os.ftruncate(fd, SHARED_SIZE)
            self._shared = memoryview(mmap.mmap(fd, SHARED_SIZE))
        except OSError:
            return None
        self._ring = feed.Ring(SHARED_SIZE, least=READ_LEAST, most=READ_MOST)
        return fd

    @property
    def pid(self) -> int | None:
        """The recorder process's id (None before start)."""
        return None if self._proc is None else self._proc.pid

    # -- what the relay observed ------------------------------------------------------------

    def open(self, t: float, conn: int, detail: str) -> None:
        self._put(feed.event(Kind.OPEN, conn, None, t, detail))

    def data(self, t: float, conn: int, direction: Direction, data: bytes) -> None:
        if self.failed is None:
            self._queue(len(data), feed.head(Kind.DATA, conn, direction, t, len(data)), data)

    def _queue(self, size: int, *pieces: bytes) -> None:
        """One message of ``size`` bytes of data into the batch, which goes soon (at once if it is big)."""
        self._batch.extend(pieces)
        self._batch_size += size
        self._count += 1
        if self._batch_size >= SEND_NOW:
            self._send()
        elif self._timer is None:
            self._timer = asyncio.get_running_loop().call_later(SEND_INTERVAL, self._send)

    def buffer(self) -> memoryview:
        """Where the relay's next read goes: room in the shared buffer, or else the spare buffer."""
        if self._room_view is not None:  # (what was read into it last time was small, or not kept)
            return self._room_view
        ring = self._ring
        self._room = room = None if ring is None or self.failed is not None else ring.reserve()
        if room is None:
            return self._spare
        assert self._shared is not None
        offset, length = room
        self._room_view = view = self._shared[offset : offset + length]
        return view

    def filled(self, n: int) -> memoryview | bytes:
        """The ``n`` bytes just read into `buffer`, to relay: a view of the shared buffer, or a copy (the
        spare's, which is read into again, and small reads, which go inline)."""
        view = self._room_view
        if view is None:
            self.reads["spare"] += 1
            return bytes(self._spare[:n])
        if n < INLINE_BELOW:
            self.reads["small"] += 1
            return bytes(view[:n])
        return view[:n]

    def received(
        self, t: float, conn: int, direction: Direction, data: memoryview | bytes, pin: feed.Pin | None
    ) -> None:
        """``data`` (`filled`) is observed; ``pin``: the transport that still holds a view of it."""
        if isinstance(data, bytes) or self._room is None or self._ring is None:
            self.data(t, conn, direction, bytes(data))
            return
        room, self._room, self._room_view = self._room, None, None
        if self.failed is not None:
            return
        n = len(data)
        self.reads["shared"] += 1
        self.reads["shared_bytes"] += n
        message = self._sent + self._count + 1
        self._ring.take(room[0], n, message, pin)
        self._in_ring.append((message, n))
        self._in_ring_bytes += n
        if self._in_ring_bytes >= HIGH_WATER and not self._ring_full:
            self._ring_full = True
            self._hold(True)
        self._queue(n, feed.shared(conn, direction, t, room[0], n))

    def unpinned(self) -> None:
        """A pin was let go: its regions may be free now."""
        self._release()

    def _release(self) -> None:
        """Give back what is acknowledged and not pinned.  Only the recorder's lag holds the relay (a
        pinned region is written out as the peers go on; while it blocks the buffer, reads go to the
        spare), else a transport waiting for its peer would wait for itself."""
        ring = self._ring
        if ring is None:
            return
        ring.release(self._acked)
        in_ring = self._in_ring
        while in_ring and in_ring[0][0] <= self._acked:
            self._in_ring_bytes -= in_ring.popleft()[1]
        if self._ring_full and self._in_ring_bytes <= LOW_WATER:
            self._ring_full = False
            self._hold(self._full or self._late)

    def end(self, t: float, conn: int, direction: Direction) -> None:
        self._put(feed.event(Kind.END, conn, direction, t))

    def close(self, t: float, conn: int, detail: str, refused: bool, then: ClosedCallback) -> None:
        """The connection is over; ``then`` gets its counts once the recorder has seen it all."""
        if self.failed is not None:
            then(None)
            return
        self._closing[conn] = then
        self._put(feed.event(Kind.REFUSED if refused else Kind.CLOSE, conn, None, t, detail))

    def _put(self, message: bytes) -> None:
        """An event goes down the pipe at once, with the data before it: a connection's end is on its
        way to the recorder before the relay passes it on, so a SIGKILL after it loses nothing."""
        if self.failed is None:
            self._batch.append(message)
            self._count += 1
            self._send()

    def _send(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._feed is None:  # not connected yet: the batch waits for start()
            return
        if self._batch and not self._feed.is_closing():
            self._feed.write(b"".join(self._batch))
            self._sent += self._count
            now = time.monotonic()
            self._unacked.append((self._sent, now))
            self._check_lag(now)
        self._batch.clear()
        self._batch_size = 0
        self._count = 0

    # -- the recorder's side ----------------------------------------------------------------

    def _check_lag(self, now: float) -> None:
        unacked = self._unacked
        self._late = bool(unacked) and now - unacked[0][1] > (MAX_LAG / 2 if self._late else MAX_LAG)
        self._hold(self._full or self._late or self._ring_full)

    def _backlog(self, full: bool) -> None:
        self._full = full
        self._hold(self._full or self._late or self._ring_full)

    def _hold(self, on: bool) -> None:
        on = on and self.failed is None
        if on != self.held:
            self.held = on
            self.hold(on)

    def _reply(self, fields: tuple[Any, ...]) -> None:
        what = fields[0]
        if what == "ack":  # the recorder has handled this many messages
            unacked = self._unacked
            while unacked and unacked[0][0] <= fields[1]:
                unacked.popleft()
            self._acked = fields[1]
            self._release()
            self._check_lag(time.monotonic())
        elif what == "closed":
            _, conn, c2s, s2c, errors = fields
            then = self._closing.pop(conn, None)
            if then is not None:
                then(ConnStats({Direction.C2S: c2s, Direction.S2C: s2c}, errors))
        elif what == "records":
            if self.failed is None:
                for record in fields[1]:
                    for sink in self.sinks:
                        try:
                            sink(record)
                        except Exception as exc:
                            self._fail(f"{type(exc).__name__}: {exc}")
                            return
        elif what == "failed":
            self._fail(fields[1])
        elif what == "ready":
            self._ready.set()
        elif what == "done":
            self.records = fields[1]
            self._done.set()

    def _fail(self, why: str) -> None:
        if self.failed is not None:
            return
        self.failed = why
        self.log(f"proto-probe proxy: recording stopped ({why}); relaying goes on")
        self._batch.clear()
        self._ring_full = False
        self._hold(False)
        for then in self._closing.values():
            then(None)
        self._closing.clear()

    def _gone(self) -> None:
        """The recorder's replies ended: it finished, or it died."""
        if not self._done.is_set():
            code = None
            if self._proc is not None:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    code = self._proc.wait(1.0)  # it has closed its end: it is exiting, or about to
            self._fail(f"the recorder process ended unexpectedly (exit status {code})")
            self._ready.set()
            self._done.set()

    async def finish(self, timeout: float = 60.0) -> None:
        """Tell the recorder the relay stopped cleanly, wait until the recording is finished."""
        if self._proc is None:
            return
        if self._feed is not None and not self._feed.is_closing():
            self._batch.append(feed.event(Kind.FINISH, 0, None, 0.0))
            self._send()
            self._feed.close()
        try:
            await asyncio.wait_for(self._done.wait(), timeout)
        except TimeoutError:
            self._fail(f"the recorder did not finish within {timeout:.0f} s")
            self._proc.kill()
        await asyncio.get_running_loop().run_in_executor(None, self._proc.wait)


class _FeedProtocol(asyncio.BaseProtocol):
    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder

    def pause_writing(self) -> None:
        self.recorder._backlog(True)

    def resume_writing(self) -> None:
        self.recorder._backlog(False)

    def connection_lost(self, exc: Exception | None) -> None:
        self.recorder._backlog(False)


class _ReplyProtocol(asyncio.Protocol):
    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder

    def data_received(self, data: bytes) -> None:
        for fields in self.recorder._replies.feed(data):
            self.recorder._reply(fields)

    def eof_received(self) -> bool:
        self.recorder._gone()
        return False

    def connection_lost(self, exc: Exception | None) -> None:
        self.recorder._gone()
