"""The recorder process: decodes what the relay observed and writes the MCAP recording.

Run by `recorder.Recorder` as ``python -m proto_probe.proxy.recorder_process CONFIG`` with the
observation feed (`feed`) on stdin, replies on stdout and the recording's file, opened by the
relay, as an inherited descriptor.  It is in a session of its own and ignores SIGINT and
SIGTERM: it ends when its feed ends, so that a Ctrl-C or a service manager's SIGTERM, which
the relay answers by stopping cleanly, never cuts the recording short.

- The feed ends with FINISH (the relay stopped cleanly): the recording is finished (summary,
  indexes) and ``done`` is replied.
- The feed ends without it (the relay was killed): everything received is decoded and
  written, and the file is left without summary, as a crash leaves it, so readers say it
  was cut short.

The chunk in progress is written at least every ``flush_interval`` seconds, also when no
traffic comes, so that a SIGKILL of both processes loses at most that much of the recording
beyond what was still in the pipe.
"""

from __future__ import annotations

import json
import mmap
import os
import select
import signal
import sys
import traceback
from collections.abc import Callable
from typing import Any

from ..errors import debug_requested
from ..native import json_valid
from ..protocol.catalog import load_profile
from ..recording.writer import McapWriter
from ..trace.observer import Observer
from ..trace.records import Direction, Record
from .fastpath import RecordingObserver, native_observer
from .feed import FeedMessage, FeedReader, Kind, reply

C2S, S2C = Direction.C2S, Direction.S2C
DATA, OPEN, END, REFUSED, FINISH = Kind.DATA, Kind.OPEN, Kind.END, Kind.REFUSED, Kind.FINISH

READ_SIZE = 1 << 20
#: bytes handled between acks within one read (a long batch), so that the relay reads on meanwhile
ACK_EVERY = 256 << 10


class _Replies:
    """Replies to the relay; when it is gone (killed), they are dropped and the recording goes on."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.gone = False

    def send(self, *fields: Any) -> None:
        data = memoryview(reply(*fields))
        try:
            while data and not self.gone:
                data = data[os.write(self.fd, data) :]
        except OSError:
            self.gone = True


class RecorderSession:
    """One recording: the observer, the MCAP writer (if recording to a file) and the replies."""

    def __init__(self, config: dict[str, Any], replies: _Replies) -> None:
        self.replies = replies
        profile = load_profile(config["profile"])
        self.writer: McapWriter | None = None
        self.keep = bool(config.get("records"))  #: the relay has record sinks of its own: send it the records
        self.records: list[Record] = []
        if config.get("fd") is not None:
            try:
                stream = os.fdopen(config["fd"], "wb")
                self.writer = McapWriter(
                    config["path"],
                    profile,
                    config["metadata"],
                    stream=stream,
                    flush_interval=config["flush_interval"],
                    raw_chunks=True,
                )
            except OSError as exc:
                self.fail(exc)
        self.observer: Observer = native_observer(
            self.writer, config["max_payload"], other_sinks=self.keep
        ) or Observer(self._sinks(), config["max_payload"], certainly_json=json_valid)

    def _sinks(self) -> list[Callable[[Record], None]]:
        return ([self.writer.add] if self.writer is not None else []) + ([self.records.append] if self.keep else [])

    def fail(self, exc: BaseException) -> None:
        """Recording stopped (a full disk): say so; the relay stops feeding."""
        self.replies.send("failed", f"{type(exc).__name__}: {exc}")
        self.writer = None
        observer = getattr(self, "observer", None)
        if isinstance(observer, RecordingObserver):
            observer.detach()
        elif observer is not None:
            observer.sinks = self._sinks()

    def handle(self, message: FeedMessage) -> None:
        kind, observer = message.kind, self.observer
        if kind == DATA:
            assert message.dir is not None
            if self.writer is not None:  # the bytes as received first, then what they make
                self.writer.add_raw(message.t, message.conn, message.dir, message.body, observer.seq)
            observer.data(message.t, message.conn, message.dir, message.body)
        elif kind == OPEN:
            observer.open(message.t, message.conn, message.text)
        elif kind == END:
            assert message.dir is not None
            observer.end(message.t, message.conn, message.dir)
        else:  # CLOSE, REFUSED
            observer.close(message.t, message.conn, message.text, refused=kind == REFUSED)
            per = observer.per_conn.pop(message.conn, None)
            if per is not None:
                self.replies.send("closed", message.conn, per.frames[C2S], per.frames[S2C], per.errors)

    def due_in(self) -> float | None:
        return None if self.writer is None else self.writer.due_in()

    def after_batch(self) -> None:
        if self.records:
            self.replies.send("records", self.records[:])
            self.records.clear()
        if self.writer is not None:
            try:
                self.writer.flush_if_due()
            except OSError as exc:
                self.fail(exc)

    def end(self, clean: bool) -> None:
        if self.writer is not None:
            try:
                if clean:
                    self.writer.close()
                else:
                    self.writer.abandon()
            except OSError as exc:
                self.fail(exc)


def run(config: dict[str, Any], feed_fd: int, replies: _Replies) -> int:
    session = RecorderSession(config, replies)
    replies.send("ready")  # the recording has its header on disk: the relay may start listening
    reader = FeedReader(_shared(config.get("shared")))
    clean = False
    handled = 0
    try:
        while not clean:
            # sleep until data comes or the chunk in progress is due to be written, not longer
            ready, _, _ = select.select([feed_fd], [], [], session.due_in())
            if ready:
                data = os.read(feed_fd, READ_SIZE)
                if not data:
                    break
                since = 0
                for message in reader.feed(data):
                    if message.kind == FINISH:
                        clean = True
                        break
                    try:
                        session.handle(message)
                    except OSError as exc:  # the recording's disk is full or gone: the relay goes on
                        session.fail(exc)
                    handled += 1
                    since += len(message.body)
                    if since >= ACK_EVERY:
                        replies.send("ack", handled)
                        since = 0
                replies.send("ack", handled)  # how far behind the relay the recording is
            session.after_batch()
    except Exception as exc:  # a defect of ours: one line, not a traceback, and what was recorded is kept
        if debug_requested(os.environ):  # as the CLI: PROTO_PROBE_DEBUG=1 shows it (on stderr)
            traceback.print_exc()
        replies.send("failed", f"recorder error: {type(exc).__name__}: {exc}")
    session.end(clean)
    session.after_batch()
    replies.send("done", session.observer.stats.records)
    return 0


def _shared(spec: list[int] | None) -> memoryview | None:
    """The buffer the relay reads into (`feed.Ring`), mapped read-only; its views are valid until acked."""
    if spec is None:
        return None
    fd, size = spec
    try:
        return memoryview(mmap.mmap(fd, size, prot=mmap.PROT_READ))
    finally:
        os.close(fd)


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    config = json.loads(sys.argv[1])
    # replies get stdout's pipe to themselves: anything printed by accident goes to stderr
    replies = _Replies(os.dup(1))
    os.dup2(2, 1)
    return run(config, 0, replies)


if __name__ == "__main__":
    sys.exit(main())
