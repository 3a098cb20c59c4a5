"""The native fast path (`_native`, C) against the Python path it stands in for.

- ``crc32`` is zlib's, for any bytes, start value and length (the folding loop and its tail);
- ``json_valid`` is sound (True only for what Python's strict decoder accepts) and, for what
  ``json.dumps`` writes, complete;
- a proxy recording made with the fast path holds exactly the messages the Python path writes
  for the same feed (same topics, channels, sequence numbers, times and bytes), for streams of
  valid frames, unknown commands, empty and invalid payloads, garbage, bad CRCs, over-long
  lengths and a frame cut by the end, in any chunking.
"""

from __future__ import annotations

import json
import os
import random
import re
import zlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from proto_probe.native import NATIVE
from proto_probe.proxy import recorder_process as recorder_child
from proto_probe.proxy.fastpath import RecordingObserver
from proto_probe.proxy.feed import FeedMessage, Kind
from proto_probe.trace.records import Direction
from proto_probe.wire.frame import Frame as WireFrame
from proto_probe.wire.frame import encode, parse_payload

if os.environ.get("CI"):  # CI builds the module (a C compiler is there): its absence is a failure there
    assert NATIVE is not None, "the native fast path was not built"
pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")


def _python_accepts(payload: bytes) -> bool:
    return parse_payload(WireFrame(0x4801, payload))[1] is None


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=5000), value=st.integers(0, 0xFFFFFFFF), cut=st.integers(0, 80))
def test_crc32_is_zlibs(data: bytes, value: int, cut: int) -> None:
    assert NATIVE is not None
    assert NATIVE.crc32(data, value) == zlib.crc32(data, value)
    assert NATIVE.crc32(memoryview(data)[cut:]) == zlib.crc32(data[cut:])


@pytest.mark.parametrize("size", [0, 1, 15, 16, 63, 64, 65, 79, 80, 127, 128, 1000, 65546, 200_000])
def test_crc32_at_block_boundaries(size: int) -> None:
    assert NATIVE is not None
    data = os.urandom(size)
    assert NATIVE.crc32(data) == zlib.crc32(data)


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**18) + 1, 10**18 - 1)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=30,
)


@settings(max_examples=300, deadline=None)
@given(value=json_values, ascii_only=st.booleans(), compact=st.booleans())
def test_json_valid_accepts_what_json_dumps_writes(value: Any, ascii_only: bool, compact: bool) -> None:
    assert NATIVE is not None
    separators = (",", ":") if compact else None
    text = json.dumps(value, ensure_ascii=ascii_only, separators=separators, indent=None if compact else 1)
    assert NATIVE.json_valid(text.encode("utf-8"))


# bytes JSON is made of, and the ones that break it
_alphabet = st.sampled_from(
    [
        b"{",
        b"}",
        b"[",
        b"]",
        b",",
        b":",
        b'"',
        b"\\",
        b"u",
        b"0",
        b"1",
        b"9",
        b"-",
        b"+",
        b".",
        b"e",
        b"E",
        b" ",
        b"\n",
        b"\t",
        b"true",
        b"false",
        b"null",
        b"NaN",
        b"Infinity",
        b"a",
        b"\x00",
        b"\x1f",
        b"\x7f",
        b"\xc3\xa9",
        b"\xed\xa0\x80",
        b"\xc0\x80",
        b"\xf4\x90",
        b"\xe4\xb8\xad",
        b"\xff",
        b"\\ud800",
        b"\\n",
        b'"k"',
        b"12345678901234567890",
    ]
)


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(parts=st.lists(_alphabet, max_size=30))
def test_json_valid_is_sound(parts: list[bytes]) -> None:
    """Whatever it says is JSON, Python's strict decoder accepts (it may leave corners to Python)."""
    assert NATIVE is not None
    payload = b"".join(parts)
    if NATIVE.json_valid(payload):
        assert _python_accepts(payload), payload


_numbers = st.integers(-(10**12), 10**12) | st.floats(-1e6, 1e6, allow_nan=False).map(lambda f: round(f, 3))
_number_arrays = st.recursive(
    st.lists(_numbers, min_size=1, max_size=12),
    lambda inner: st.lists(inner | _numbers, min_size=0, max_size=8),
    max_leaves=120,
)
_mutations = st.lists(
    st.tuples(
        st.floats(0, 1),
        st.sampled_from(["replace", "insert", "delete"]),
        st.sampled_from(list(b'0123456789.-,[] eE+\n}{":')),
    ),
    max_size=3,
)


def _mutated(text: bytes, mutations: list[tuple[float, str, int]]) -> bytes:
    data = bytearray(text)
    for where, op, byte in mutations:
        i = min(int(where * len(data)), len(data) - 1)
        if not data:
            data.append(byte)
        elif op == "replace":
            data[i] = byte
        elif op == "insert":
            data.insert(i, byte)
        else:
            del data[i]
    return bytes(data)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=_number_arrays, compact=st.booleans(), wrap=st.sampled_from(["", "object", "array"]), mutations=_mutations)
