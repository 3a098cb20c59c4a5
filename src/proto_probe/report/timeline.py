"""One session's records as the HTML report's timeline data: rows, request/reply pairs, reply latency.

Pure: records in (with their own timestamps), plain data out.  The rows are columns of small
integers (compact JSON for 100,000-frame sessions; the page's script renders a window of them):

    seq   the record's seq (what a finding's evidence names)
    t     tenths of a millisecond since the session's first record
    conn  connection number
    dir   0 client -> controller, 1 controller -> client, 2 neither (an event of the whole connection)
    cmd   index into the page's command words, -1 for none
    kind  `KIND` below
    peer  row index of the request's reply / the reply's request, -1 when unpaired
    flag  1 evidence of an error finding, 2 of a warning (the exchange of a flagged frame is flagged too)
    pl    index into the page's payload texts, -1 for no payload, -2 for one not embedded (budget)

and, for a certify session, ``phases``: row -> the name of the phase whose first record it is.

Pairing is the rule engine's (`trace.pairing.Session`, fed as the engine feeds it), so the joined
pairs and latencies are those the rules judged.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from ..protocol.catalog import Profile, hexword
from ..trace.messages import MessageReader
from ..trace.pairing import Answered, Corrupted, Late, PairEvent, Session, WrongReply
from ..trace.records import ConnEvent, Direction, Record
from ..wire.frame import DecodeError, Frame, PayloadError, header_command

#: row kinds: a frame, a frame whose payload breaks its schema or is not JSON, a decode error,
#: a connection event, a gap (bytes lost from the capture)
KIND: Final = {"frame": 0, "bad": 1, "error": 2, "event": 3, "gap": 4}
DIR: Final = {Direction.C2S: 0, Direction.S2C: 1, None: 2}
#: payload text embedded for the timeline's frame view at most (evidence frames are shown in full anyway)
PAYLOAD_BUDGET: Final = 8_000_000
TICKS_PER_SECOND: Final = 10_000


@dataclass
class Tables:
    """What several sessions' rows share: command words and payload texts, each stored once."""

    commands: list[str] = field(default_factory=list)
    payloads: list[str] = field(default_factory=list)
    budget: int = PAYLOAD_BUDGET
    _command_index: dict[int, int] = field(default_factory=dict)
    _payload_index: dict[bytes, int] = field(default_factory=dict)

    def command(self, word: int | None) -> int:
        if word is None:
            return -1
        i = self._command_index.get(word)
        if i is None:
            i = self._command_index[word] = len(self.commands)
            self.commands.append(hexword(word))
        return i

    def payload(self, data: bytes) -> int:
        if not data:
            return -1
        i = self._payload_index.get(data)
        if i is None:
            if self.budget < len(data):
                return -2
            self.budget -= len(data)
            i = self._payload_index[data] = len(self.payloads)
            self.payloads.append(data.decode("utf-8", "replace"))
        return i


@dataclass
class Latency:
    """The reply delays of one request command word."""

    command: str
    delays: list[float] = field(default_factory=list)  #: seconds, of the replies in time
    late: int = 0  #: replies after the timeout (not in ``delays``)

    def stats(self) -> dict[str, float]:
        d = sorted(self.delays)
        if not d:
            return {}
        return {"median": quantile(d, 0.5), "p95": quantile(d, 0.95), "max": d[-1], "min": d[0]}


