"""The frame codec: wire-format.md's vectors both ways, and properties of the streaming decoder."""

from __future__ import annotations

import zlib
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from proto_probe.wire.frame import (
    MAX_PAYLOAD,
    CrcMismatch,
    DecodeError,
    Frame,
    FrameDecoder,
    GarbageSkipped,
    LengthExceeded,
    PayloadNotJson,
    PayloadNotUtf8,
    Truncated,
    encode,
    parse_payload,
)

# (command, payload, frame) exactly as wire-format.md lists them
VECTORS = [
    (
        0x2001,
        b'{"robot":1,"status":0}\n',
        "4e 66 00 17 20 01 7b 22 72 6f 62 6f 74 22 3a 31 2c 22 73 74 61 74 75 73 22 3a 30 7d 0a 6b 92 6d ff",
    ),
    (
        0x2001,
        b'{"robot":1,"status":0}',
        "4e 66 00 16 20 01 7b 22 72 6f 62 6f 74 22 3a 31 2c 22 73 74 61 74 75 73 22 3a 30 7d 53 dd eb 72",
    ),
    (
        0x4802,
        b'{"robot":1,"conveyorID":1}',
        "4e 66 00 1a 48 02 7b 22 72 6f 62 6f 74 22 3a 31 2c 22 63 6f 6e 76 65 79 6f 72 49 44 22 3a 31 7d bc 32 da 21",
    ),
    (
        0x7266,
        b'{"time":1765600000000}',
        "4e 66 00 16 72 66 7b 22 74 69 6d 65 22 3a 31 37 36 35 36 30 30 30 30 30 30 30 30 7d 84 13 9f f0",
    ),
    (0x4815, b"", "4e 66 00 00 48 15 74 39 fe fa"),
    (0x3C02, b'{"result":true}', "4e 66 00 0f 3c 02 7b 22 72 65 73 75 6c 74 22 3a 74 72 75 65 7d 28 88 14 08"),
]
IDS = [f"{c:#06x}-{len(p)}" for c, p, _ in VECTORS]


def decode_all(data: bytes, chunk: int | None = None, **kw: Any) -> list[Frame | DecodeError]:
    decoder = FrameDecoder(**kw)
    if chunk is None:
        return decoder.feed(data) + decoder.close()
    out: list[Frame | DecodeError] = []
    for i in range(0, len(data), chunk):
        out += decoder.feed(data[i : i + chunk])
    return out + decoder.close()


def assert_tiles(events: list[Frame | DecodeError], data: bytes) -> None:
    """Every input byte is in exactly one frame or error, in order."""
    pos = 0
    for ev in events:
        assert ev.offset == pos, (ev, pos)
        assert ev.size > 0
        chunk = data[pos : pos + ev.size]
        assert chunk == ev.raw
        pos += ev.size
    assert pos == len(data)


@pytest.mark.parametrize(("command", "payload", "hexframe"), VECTORS, ids=IDS)
def test_vector_encodes(command: int, payload: bytes, hexframe: str) -> None:
    assert encode(command, payload) == bytes.fromhex(hexframe)
    assert Frame(command, payload).raw == bytes.fromhex(hexframe)


@pytest.mark.parametrize(("command", "payload", "hexframe"), VECTORS, ids=IDS)
@pytest.mark.parametrize("mode", ["whole", "byte-by-byte", "trailing"])
def test_vector_decodes(command: int, payload: bytes, hexframe: str, mode: str) -> None:
    data = bytes.fromhex(hexframe)
    decoder = FrameDecoder()
    if mode == "whole":
        events = decoder.feed(data)
    elif mode == "byte-by-byte":
        events = []
        for i in range(len(data)):
            events += decoder.feed(data[i : i + 1])
            if i < len(data) - 1:
                assert events == [], "no event before the frame is complete"
    else:
        # trailing bytes: the frame comes out at once, the start of the next one waits
        events = decoder.feed(data + b"Nf\x00")
        assert decoder.pending == 3
    assert events == [Frame(command, payload)]
    assert events[0].offset == 0
    tail = decoder.close()
    if mode == "trailing":
        assert [type(e) for e in tail] == [Truncated]
        assert tail[0].offset == len(data) and tail[0].raw == b"Nf\x00"
    else:
        assert tail == []