def test_number_arrays_are_judged_as_python_judges_them(
    value: Any, compact: bool, wrap: str, mutations: list[tuple[float, str, int]]
) -> None:
    """Arrays of numbers are checked 64 bytes at a time: long ones, in every separator style, inside an
    object or an array, broken by a few bytes anywhere: exactly Python's verdict (outside the corners it
    leaves to Python: runs of more than 18 digits, nesting deeper than 256)."""
    assert NATIVE is not None
    doc: Any = {"robot": 1, "posToMove": value} if wrap == "object" else [value, 1] if wrap == "array" else value
    text = json.dumps(doc, separators=(",", ":") if compact else None).encode()
    payload = _mutated(text, mutations)
    native = NATIVE.json_valid(payload)
    assume(payload)  # (an empty payload is recorded as {}: not a JSON text)
    if not mutations:
        assert native, payload
    if re.search(rb"[0-9]{19}", payload) is None:
        assert native == _python_accepts(payload), payload
    elif native:
        assert _python_accepts(payload), payload


@pytest.mark.parametrize(
    "broken",
    [
        b"1..2",
        b"1.2.3",
        b"01",
        b"-01",
        b"00",
        b".5",
        b"5.",
        b"-",
        b"--1",
        b"1-2",
        b"1 2",
        b"1,,2",
        b"1, ,2",
        b"[,1]",
        b"[1,]",
        b"1]2",
        b"][",
        b"1[",
        b"[1]1",
        b"- 1",
        b"+1",
        b"1e",
        b"1.e5",
        b"1]]",
        b"12345678901234567890",  # valid, but more than 18 digits: left to Python (False means "not sure")
    ],
)
def test_each_rule_of_the_64_byte_check_rejects_what_python_rejects(broken: bytes) -> None:
    """Each condition of the block check, with the break far into a long array (well past the first
    64 bytes) and at every alignment to the blocks."""
    assert NATIVE is not None
    for shift in range(64):
        payload = b"[" + b"0.5, " * 20 + b"7, " * shift + broken + b", 1.25" * 30 + b"]"
        assert NATIVE.json_valid(payload) is False, (shift, payload)
        assert _python_accepts(payload) is (broken == b"12345678901234567890")


@pytest.mark.parametrize(
    "fine",
    [
        b"3.5",
        b"-0.0",
        b"0",
        b"[]",
        b"[[], [1]]",
        b"1,  2",
        b"1 ,2",
        b"1,\n2",
        b"[ 1 ]",
        b"1e5",
        b"1E-7",
        b'"s"',
        b"{}",
        b"123456789012345678",
    ],
)
def test_what_the_64_byte_check_leaves_to_the_byte_wise_parser_is_still_accepted(fine: bytes) -> None:
    assert NATIVE is not None
    for shift in range(64):
        payload = b'{"k": [' + b"0.5, " * 20 + b"7, " * shift + fine + b", 1.25" * 30 + b'], "z": [[1, 2], [3]]}'
        assert NATIVE.json_valid(payload) is _python_accepts(payload) is True, (shift, payload)


@pytest.mark.parametrize(
    "special",
    [
        b'"',
        b"\\",
        b"\\n",
        b"\\u00e9",
        b"\\x",
        b"\x00",
        b"\x1f",
        b"\x7f",
        b"\xc3\xa9",
        b"\xc3",
        b"\xed\xa0\x80",
        b"\xff",
        b"\xe4\xb8\xad",
    ],
)
def test_strings_are_judged_as_python_judges_them_at_every_position(special: bytes) -> None:
    """Strings are scanned 16 bytes at a time: a byte that matters, at every position of a long string."""
    assert NATIVE is not None
    for at in range(40):
        payload = b'{"pad": "' + b"x" * at + special + b"y" * (40 - at) + b'", "n": 1}'
        assert NATIVE.json_valid(payload) is _python_accepts(payload), payload


@pytest.mark.parametrize(
    ("payload", "native"),
    [
        (b'{"robot":1,"speed":-1.5e3}', True),
        (b' [1, 2.0, "x", null, true, false, {}] \n', True),
        (b'"\\ud800"', True),  # a lone surrogate escape: Python's json accepts it
        ('{"名":"é"}'.encode(), True),
        (b"NaN", False),
        (b"[Infinity]", False),
        (b"[1,]", False),
        (b'{"a":1,}', False),
        (b"01", False),
        (b'"\x01"', False),
        (b'"\xed\xa0\x80"', False),
        (b'"\xc0\x80"', False),
        (b'"\xf4\x90\x80\x80"', False),
        (b"1234567890123456789", False),  # 19 digits: left to Python (its int() digit limit is its own)
        (b"[" * 257 + b"]" * 257, True),
        (b"[" * 258 + b"]" * 258, False),  # deeper: left to Python
        (b"", False),
        (b"\xef\xbb\xbf{}", False),
    ],
)
def test_json_valid_cases(payload: bytes, native: bool) -> None:
    assert NATIVE is not None
    assert NATIVE.json_valid(payload) is native
    if native:
        assert _python_accepts(payload)


# -- the fast path records what the Python path records ---------------------------------------

