"""TCP reassembly of one direction: order, retransmissions, overlaps, gaps, mid-stream, wraparound."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from proto_probe.capture.reassembly import ACK, FIN, RST, SYN, Data, End, Gap, Piece, Reassembler

STREAM = bytes(range(256)) * 4


def layout(pieces: list[Piece]) -> tuple[bytes, list[tuple[int, int]], list[End]]:
    """The delivered bytes (gaps filled with '?'), the gaps as (offset, missing), the ends."""
    out = bytearray()
    gaps: list[tuple[int, int]] = []
    ends = [p for p in pieces if isinstance(p, End)]
    for p in pieces:
        if isinstance(p, Data):
            assert p.offset == len(out), "data must come in order, without overlap"
            out += p.data
        elif isinstance(p, Gap):
            assert p.offset == len(out) and p.missing > 0
            gaps.append((p.offset, p.missing))
            out += b"?" * p.missing
    return bytes(out), gaps, ends


def feed(r: Reassembler, segments: list[tuple[int, bytes, int]], isn: int = 1000) -> list[Piece]:
    pieces: list[Piece] = []
    for i, (off, data, flags) in enumerate(segments):
        seq = isn if flags & SYN else isn + 1 + off
        pieces += r.segment(seq & 0xFFFFFFFF, data, flags, float(i))
    return pieces


def test_in_order_stream_with_syn_and_fin() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (0, STREAM[:100], ACK), (100, STREAM[100:300], ACK), (300, b"", FIN | ACK)])
    data, gaps, ends = layout(pieces)
    assert data == STREAM[:300] and gaps == [] and len(ends) == 1 and not ends[0].reset
    assert r.ended and r.isn == 1000 and not r.midstream
    assert r.segment(1000 + 1 + 300, b"late", ACK, 9.0) == [] and r.ignored == 4


def test_out_of_order_segments_are_delivered_in_order_at_the_time_the_hole_fills() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (100, STREAM[100:200], ACK), (200, STREAM[200:250], ACK), (0, STREAM[:100], ACK)])
    assert [type(p) for p in pieces] == [Data]
    assert pieces[0] == Data(0, STREAM[:250], 3.0)


def test_retransmissions_and_overlaps_never_replace_delivered_bytes() -> None:
    r = Reassembler()
    pieces = feed(
        r,
        [
            (0, b"", SYN),
            (0, STREAM[:100], ACK),
            (0, STREAM[:100], ACK),  # plain retransmission
            (50, b"X" * 100, ACK),
        ],
    )  # overlaps delivered bytes: only the 50 new ones count
    assert layout(pieces)[0] == STREAM[:100] + b"X" * 50
    assert r.retransmitted == 150


def test_overlapping_copies_behind_a_hole() -> None:
    r = Reassembler()
    pieces = feed(
        r,
        [
            (0, b"", SYN),
            (20, b"Y" * 10, ACK),
            (20, b"y" * 10, ACK),  # same place: first wins
            (10, b"Z" * 15, ACK),  # starts earlier: wins over the Y bytes it overlaps
            (0, STREAM[:10], ACK),
        ],
    )
    assert layout(pieces) == (STREAM[:10] + b"Z" * 15 + b"Y" * 5, [], [])


def test_hole_acknowledged_by_the_peer_is_a_gap_at_once() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (0, STREAM[:100], ACK), (300, STREAM[300:400], ACK)])
    assert layout(pieces)[0] == STREAM[:100]
    pieces += r.acked(1001 + 400, 5.0)  # the receiver has everything up to 400
    data, gaps, _ = layout(pieces)
    assert gaps == [(100, 200)] and data[300:] == STREAM[300:400]
    assert isinstance(pieces[-2], Gap) and pieces[-2].t == 5.0


def test_hole_acknowledged_without_later_data_and_a_fin() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (0, STREAM[:10], ACK), (50, b"", FIN | ACK)])
    assert layout(pieces)[1] == []
    pieces += r.acked(1001 + 51, 5.0)  # the FIN's sequence number is acknowledged too
    _, gaps, ends = layout(pieces)
    assert gaps == [(10, 40)] and len(ends) == 1 and r.ended


def test_unfilled_hole_becomes_a_gap_after_max_wait_or_max_buffer() -> None:
    r = Reassembler(max_wait=1.0)
    pieces = r.segment(1, b"", SYN, 0.0)
    pieces += r.segment(2, b"a" * 10, ACK, 0.0)
    pieces += r.segment(2 + 20, b"b" * 10, ACK, 0.5)  # hole of 10 bytes
    pieces += r.segment(2 + 30, b"c" * 10, ACK, 1.0)
    assert layout(pieces)[1] == []
    pieces += r.segment(2 + 40, b"d" * 10, ACK, 1.6)  # the hole is now older than 1 s
    data, gaps, _ = layout(pieces)
    assert gaps == [(10, 10)] and data == b"a" * 10 + b"?" * 10 + b"b" * 10 + b"c" * 10 + b"d" * 10

    r = Reassembler(max_buffer=15)
    pieces = r.segment(1, b"", SYN, 0.0) + r.segment(2 + 5, b"x" * 10, ACK, 0.0)
    assert pieces == []
    pieces += r.segment(2 + 15, b"y" * 10, ACK, 0.1)
    assert layout(pieces)[1] == [(0, 5)]


def test_finish_reports_every_hole_and_no_end_without_fin() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (10, STREAM[10:20], ACK), (40, STREAM[40:50], ACK)])
    pieces += r.finish(9.0)
    data, gaps, ends = layout(pieces)
    assert gaps == [(0, 10), (20, 20)] and ends == [] and data[40:] == STREAM[40:50]
    assert r.finish(10.0) == []


def test_rst_ends_the_stream_and_flushes_what_waits() -> None:
    r = Reassembler()
    pieces = feed(r, [(0, b"", SYN), (0, b"abc", ACK), (10, b"xyz", ACK), (13, b"", RST)])
    data, gaps, ends = layout(pieces)
    assert data == b"abc" + b"?" * 7 + b"xyz" and gaps == [(3, 7)]
    assert len(ends) == 1 and ends[0].reset and r.ended


def test_capture_starting_mid_stream() -> None:
    r = Reassembler()
    pieces = r.segment(555_000, b"middle", ACK, 0.0) + r.segment(555_006, b" end", ACK, 1.0)
    assert r.midstream and r.isn is None
    assert layout(pieces)[0] == b"middle end"
    # bytes from before the capture started are old: a retransmission, not new data
    assert r.segment(554_990, b"0123456789", ACK, 2.0) == []


def test_sequence_numbers_wrap_around() -> None:
    isn = 0xFFFFFF00
    r = Reassembler()
    segs = [(0, b"", SYN)] + [(off, STREAM[off : off + 64], ACK) for off in range(0, 1024, 64)]
    segs[3], segs[5] = segs[5], segs[3]  # and out of order across the wrap
    pieces = feed(r, segs, isn=isn)
    assert layout(pieces)[0] == STREAM
    assert r.delivered == 1024 and r.offset_of((isn + 1 + 1024) & 0xFFFFFFFF) == 1024


def test_syn_with_data() -> None:
    r = Reassembler()
    pieces = r.segment(77, b"fast open", SYN, 0.0)
    assert pieces == [Data(0, b"fast open", 0.0)]


@st.composite
def captured_segments(draw: st.DrawFn) -> tuple[bytes, list[tuple[int, int]]]:
    """A stream, its segments and retransmitted/overlapping copies, shuffled, some lost."""
    data = draw(st.binary(min_size=1, max_size=600))
    cuts = sorted(draw(st.sets(st.integers(1, max(1, len(data) - 1)), max_size=20)) - {len(data)})
    segs = list(zip([0, *cuts], [*cuts, len(data)], strict=True))
    copies = draw(st.lists(st.tuples(st.integers(0, len(data) - 1), st.integers(1, 80)), max_size=8))
    segs += [(a, min(len(data), a + n)) for a, n in copies]
    lost = draw(st.sets(st.sampled_from(segs), max_size=3)) if draw(st.booleans()) else set()
    kept = [s for s in segs if not any(s[0] < b and a < s[1] for a, b in lost)]
    return data, draw(st.permutations(kept))


@given(captured_segments(), st.integers(0, 0xFFFFFFFF))
def test_any_order_gives_the_stream_and_exact_gaps(case: tuple[bytes, list[tuple[int, int]]], isn: int) -> None:
    data, segs = case
    r = Reassembler()
    pieces = r.segment(isn, b"", SYN, 0.0)
    for t, (a, b) in enumerate(segs, 1):
        pieces += r.segment((isn + 1 + a) & 0xFFFFFFFF, data[a:b], ACK, t * 1e-3)  # well within max_wait
    pieces += r.finish(1e6)
    got, gaps, _ = layout(pieces)
    covered = {i for a, b in segs for i in range(a, b)}
    assert len(got) == max((b for _, b in segs), default=0)
    in_gap = {i for a, n in gaps for i in range(a, a + n)}
    assert in_gap == set(range(len(got))) - covered
    assert all(got[i] == data[i] for i in covered)