def test_vector_stream_of_all() -> None:
    data = b"".join(bytes.fromhex(h) for _, _, h in VECTORS)
    expected = [Frame(c, p) for c, p, _ in VECTORS]
    for chunk in (None, 1, 2, 3, 7, 64):
        events = decode_all(data, chunk)
        assert events == expected
        assert_tiles(events, data)


def test_garbage_before_frame_is_reported_not_lost() -> None:
    frame = encode(0x4802, b'{"robot":1,"conveyorID":1}')
    events = decode_all(b"\x00\x01junk" + frame)
    assert [type(e) for e in events] == [GarbageSkipped, Frame]
    assert events[0].raw == b"\x00\x01junk" and events[0].offset == 0
    assert events[1].offset == 6


def test_stray_sync_byte_does_not_stall() -> None:
    """A lone 0x4E (the vendor clients' stall) is garbage; the next frame still decodes."""
    frame = encode(0x4807, b'{"robot":1,"conveyorID":1}')
    decoder = FrameDecoder()
    events = decoder.feed(b"N" + frame)
    assert [type(e) for e in events] == [GarbageSkipped, Frame]
    assert events[0].raw == b"N"


def test_crc_mismatch_reports_expected_and_actual_and_resyncs() -> None:
    good = encode(0x4802, b'{"robot":1,"conveyorID":1}')
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    events = decode_all(bytes(bad) + good)
    assert [type(e) for e in events] == [CrcMismatch, Frame]
    err = events[0]
    assert isinstance(err, CrcMismatch)
    assert err.offset == 0 and err.raw == bytes(bad)
    assert err.expected == f"{zlib.crc32(good[2:-4]):#010x}"
    assert err.actual == f"{int.from_bytes(bad[-4:], 'big'):#010x}"
    assert err.message.startswith("CRC mismatch: expected 0x")


def test_length_over_limit_does_not_wait_for_the_declared_length() -> None:
    """The bad header is reported as soon as the next sync shows where its span ends."""
    frame = encode(0x4802, b"x" * 100)
    nxt = encode(0x4807, b"{}")
    decoder = FrameDecoder(max_payload=50)
    events = decoder.feed(frame + nxt[:2])
    assert [type(e) for e in events] == [LengthExceeded]
    err = events[0]
    assert isinstance(err, LengthExceeded)
    assert err.actual == "100" and err.expected == "length <= 50"
    events += decoder.feed(nxt[2:]) + decoder.close()
    assert events[1:] == [Frame(0x4807, b"{}")]
    assert_tiles(events, frame + nxt)


def test_length_limit_is_a_setting() -> None:
    frame = encode(0x4802, b"x" * 2001)
    assert isinstance(decode_all(frame, max_payload=2000)[0], LengthExceeded)
    assert decode_all(frame) == [Frame(0x4802, b"x" * 2001)]
    with pytest.raises(ValueError, match="max_payload"):
        FrameDecoder(max_payload=MAX_PAYLOAD + 1)


def test_truncated_at_end_of_stream() -> None:
    frame = encode(0x4802, b'{"robot":1,"conveyorID":1}')
    events = decode_all(frame[:-3])
    assert [type(e) for e in events] == [Truncated]
    assert events[0].raw == frame[:-3]


def test_truncated_frame_followed_by_a_frame_inside_its_declared_length() -> None:
    """A frame cut short by a lost segment: the next sync inside its span is decoded."""
    first = encode(0x4808, b'{"conveyor":{"encoderValue":1.0,"speed":0.0},"conveyorID":1,"robot":1}')
    second = encode(0x4802, b'{"robot":1,"conveyorID":1}')
    data = first[:20] + second
    events = decode_all(data)
    assert [type(e) for e in events] == [Truncated, Frame]
    assert events[1] == Frame(0x4802, b'{"robot":1,"conveyorID":1}')
    assert_tiles(events, data)


def test_long_garbage_is_split_at_the_span_limit() -> None:
    data = b"x" * 25
    for chunk in (None, 1, 4):
        events = decode_all(data, chunk, max_run=10)
        assert [len(e.raw) for e in events] == [10, 10, 5]
        assert_tiles(events, data)