_frames = st.one_of(
    st.builds(
        lambda c, v: encode(c, json.dumps(v).encode()), st.sampled_from([0x4801, 0x4803, 0x4832, 0x7777]), json_values
    ),
    st.builds(lambda c: encode(c, b""), st.sampled_from([0x4807, 0x2B03])),  # empty payload
    st.builds(
        lambda p: encode(0x4803, p),
        st.sampled_from(
            [b"{bad", b"\xff\xfe", b"NaN", b"[" * 300 + b"]" * 300, b"12345678901234567890123", b'"\\ud800"']
        ),
    ),
    st.builds(lambda f: f[:-1] + bytes([f[-1] ^ 1]), st.just(encode(0x4802, b'{"robot":1}'))),  # bad CRC
    st.binary(min_size=1, max_size=40),  # garbage
    st.just(b"Nf\xff\xff\x48\x01"),  # a length over the limit
)


def _record(
    tmp_path: Path,
    name: str,
    messages: list[FeedMessage],
    native: bool,
    monkeypatch: pytest.MonkeyPatch,
    max_payload: int = 2000,
) -> list[tuple[Any, ...]]:
    from mcap.reader import make_reader

    path = tmp_path / name
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    config = {
        "profile": "rtl-22.07",
        "max_payload": max_payload,
        "metadata": {},
        "flush_interval": 3600.0,
        "records": False,
        "path": str(path),
        "fd": fd,
    }
    with monkeypatch.context() as m:
        if not native:
            m.setattr(recorder_child, "native_observer", lambda *a, **k: None)
        session = recorder_child.RecorderSession(config, recorder_child._Replies(os.open(os.devnull, os.O_WRONLY)))
    assert isinstance(session.observer, RecordingObserver) is native
    for message in messages:
        session.handle(message)
    session.end(True)
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [
            (ch.topic, tuple(sorted(ch.metadata.items())), msg.sequence, msg.log_time, msg.data)
            for _, ch, msg in reader.iter_messages(log_time_order=False)
        ]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    streams=st.lists(st.lists(_frames, max_size=25), min_size=2, max_size=2),
    cuts=st.lists(st.integers(1, 700), min_size=1, max_size=8),
    tail=st.booleans(),
)
def test_fast_path_records_exactly_what_the_python_path_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, streams: list[list[bytes]], cuts: list[int], tail: bool
) -> None:
    messages = [FeedMessage(Kind.OPEN, 1, None, 1.0, b"a -> b")]
    t = 1.0
    for d, parts in zip((Direction.C2S, Direction.S2C), streams, strict=True):
        data = b"".join(parts) + (encode(0x4801, b'{"robot":1}')[:-3] if tail else b"")
        pos, i = 0, 0
        while pos < len(data):
            size = cuts[i % len(cuts)]
            t += 0.001
            messages.append(FeedMessage(Kind.DATA, 1, d, t, memoryview(data[pos : pos + size])))
            pos, i = pos + size, i + 1
    messages.append(FeedMessage(Kind.END, 1, Direction.C2S, t + 1, b""))
    messages.append(FeedMessage(Kind.CLOSE, 1, None, t + 2, b"closed"))
    slow = _record(tmp_path, "python.mcap", messages, False, monkeypatch)
    fast = _record(tmp_path, "native.mcap", messages, True, monkeypatch)
    assert fast == slow


def test_large_frames_in_large_reads_record_the_same_both_ways_with_right_crcs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """60 kB frames in 256 KiB reads (the proxy's bulk case): chunks fill within one native call and
    their CRCs are brought up to date as they are packed; the library's reader checks every one."""
    rng = random.Random(9)
    frames = [
        encode(
            0x4832,
            json.dumps([rng.uniform(-2000, 2000) for _ in range(3000)]).encode()[:59000].rsplit(b",", 1)[0] + b"]",
        )
        for _ in range(60)
    ]
    data = b"".join(frames)
    messages = [FeedMessage(Kind.OPEN, 1, None, 1.0, b"a -> b")]
    messages += [
        FeedMessage(Kind.DATA, 1, Direction.C2S, 1.0 + i / 1e4, memoryview(data[i : i + (256 << 10)]))
        for i in range(0, len(data), 256 << 10)
    ]
    messages.append(FeedMessage(Kind.CLOSE, 1, None, 9.0, b"closed"))
    slow = _record(tmp_path, "python.mcap", messages, False, monkeypatch, max_payload=65535)
    fast = _record(tmp_path, "native.mcap", messages, True, monkeypatch, max_payload=65535)
    assert fast == slow
    assert sum(1 for topic, *_ in fast if topic == "/c2s") == len(frames)


def test_chunk_head_is_the_librarys_chunk_record() -> None:
    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk

    from proto_probe.recording.chunked import chunk_head

    records = os.urandom(300)
    builder = RecordBuilder()
    Chunk(
        message_start_time=5,
        message_end_time=9,
        uncompressed_size=1000,
        uncompressed_crc=1234,
        compression="lz4",
        data=records,
    ).write(builder)
    built: bytes = builder.end()  # type: ignore[no-untyped-call]  # mcap's RecordBuilder.end is unannotated
    assert chunk_head(5, 9, 1000, 1234, "lz4", len(records)) + records == built
