"""Fuzz targets, driven by Hypothesis from real seed files (tests/helpers/hostile.py): the frame decoder, the
pcap/pcapng reader, the MCAP reader and TCP reassembly.  Each takes mutated input and must end, quickly, in
its results or in the project's own errors (`UsageError`, `InputError`: a one-line error, exit 2), never any
other exception.  Bounded for CI (the project's Hypothesis profile, some hundred examples in all); the long
campaign is bench/fuzz_campaign.py.
"""

from __future__ import annotations

import logging
import random
import tempfile
import time
from functools import cache
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proto_probe.capture.pcap import read_capture
from proto_probe.capture.reassembly import ACK, FIN, RST, SYN, Data, End, Gap, Reassembler
from proto_probe.errors import InputError, UsageError
from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.reader import read_mcap
from proto_probe.trace.records import Record
from proto_probe.wire.frame import DecodeError, Frame, FrameDecoder, encode
from tests.helpers.hostile import HUGE_FLOAT, HUGE_INTEGER, mutate, remix_chunk, session, write_seeds

PROFILE = load_profile()
BOUND_S = 5.0  #: no input may take longer (a hang, for the campaign); real ones take milliseconds
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@cache
def seeds() -> dict[str, bytes]:
    """The seed files' bytes by name (written once per process)."""
    return {name: path.read_bytes() for name, path in write_seeds(Path(tempfile.mkdtemp(prefix="seeds-"))).items()}


def mutated(names: tuple[str, ...], which: int, rng_seed: int, remix: bool = False) -> tuple[str, bytes]:
    name = names[which % len(names)]
    rng = random.Random(rng_seed)
    data = seeds()[name]
    return name, remix_chunk(data, rng) if remix else mutate(data, rng, list(seeds().values()))


def bounded_read(read: object, path: Path) -> list[Record]:
    """What a reader gives for ``path``: its records, or [] for the project's own error; within the bound."""
    start = time.monotonic()
    try:
        records: list[Record] = list(read(path))  # type: ignore[operator]
    except (UsageError, InputError) as exc:
        assert "\n" not in str(exc)
        records = []
    assert time.monotonic() - start < BOUND_S
    return records


def test_the_seeds_are_the_same_bytes_in_every_run(tmp_path: Path) -> None:
    """A campaign's input i is a function of its seed and i only if the seed files are too (the MCAP
    writer's start time fixed, its chunks cut by size alone)."""
    first = {name: path.read_bytes() for name, path in write_seeds(tmp_path / "a").items()}
    again = {name: path.read_bytes() for name, path in write_seeds(tmp_path / "b").items()}
    assert first.keys() == again.keys() and all(first[name] == again[name] for name in first), [
        name for name in first if first[name] != again[name]
    ]


MCAP_SEEDS = ("frames", "frames-lz4", "proxy", "payloads")
CAPTURE_SEEDS = ("pcap", "pcapng", "pcap.gz", "payloads.pcap")


@pytest.fixture(autouse=True)
def quiet_readers(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="proto_probe")


@FUZZ
@given(st.integers(0, 3), st.integers(0, 2**64), st.booleans())
def test_the_mcap_reader_takes_any_mutation(which: int, rng_seed: int, remix: bool) -> None:
    _, data = mutated(MCAP_SEEDS, which, rng_seed, remix)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.mcap"
        path.write_bytes(data)
        for record in bounded_read(read_mcap, path):
            assert isinstance(record.seq, int) and record.seq >= 0