def quantile(ordered: Sequence[float], q: float) -> float:
    """The nearest-rank quantile of sorted values (a delay that really occurred)."""
    rank = max(1, -(-len(ordered) * q // 1))
    return ordered[int(min(rank, len(ordered))) - 1]


@dataclass
class SessionRows:
    """One session's timeline: the columns of the module docstring, plus texts and latencies."""

    name: str
    t0: float
    columns: dict[str, list[int]]
    notes: dict[int, str]  #: row -> the text of an event or decode error
    latency: dict[str, Latency]
    index: dict[int, int]  #: seq -> row
    duration: float
    phases: dict[int, str] = field(default_factory=dict)  #: row -> the phase that starts there

    def to_json(self) -> dict[str, Any]:
        out = {"name": self.name, "t0": self.t0, **self.columns, "notes": {str(k): v for k, v in self.notes.items()}}
        if self.phases:
            out["phases"] = {str(k): v for k, v in self.phases.items()}
        return out


def _note(item: DecodeError | ConnEvent) -> str:
    if isinstance(item, ConnEvent):
        text = item.kind.replace("_", " ")
        if item.kind == "gap":
            text = f"gap: {item.missing} bytes lost" if item.missing else "capture starts mid-stream"
        return f"{text}: {item.detail}" if item.detail else text
    return f"{item.title}: {item.message}"


def session_rows(
    name: str,
    records: Iterable[Record],
    profile: Profile,
    tables: Tables,
    *,
    reply_timeout: float | None = None,
    flags: dict[int, int] | None = None,
    phases: Mapping[int, str] | None = None,
) -> SessionRows:
    """The timeline rows of one session; ``flags``: seq -> flag bits of the findings' evidence;
    ``phases``: seq of a phase's first record -> its name (marked at the first row from that seq on)."""
    timeout = profile.reply_timeout if reply_timeout is None else reply_timeout
    reader = MessageReader(profile)
    pairing = Session(timeout)
    cols: dict[str, list[int]] = {k: [] for k in ("seq", "t", "conn", "dir", "cmd", "kind", "peer", "flag", "pl")}
    seq_col, t_col, conn_col, dir_col = cols["seq"], cols["t"], cols["conn"], cols["dir"]
    cmd_col, kind_col, pl_col = cols["cmd"], cols["kind"], cols["pl"]
    notes: dict[int, str] = {}
    index: dict[int, int] = {}
    latency: dict[int, Latency] = {}
    pairs: list[tuple[int, int]] = []
    t0: float | None = None
    now = float("-inf")
    last = 0.0

    def paired(events: Iterable[PairEvent]) -> None:
        for ev in events:
            if isinstance(ev, Answered | Late):
                lat = latency.get(ev.request.command)
                if lat is None:
                    lat = latency[ev.request.command] = Latency(ev.request.hex)
                if isinstance(ev, Answered):
                    lat.delays.append(ev.delay)
                else:
                    lat.late += 1
            if isinstance(ev, Answered | Late | WrongReply):
                pairs.append((ev.request.seq, ev.reply.seq))
            elif isinstance(ev, Corrupted):
                pairs.append((ev.request.seq, ev.record.seq))

    for record in records:
        if t0 is None:
            t0 = record.t
        last = max(last, record.t)
        row = len(seq_col)
        index[record.seq] = row
        seq_col.append(record.seq)
        t_col.append(round((record.t - t0) * TICKS_PER_SECOND))
        conn_col.append(record.conn)
        dir_col.append(DIR[record.dir])
        if record.t > now:
            now = record.t
            expired = pairing.advance(now)
            if expired:
                paired(expired)
        item = record.item
        if isinstance(item, Frame | PayloadError):
            msg = reader.read(record, item)
            cmd_col.append(tables.command(msg.command))
            kind_col.append(KIND["bad"] if msg.error is not None or msg.issues else KIND["frame"])
            pl_col.append(tables.payload(item.payload) if isinstance(item, Frame) else -1)
            if isinstance(item, PayloadError):
                notes[row] = _note(item)
            spec = msg.spec
            if record.dir == Direction.C2S:
                if spec is not None and spec.kind == "request":
                    expects = spec.replies_for(msg.payload)
                    if expects:
                        pairing.sent(msg, expects)
            else:
                answers = pairing.received(msg)
                if answers:
                    paired(answers)
        elif isinstance(item, DecodeError):
            command = header_command(item)
            cmd_col.append(tables.command(command))
            kind_col.append(KIND["error"])
            pl_col.append(-1)
            notes[row] = _note(item)
            if record.dir == Direction.S2C and item.kind == "crc" and command is not None:
                broken = pairing.corrupted(record, item, command)
                if broken is not None:
                    paired([broken])
        else:
            cmd_col.append(-1)
            kind_col.append(KIND["gap"] if item.kind == "gap" else KIND["event"])
            pl_col.append(-1)
            notes[row] = _note(item)
            paired(pairing.connection(record, item))
    paired(pairing.finish())
    peer = [-1] * len(seq_col)
    for a, b in pairs:
        ra, rb = index.get(a), index.get(b)
        if ra is not None and rb is not None:
            peer[ra], peer[rb] = rb, ra
    cols["peer"] = peer
    flag = [0] * len(seq_col)
    for seq, bits in (flags or {}).items():
        r = index.get(seq)
        if r is not None:
            flag[r] |= bits
            if peer[r] >= 0:
                flag[peer[r]] |= bits
    cols["flag"] = flag
    starts: dict[int, str] = {}
    for first, phase in sorted((phases or {}).items()):
        at = next((r for r, seq in enumerate(seq_col) if seq >= first), None)
        if at is not None:
            starts[at] = f"{starts[at]}, {phase}" if at in starts else phase
    start = 0.0 if t0 is None else t0
    by_word = {lat.command: lat for lat in latency.values()}
    duration = last - start if t0 is not None else 0.0
    return SessionRows(name, start, cols, notes, by_word, index, duration, starts)
