"""StreamDecoder: the observers' decoder gives what FrameDecoder + parse_payload give, and never raises."""

from __future__ import annotations

import dataclasses

from hypothesis import given
from hypothesis import strategies as st

from proto_probe.wire.frame import Frame, FrameDecoder, PayloadNotJson, encode, parse_payload
from proto_probe.wire.streams import StreamDecoder, check_payload

json_ish = st.one_of(
    st.binary(max_size=40),
    st.sampled_from(
        [
            b"{}",
            b"[]",
            b"1",
            b'"x"',
            b"NaN",
            b"Infinity",
            b"1e400",
            b'{"a":1}\n',
            b"\xef\xbb\xbf{}",
            b'"\\ud800"',
            b"[1,2",
            b"{ }  ",
            b"nul",
            b"-0",
            b"01",
            b'{"a":1}{"b":2}',
        ]
    ),
    st.recursive(
        st.sampled_from([b"1", b"true", b"null", b'"s"']),
        lambda inner: st.lists(inner, max_size=3).map(lambda xs: b"[" + b",".join(xs) + b"]"),
        max_leaves=8,
    ),
)


@given(json_ish)
def test_check_payload_agrees_with_parse_payload(payload: bytes) -> None:
    frame = Frame(0x4802, payload, 0)
    _, error = parse_payload(frame)
    assert check_payload(frame) == (frame if error is None else error)


def test_nesting_too_deep_for_the_parser_is_an_error_not_an_exception() -> None:
    deep = encode(0x4802, b"[" * 50_000)
    items = StreamDecoder(65535).feed(deep + encode(0x4815))
    assert isinstance(items[0], PayloadNotJson) and items[0].command == 0x4802 and items[0].raw == deep
    assert "nesting too deep" in str(items[0])
    assert items[1] == Frame(0x4815, b"", len(deep))


@given(
    st.lists(
        st.sampled_from(
            [encode(0x4802, b'{"robot":1}'), encode(0x4802, b"{x"), b"\x00Nf", encode(0x4815), encode(0x4805, b"\xff")]
        ),
        max_size=8,
    ),
    st.integers(0, 1000),
)
def test_the_same_items_as_the_frame_decoder_with_offsets_from_base(parts: list[bytes], base: int) -> None:
    data = b"".join(parts)
    ref = FrameDecoder(check_payload=True)
    expected = ref.feed(data) + ref.close()
    dec = StreamDecoder(65535, base)
    got = dec.feed(data) + dec.close()
    assert got == [dataclasses.replace(e, offset=e.offset + base) for e in expected]
    assert [i.offset for i in got] == [e.offset + base for e in expected]