@FUZZ
@given(st.integers(0, 3), st.integers(0, 2**64))
def test_the_capture_reader_takes_any_mutation(which: int, rng_seed: int) -> None:
    _, data = mutated(CAPTURE_SEEDS, which, rng_seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.pcap"
        path.write_bytes(data)
        records = bounded_read(lambda p: read_capture(p, PROFILE), path)
        assert [r.seq for r in records] == list(range(len(records)))


@cache
def stream() -> bytes:
    """The session's bytes and a frame of each small payload bomb (the big ones cost time, not coverage)."""
    return b"".join(data for _, data in session()) + encode(0x4802, HUGE_INTEGER) + encode(0x4802, HUGE_FLOAT)


@FUZZ
@given(st.integers(0, 2**64), st.lists(st.integers(1, 5000), min_size=1, max_size=30))
def test_the_frame_decoder_accounts_for_every_byte_of_any_mutation(rng_seed: int, cuts: list[int]) -> None:
    data = mutate(stream(), random.Random(rng_seed), [stream()], rounds=random.Random(rng_seed).randint(1, 8))
    decoder = FrameDecoder(PROFILE.max_payload, check_payload=True)
    out = []
    pos = 0
    start = time.monotonic()
    for cut in cuts * (len(data) // max(sum(cuts), 1) + 1):
        out += decoder.feed(data[pos : pos + cut])
        pos += cut
        if pos >= len(data):
            break
    out += decoder.close()
    assert time.monotonic() - start < BOUND_S
    covered = 0
    for item in out:
        assert isinstance(item, Frame | DecodeError)
        assert item.offset == covered  # every byte in exactly one frame or error, in order
        covered += item.size
    assert covered == len(data)


@FUZZ
@given(
    st.integers(0, 2**64),
    st.integers(0, 2**32 - 1),
    st.lists(st.tuples(st.integers(1, 3000), st.sampled_from(["send", "dup", "drop", "late"])), min_size=1),
    st.booleans(),
)
def test_reassembly_takes_any_segment_order_and_delivers_only_what_was_sent(
    rng_seed: int, isn: int, plan: list[tuple[int, str]], tamper: bool
) -> None:
    """Segments of a real stream (sequence numbers from any ISN, wrapping), duplicated, dropped, late; with
    ``tamper`` their sequence numbers and flags mutated too.  Out: Data and Gap pieces that tile the stream
    from offset 0, and, untampered, Data bytes that are the stream's own."""
    rng = random.Random(rng_seed)
    data = stream()
    segments: list[tuple[int, bytes, int]] = [(isn, b"", SYN)]
    late: list[tuple[int, bytes, int]] = []
    pos = 0
    for size, what in plan:
        if pos >= len(data):
            break
        seg = ((isn + 1 + pos) & 0xFFFFFFFF, data[pos : pos + size], ACK)
        pos += size
        if what == "dup":
            segments += [seg, seg]
        elif what == "late":
            late.append(seg)
        elif what == "send":
            segments.append(seg)
    segments += [*late, ((isn + 1 + pos) & 0xFFFFFFFF, b"", FIN | ACK)]
    if tamper:
        for _ in range(rng.randint(1, 6)):
            i = rng.randrange(len(segments))
            seq, payload, flags = segments[i]
            segments[i] = (
                rng.choice((seq ^ (1 << rng.randrange(32)), rng.getrandbits(32), (seq + 2**31) & 0xFFFFFFFF)),
                mutate(payload, rng) if payload and rng.random() < 0.5 else payload,
                rng.choice((flags, flags | RST, flags | SYN, FIN)),
            )
    r = Reassembler(max_buffer=1 << 16, max_wait=2.0)
    pieces = []
    start = time.monotonic()
    for i, (seq, payload, flags) in enumerate(segments):
        pieces += r.segment(seq, payload, flags, 0.01 * i)
    pieces += r.finish(10.0)
    assert time.monotonic() - start < BOUND_S
    offset = None
    for piece in pieces:
        if isinstance(piece, End):
            continue
        if offset is None:
            offset = piece.offset
        assert piece.offset == offset  # contiguous, no overlap
        if isinstance(piece, Data):
            if not tamper and not r.midstream:
                assert piece.data == data[piece.offset : piece.offset + len(piece.data)]
            offset += len(piece.data)
        else:
            assert isinstance(piece, Gap) and piece.missing > 0
            offset += piece.missing
