"""``cut_frames``, the native cutter of whole valid frames, in `wire.streams.StreamDecoder`: for any
stream in any chunking the decoder gives the same items (frames, payload errors, decode errors,
their offsets) with the cutter and without it, and with the cutter making the frames (and records)
itself (``fill`` handed in too: `StreamDecoder.feed`, `StreamDecoder.feed_into`)."""

from __future__ import annotations

import sys
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto_probe.native import NATIVE
from proto_probe.trace.records import Direction, Record
from proto_probe.wire.frame import Frame, encode
from proto_probe.wire.streams import StreamDecoder

pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")

MAX_PAYLOAD = 2000

_payloads = st.sampled_from(
    [b"", b'{"robot":1,"conveyorID":1}', b"[1,2", b"\xff\xfe", b'{"a":' * 300 + b"1" + b"}" * 300, b'"\\ud800"']
) | st.binary(max_size=40)


@st.composite
def pieces(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["frame", "frame", "frame", "garbage", "crc", "long", "cut"]))
    frame = encode(draw(st.integers(0, 0xFFFF)), draw(_payloads))
    if kind == "garbage":
        return draw(st.binary(min_size=1, max_size=12))
    if kind == "crc":
        return frame[:-1] + bytes([frame[-1] ^ 0x01])
    if kind == "long":
        return b"Nf" + (MAX_PAYLOAD + 1).to_bytes(2, "big") + frame[4:]
    if kind == "cut":
        return frame[: draw(st.integers(1, len(frame) - 1))]
    return frame


def _items(stream: bytes, cuts: list[int], native: str, base: int) -> list[object]:
    """The decoder's items for ``stream`` fed in pieces; ``native``: "" (the Python decoder alone),
    "cut" (the cutter's tuples), "made" (the cutter making the frames), "records" (`feed_into`
    wrapping them in records, unwrapped here)."""
    assert NATIVE is not None
    decoder = StreamDecoder(
        MAX_PAYLOAD,
        base,
        certainly_json=NATIVE.json_valid,
        cut_frames=NATIVE.cut_frames if native else None,
        fill=NATIVE.fill if native in ("made", "records") else None,
    )
    out: list[Any] = []
    last = 0
    for n, cut in enumerate([*sorted(cuts), len(stream)]):
        if native == "records":
            made: list[Record] = []
            rest = decoder.feed_into(stream[last:cut], made, (Record, 100 * n, 0.5, 3, Direction.S2C))
            assert [r.seq for r in made] == list(range(100 * n, 100 * n + len(made)))
            assert all(type(r.item) is Frame and r.t == 0.5 and r.conn == 3 and r.dir is Direction.S2C for r in made)
            out += [r.item for r in made] + rest
        else:
            out += decoder.feed(stream[last:cut])
        last = cut
    out += decoder.close()
    return [(type(i).__name__, i.offset, getattr(i, "command", None), getattr(i, "raw", None)) for i in out]


@settings(max_examples=400, deadline=None)
@given(
    parts=st.lists(pieces(), max_size=12),
    cuts=st.lists(st.integers(0, 3000), max_size=4),
    base=st.sampled_from([0, 17]),
)
def test_the_decoder_gives_the_same_items_with_the_cutter_and_without(
    parts: list[bytes], cuts: list[int], base: int
) -> None:
    stream = b"".join(parts)
    cuts = [c for c in cuts if c <= len(stream)]
    plain = _items(stream, cuts, "", base)
    assert _items(stream, cuts, "cut", base) == plain
    assert _items(stream, cuts, "made", base) == plain
    assert _items(stream, cuts, "records", base) == plain


def test_the_cutter_takes_whole_valid_frames_and_stops_at_the_first_other_byte() -> None:
    assert NATIVE is not None
    a, b = encode(0x4807, b'{"robot":1}'), encode(0x4808, b"[1,")
    end, frames = NATIVE.cut_frames(a + b + b"xx" + a, MAX_PAYLOAD)
    assert end == len(a + b)
    assert frames == [(0, 0x4807, b'{"robot":1}', True), (len(a), 0x4808, b"[1,", False)]
    assert NATIVE.cut_frames(a[:-1], MAX_PAYLOAD) == (0, [])
    assert NATIVE.cut_frames(encode(1, b"x" * 30), 29) == (0, [])


def test_the_cutter_makes_frames_up_to_the_first_not_certainly_json() -> None:
    assert NATIVE is not None
    a, b = encode(0x4807, b'{"robot":1}'), encode(0x4808, b"[1,")
    out: list[Any] = ["before"]
    assert NATIVE.cut_frames(a + a + b + a, MAX_PAYLOAD, Frame, 10, out, None) == (2 * len(a), 2)
    assert out == ["before", Frame(0x4807, b'{"robot":1}', 10), Frame(0x4807, b'{"robot":1}', 10 + len(a))]
    assert [f.offset for f in out[1:]] == [10, 10 + len(a)]
    records: list[Any] = []
    assert NATIVE.cut_frames(a + b"x", MAX_PAYLOAD, Frame, 0, records, (Record, 5, 1.25, 2, Direction.C2S)) == (
        len(a),
        1,
    )
    assert records == [Record(5, 1.25, 2, Direction.C2S, Frame(0x4807, b'{"robot":1}', 0))]
    assert NATIVE.cut_frames(b + a, MAX_PAYLOAD, Frame, 0, records, None) == (0, 0)
    assert len(records) == 1


def test_what_the_cutter_makes_is_referenced_once_and_released() -> None:
    assert NATIVE is not None
    t, direction = 1234.5, Direction.C2S
    before = sys.getrefcount(t), sys.getrefcount(direction)
    out: list[Any] = []
    NATIVE.cut_frames(encode(0x4807, b"{}") * 3, MAX_PAYLOAD, Frame, 0, out, (Record, 0, t, 7, direction))
    assert (sys.getrefcount(t), sys.getrefcount(direction)) == (before[0] + 3, before[1] + 3)
    made = out[0].item
    built = Frame(made.command, bytes(bytearray(made.payload)), made.offset)  # held the same ways: the same counts
    made_payload, built_payload = made.payload, built.payload
    assert sys.getrefcount(made) == sys.getrefcount(built) + 1  # (its record holds it too)
    assert sys.getrefcount(made_payload) == sys.getrefcount(built_payload)
    out.clear()
    assert (sys.getrefcount(t), sys.getrefcount(direction)) == before


@pytest.mark.parametrize(
    ("args", "says"),
    [
        ((Frame, 0, [], ("not a record",)), "record must be"),
        ((Frame, 0, (), None), "out a list"),
        ((Record, 0, [], None), "does not have 3 slots"),
        ((Frame, 0, [], (Frame, 0, 0.0, 1, None)), "does not have 5 slots"),
        ((dict, 0, [], None), "dict"),
        ((Frame,), "without base and out"),
    ],
)
def test_the_cutter_refuses_what_it_cannot_make(args: tuple[Any, ...], says: str) -> None:
    assert NATIVE is not None
    with pytest.raises(TypeError, match=says):
        NATIVE.cut_frames(encode(0x4807, b"{}"), MAX_PAYLOAD, *args)