def test_payload_checks() -> None:
    utf8 = encode(0x4802, b'{"a":"\xff"}')
    notjson = encode(0x4802, b'{"robot":1,')
    nan = encode(0x4802, b'{"robot":NaN}')
    empty = encode(0x4815, b"")
    events = decode_all(utf8 + notjson + nan + empty, check_payload=True)
    assert [type(e) for e in events] == [PayloadNotUtf8, PayloadNotJson, PayloadNotJson, Frame]
    assert isinstance(events[0], PayloadNotUtf8)
    assert events[0].message.startswith("payload not UTF-8")
    assert isinstance(events[1], PayloadNotJson)
    assert events[1].command == 0x4802 and events[1].frame == Frame(0x4802, b'{"robot":1,')
    assert parse_payload(Frame(0x4802, b'{"robot":1}\n')) == ({"robot": 1}, None)
    assert parse_payload(Frame(0x4815, b"")) == (None, None)


def test_encode_rejects_what_cannot_be_framed() -> None:
    with pytest.raises(ValueError, match="payload too long"):
        encode(0x4802, b"x" * (MAX_PAYLOAD + 1))
    with pytest.raises(ValueError, match="command word"):
        encode(0x10000, b"")


def test_feed_after_close_is_a_programming_error() -> None:
    decoder = FrameDecoder()
    decoder.close()
    with pytest.raises(RuntimeError):
        decoder.feed(b"x")


# ---- properties -------------------------------------------------------------------------

commands = st.integers(0, 0xFFFF)
payloads = st.binary(max_size=MAX_PAYLOAD)
small_payloads = st.binary(max_size=64)


@given(commands, payloads)
def test_roundtrip_any_command_and_payload(command: int, payload: bytes) -> None:
    data = encode(command, payload)
    assert len(data) == 10 + len(payload)
    assert decode_all(data) == [Frame(command, payload)]


@given(st.lists(st.tuples(commands, small_payloads), max_size=8), st.integers(1, 40))
def test_roundtrip_streams_in_any_chunking(frames: list[tuple[int, bytes]], chunk: int) -> None:
    data = b"".join(encode(c, p) for c, p in frames)
    assert decode_all(data, chunk) == [Frame(c, p) for c, p in frames]


@given(
    st.binary(max_size=600),
    st.integers(1, 50),
    st.sampled_from([0, 8, 300, MAX_PAYLOAD]),
    st.sampled_from([2, 7, 100, 65546]),
)
def test_arbitrary_bytes_give_frames_or_typed_errors_only(data: bytes, chunk: int, limit: int, run: int) -> None:
    whole = decode_all(data, max_payload=limit, max_run=run)
    assert all(isinstance(e, Frame | DecodeError) for e in whole)
    assert_tiles(whole, data)
    assert decode_all(data, chunk, max_payload=limit, max_run=run) == whole


@st.composite
def corrupted_streams(draw: st.DrawFn) -> bytes:
    frames = draw(st.lists(st.tuples(commands, small_payloads), min_size=1, max_size=6))
    data = bytearray(b"".join(encode(c, p) for c, p in frames))
    for _ in range(draw(st.integers(1, 5))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "sync"]))
        at = draw(st.integers(0, len(data)))
        if op == "flip" and at < len(data):
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=12))
        elif op == "delete":
            del data[at : at + draw(st.integers(1, 12))]
        else:
            data[at:at] = b"Nf" + draw(st.binary(max_size=4))
    return bytes(data)


@given(corrupted_streams(), st.integers(1, 33))
def test_corrupted_valid_streams_lose_no_byte(data: bytes, chunk: int) -> None:
    whole = decode_all(data, check_payload=True)
    assert_tiles(whole, data)
    assert decode_all(data, chunk, check_payload=True) == whole


@given(st.lists(st.tuples(commands, small_payloads), min_size=1, max_size=5), st.binary(min_size=1, max_size=20))
def test_garbage_between_frames_never_hides_a_frame(frames: list[tuple[int, bytes]], junk: bytes) -> None:
    """Junk without a sync in it costs nothing but itself."""
    junk = junk.replace(b"N", b"n")
    data = junk.join(encode(c, p) for c, p in frames)
    events = decode_all(data)
    assert [e for e in events if isinstance(e, Frame)] == [Frame(c, p) for c, p in frames]
    assert all(isinstance(e, GarbageSkipped) for e in events if not isinstance(e, Frame))


def test_payload_nested_too_deep_is_an_error_not_an_exception() -> None:
    deep = encode(0x4802, b"[" * 60_000)
    events = decode_all(deep, check_payload=True)
    assert [type(e) for e in events] == [PayloadNotJson]
    assert isinstance(events[0], PayloadNotJson)
    assert "nesting too deep" in events[0].message
    assert parse_payload(Frame(0x4802, b'{"a":' * 12_000))[1] is not None
