"""The observation feed between the relay and the recorder process: whole messages in any chunking."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from proto_probe.proxy.feed import FeedMessage, FeedReader, Kind, Pin, ReplyReader, Ring, event, head, reply, shared
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import Frame

T = 1765600000.123456
MESSAGES = [
    FeedMessage(Kind.OPEN, 1, None, T, b"127.0.0.1:5000 -> 127.0.0.1:6001"),
    FeedMessage(Kind.DATA, 1, Direction.C2S, T + 1e-6, b"Nf\x00\x00\x48\x15" + bytes(range(256)) * 3),
    FeedMessage(Kind.DATA, 70000, Direction.S2C, T + 2e-6, b""),
    FeedMessage(Kind.END, 1, Direction.C2S, T + 3e-6, b""),
    FeedMessage(Kind.CLOSE, 1, None, T + 4e-6, b"reset by client: [Errno 104] Connection reset by peer"),
    FeedMessage(Kind.REFUSED, 2, None, T + 5e-6, "upstream 127.0.0.1:1 unreachable: é".encode()),
    FeedMessage(Kind.FINISH, 0, None, 0.0, b""),
]


def wire(message: FeedMessage) -> bytes:
    if message.kind is Kind.DATA:
        return head(message.kind, message.conn, message.dir, message.t, len(message.body)) + message.body
    return event(Kind(message.kind), message.conn, message.dir, message.t, message.text)


STREAM = b"".join(wire(m) for m in MESSAGES)


def test_whole_messages_come_out_as_they_went_in() -> None:
    assert FeedReader().feed(STREAM) == MESSAGES
    assert MESSAGES[4].text.startswith("reset by client") and MESSAGES[5].text.endswith("é")


def test_one_byte_at_a_time_gives_the_same_messages() -> None:
    reader = FeedReader()
    out = [m for i in range(len(STREAM)) for m in reader.feed(STREAM[i : i + 1])]
    assert out == MESSAGES and reader.pending == 0


@given(st.lists(st.integers(0, len(STREAM)), max_size=12))
def test_any_chunking_gives_the_same_messages(cuts: list[int]) -> None:
    reader = FeedReader()
    bounds = [0, *sorted(cuts), len(STREAM)]
    out = [m for a, b in itertools.pairwise(bounds) for m in reader.feed(STREAM[a:b])]
    assert out == MESSAGES


def test_a_message_not_yet_whole_waits() -> None:
    reader = FeedReader()
    assert reader.feed(STREAM[:-1]) == MESSAGES[:-1]
    assert reader.pending == len(wire(MESSAGES[-1])) - 1
    assert reader.feed(STREAM[-1:]) == MESSAGES[-1:]


def test_replies_carry_records_exactly() -> None:
    records = [
        Record(0, T, 1, None, ConnEvent("open", "a -> b")),
        Record(1, T + 1, 1, Direction.C2S, Frame(0x4802, b'{"robot":1}', 0)),
    ]
    data = reply("records", records) + reply("closed", 1, 3, 2, 0) + reply("done", 2)
    reader = ReplyReader()
    out = [r for i in range(0, len(data), 7) for r in reader.feed(data[i : i + 7])]
    assert out == [("records", records), ("closed", 1, 3, 2, 0), ("done", 2)]
    frame = out[0][1][1].item
    assert isinstance(frame, Frame) and frame.offset == 0  # offset is not part of equality: checked apart


def test_shared_messages_come_out_as_data_with_a_view_of_the_shared_buffer() -> None:
    buffer = bytearray(64)
    buffer[10:20] = b"0123456789"
    stream = shared(3, Direction.S2C, T, 10, 10) + wire(MESSAGES[1]) + shared(3, Direction.C2S, T, 0, 0)
    out = FeedReader(memoryview(buffer)).feed(stream)
    assert out[0] == FeedMessage(Kind.DATA, 3, Direction.S2C, T, memoryview(buffer)[10:20])
    assert bytes(out[0].body) == b"0123456789" and out[1] == MESSAGES[1] and bytes(out[2].body) == b""
    buffer[10] = ord("x")  # a view, not a copy
    assert bytes(out[0].body)[:1] == b"x"
    reader = FeedReader(memoryview(buffer))  # cut anywhere: the same
    cut = [m for i in range(len(stream)) for m in reader.feed(stream[i : i + 1])]
    assert [bytes(m.body) for m in cut] == [b"x123456789", MESSAGES[1].body, b""] and cut[1] == MESSAGES[1]


@pytest.mark.parametrize("spec", [None, (60, 10), (2**32 - 1, 2)])
def test_a_shared_message_outside_the_buffer_is_an_error_not_a_wrong_view(spec: tuple[int, int] | None) -> None:
    reader = FeedReader(None if spec is None else memoryview(bytearray(64)))
    offset, length = spec or (0, 1)
    with pytest.raises(ValueError, match="not in the shared buffer"):
        reader.feed(shared(1, Direction.C2S, T, offset, length))


def test_the_ring_hands_out_room_in_order_and_wraps() -> None:
    ring = Ring(100, least=20, most=40)
    assert ring.reserve() == (0, 40)
    ring.take(0, 30, 1, None)
    assert ring.reserve() == (30, 40)
    ring.take(30, 40, 2, None)
    assert ring.reserve() == (70, 30) and ring.used == 70
    ring.take(70, 15, 3, None)  # 15 left at the end: too little, and the front is still in use
    assert ring.reserve() is None
    ring.release(1)  # [0, 30) is free again: the next read wraps to the front
    assert ring.reserve() == (0, 30) and ring.used == 55
    ring.take(0, 25, 4, None)
    assert ring.used == 100 - 30 + 25 and ring.reserve() is None  # wrapped: free is [25, 30), too little
    ring.release(3)
    assert ring.used == 25 and ring.reserve() == (25, 40)
    ring.release(4)
    assert ring.used == 0 and ring.reserve() == (0, 40)  # empty: from the start again


def test_a_pinned_region_is_kept_until_its_pin_is_let_go_and_keeps_the_later_ones() -> None:
    ring = Ring(100, least=10, most=50)
    pin = Pin()
    ring.take(0, 50, 1, pin)
    ring.take(50, 50, 2, None)
    ring.release(2)  # both acknowledged, the first still held by a transport: nothing is given back
    assert ring.used == 100 and ring.reserve() is None
    pin.held = False
    ring.release(2)
    assert ring.used == 0


@given(st.lists(st.tuples(st.integers(1, 60), st.booleans(), st.integers(0, 3)), max_size=120))
def test_live_regions_never_overlap_and_all_come_back(steps: list[tuple[int, bool, int]]) -> None:
    """Reads of random sizes, acks that lag, pins let go late: a region handed out never overlaps one
    still in use (the invariant that keeps a byte from being overwritten before it is recorded)."""
    size = 200
    ring = Ring(size, least=16, most=64)
    live: dict[int, tuple[int, int, Pin | None]] = {}
    pins: list[Pin] = []
    message = acked = 0
    for n, pinned, lag in steps:
        got = ring.reserve()
        if got is not None:
            offset, room = got
            assert offset >= 0 and offset + room <= size and 16 <= room <= 64
            for start, end, _ in live.values():
                assert offset + room <= start or end <= offset, "room handed out overlaps a live region"
            message += 1
            pin = Pin() if pinned else None
            if pin is not None:
                pins.append(pin)
            take = min(n, room)
            ring.take(offset, take, message, pin)
            live[message] = (offset, offset + take, pin)
        acked = max(acked, message - lag)
        if len(pins) > 2:
            pins.pop(0).held = False
        ring.release(acked)
        kept = {m for m, (_, _, pin) in live.items() if m > acked or (pin is not None and pin.held)}
        first_kept = min(kept, default=message + 1)
        live = {m: r for m, r in live.items() if m >= first_kept}  # given back in order, oldest first
    for pin in pins:
        pin.held = False
    ring.release(message)
    assert ring.used == 0
