"""The observation feed between the relay and the recorder process: whole messages in any chunking."""

from __future__ import annotations

import itertools

from hypothesis import given
from hypothesis import strategies as st

from proto_probe.feed import FeedReader, Kind, Message, ReplyReader, event, head, reply
from proto_probe.frame import Frame
from proto_probe.trace import ConnEvent, Direction, Record

T = 1765600000.123456
MESSAGES = [
    Message(Kind.OPEN, 1, None, T, b"127.0.0.1:5000 -> 127.0.0.1:6001"),
    Message(Kind.DATA, 1, Direction.C2S, T + 1e-6, b"Nf\x00\x00\x48\x15" + bytes(range(256)) * 3),
    Message(Kind.DATA, 70000, Direction.S2C, T + 2e-6, b""),
    Message(Kind.END, 1, Direction.C2S, T + 3e-6, b""),
    Message(Kind.CLOSE, 1, None, T + 4e-6, b"reset by client: [Errno 104] Connection reset by peer"),
    Message(Kind.REFUSED, 2, None, T + 5e-6, "upstream 127.0.0.1:1 unreachable: é".encode()),
    Message(Kind.FINISH, 0, None, 0.0, b""),
]


def wire(message: Message) -> bytes:
    if message.kind is Kind.DATA:
        return head(message.kind, message.conn, message.dir, message.t, len(message.body)) + message.body
    return event(message.kind, message.conn, message.dir, message.t, message.text)


STREAM = b"".join(wire(m) for m in MESSAGES)


def test_whole_messages_come_out_as_they_went_in() -> None:
    assert FeedReader().feed(STREAM) == MESSAGES
    assert MESSAGES[4].text.startswith("reset by client") and MESSAGES[5].text.endswith("é")


def test_one_byte_at_a_time_gives_the_same_messages() -> None:
    reader = FeedReader()
    out = [m for i in range(len(STREAM)) for m in reader.feed(STREAM[i:i + 1])]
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
    records = [Record(0, T, 1, None, ConnEvent("open", "a -> b")),
               Record(1, T + 1, 1, Direction.C2S, Frame(0x4802, b'{"robot":1}', 0))]
    data = reply("records", records) + reply("closed", 1, 3, 2, 0) + reply("done", 2)
    reader = ReplyReader()
    out = [r for i in range(0, len(data), 7) for r in reader.feed(data[i:i + 7])]
    assert out == [("records", records), ("closed", 1, 3, 2, 0), ("done", 2)]
    frame = out[0][1][1].item
    assert isinstance(frame, Frame) and frame.offset == 0  # offset is not part of equality: checked apart
