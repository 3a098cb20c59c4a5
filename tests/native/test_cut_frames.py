"""``cut_frames``, the native cutter of whole valid frames, in `wire.streams.StreamDecoder`: for any
stream in any chunking the decoder gives the same items (frames, payload errors, decode errors,
their offsets) with the cutter and without it."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto_probe.native import NATIVE
from proto_probe.wire.frame import Decoded, encode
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


def _items(stream: bytes, cuts: list[int], native: bool, base: int) -> list[object]:
    assert NATIVE is not None
    decoder = StreamDecoder(
        MAX_PAYLOAD, base, certainly_json=NATIVE.json_valid, cut_frames=NATIVE.cut_frames if native else None
    )
    out: list[Decoded] = []
    last = 0
    for cut in [*sorted(cuts), len(stream)]:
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
    assert _items(stream, cuts, True, base) == _items(stream, cuts, False, base)


def test_the_cutter_takes_whole_valid_frames_and_stops_at_the_first_other_byte() -> None:
    assert NATIVE is not None
    a, b = encode(0x4807, b'{"robot":1}'), encode(0x4808, b"[1,")
    end, frames = NATIVE.cut_frames(a + b + b"xx" + a, MAX_PAYLOAD)
    assert end == len(a + b)
    assert frames == [(0, 0x4807, b'{"robot":1}', True), (len(a), 0x4808, b"[1,", False)]
    assert NATIVE.cut_frames(a[:-1], MAX_PAYLOAD) == (0, [])
    assert NATIVE.cut_frames(encode(1, b"x" * 30), 29) == (0, [])
