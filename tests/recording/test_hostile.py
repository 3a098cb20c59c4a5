"""Hostile and damaged MCAP files: every claim checked (recording/parse.py), an end in seconds, one line, exit 2.

The issue's bomb is a 16 KB file whose one zstd chunk holds (and claims) 512 MiB of zeros: read by the
mcap library it ran for minutes at 550 MB and exited 0.  The processes here run with an upper time bound
and their own peak RSS (`run_bounded`).
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

import pytest
from mcap.records import Footer, Message, MessageIndex

from proto_probe.errors import InputError
from proto_probe.protocol.catalog import load_profile
from proto_probe.recording.parse import MAX_CHUNK, MAX_EMPTY_RUN, Damaged, Scan
from proto_probe.recording.reader import read_mcap
from proto_probe.recording.writer import McapWriter
from proto_probe.trace.records import Direction, Record
from tests.helpers.hostile import (
    MAGIC,
    attachment,
    bomb,
    chunk,
    mcap_file,
    metadata,
    run_bounded,
    zeros_zstd,
)
from tests.helpers.traces import Trace, ident

BOUND_S = 30  #: an upper bound on a busy machine; on an idle one each ends in about a second
MAX_RSS_MB = 200


def one_line_error(stderr: str, command: str) -> bool:
    return (
        stderr.count("\n") == 1
        and stderr.startswith(f"proto-probe {command}: cannot read ")
        and "Traceback" not in stderr
    )


@pytest.fixture(scope="module")
def issue_bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bomb") / "bomb.mcap"
    path.write_bytes(bomb(512 << 20))
    return path


def test_the_issues_bomb_is_16_kb(issue_bomb: Path) -> None:
    assert 15_000 < issue_bomb.stat().st_size < 17_000


@pytest.mark.parametrize("command", [["decode", "--format", "jsonl"], ["check"]])
def test_the_issues_bomb_ends_in_seconds_with_one_line_and_exit_2(issue_bomb: Path, command: list[str]) -> None:
    run = run_bounded(command[0], str(issue_bomb), *command[1:], timeout=BOUND_S)
    assert run.returncode == 2, run
    assert one_line_error(run.stderr, command[0]), run.stderr
    assert f"claims {512 << 20} bytes uncompressed: expected at most {MAX_CHUNK}" in run.stderr
    assert run.max_rss_mb < MAX_RSS_MB, run


def test_a_chunk_of_zeros_at_the_size_limit_is_decompressed_within_bounds_and_refused(tmp_path: Path) -> None:
    """64 MiB of zeros pass the claim's bounds: decompressed (never beyond the claim), then refused at
    their first record (opcode 0x00), memory bounded."""
    path = tmp_path / "zeros.mcap"
    path.write_bytes(bomb(MAX_CHUNK))
    run = run_bounded("decode", str(path), "--format", "jsonl", timeout=BOUND_S)
    assert run.returncode == 2 and one_line_error(run.stderr, "decode"), run
    assert "expected a record's opcode" in run.stderr and "got 0x00" in run.stderr
    assert run.max_rss_mb < MAX_RSS_MB, run


def damaged(data: bytes, tmp_path: Path) -> str:
    """The reason `read_mcap` gives for ``data`` (an `InputError`, raised within seconds)."""
    path = tmp_path / "x.mcap"
    path.write_bytes(data)
    start = time.monotonic()
    with pytest.raises(InputError) as err:
        list(read_mcap(path))
    assert time.monotonic() - start < BOUND_S
    return str(err.value)


EMPTY_PRIVATE = b"\x80" + bytes(8)  #: a private record of no bytes


@pytest.mark.parametrize(
    ("records", "reason"),
    [
        (chunk(b"", claim=4 << 30, compression="lz4"), "claims 4294967296 bytes uncompressed"),
        (chunk(bytes(1000), claim=1 << 20, compression=""), "expected at most 1 times as many"),
        (chunk(bytes(256 << 10), claim=1024), "holds more than the 1024 bytes it claims"),
        (chunk(b"\x05" + struct.pack("<Q", 10**6) + bytes(30)), "runs past the end of its chunk"),
        (chunk(EMPTY_PRIVATE * (MAX_EMPTY_RUN + 1)), f"more than {MAX_EMPTY_RUN} empty records in a row"),
        (chunk(bytes(100), crc=0x12345678), "chunk CRC mismatch: expected 0x12345678"),
        (chunk(bytes(100), compression="bz2"), "compressed with 'bz2'"),
        (chunk(b"\x0c" + struct.pack("<Q", 8) + bytes(8)), "record 0x0c inside a chunk"),
        (EMPTY_PRIVATE * (MAX_EMPTY_RUN + 1), "empty records in a row"),
        (b"\x00" + bytes(8), "expected a record's opcode (0x01-0x0F or private 0x80-0xFF), got 0x00"),
        (b"\x42" + bytes(8), "got 0x42"),
        (b"\x05" + struct.pack("<Q", 3) + bytes(3), "expected at least 22"),
        (b"\x09" + struct.pack("<Q", 1 << 40), "runs past the end of its file"),
        (metadata("m", {"k": "v"}), None),  # the valid one of the table, to see its neighbours fail
    ],
)
def test_what_cannot_be_so_is_an_error_naming_it(records: object, reason: str | None, tmp_path: Path) -> None:
    data = mcap_file(records, finished=True)
    if reason is None:
        path = tmp_path / "ok.mcap"
        path.write_bytes(data)
        assert list(read_mcap(path)) == []
        return
    assert reason in damaged(data, tmp_path)


def test_more_empty_records_than_the_run_allows_and_no_more(tmp_path: Path) -> None:
    path = tmp_path / "ok.mcap"
    runs = (chunk(EMPTY_PRIVATE * MAX_EMPTY_RUN), metadata("m", {}), EMPTY_PRIVATE * MAX_EMPTY_RUN)
    path.write_bytes(mcap_file(*runs, finished=True))
    assert list(read_mcap(path)) == []


def test_length_prefixes_inside_a_record_stay_inside_it(tmp_path: Path) -> None:
    good = mcap_file(metadata("name", {"key": "value"}), finished=True)
    at = good.index(b"value") - 4
    bad = good[:at] + struct.pack("<I", 1 << 31) + good[at + 4 :]
    assert "a value of metadata of 2147483648 bytes runs past the end of its record" in damaged(bad, tmp_path)


def test_the_footers_offsets_must_point_inside_the_file(tmp_path: Path) -> None:
    data = mcap_file() + b"\x02" + struct.pack("<QQQI", 20, 1 << 40, 0, 0) + MAGIC
    assert "the footer points past itself" in damaged(data, tmp_path)
    cut = mcap_file(Footer(summary_start=0, summary_offset_start=0, summary_crc=0))  # no magic after it
    assert "expected the MCAP magic after the footer" in damaged(cut + b"\x89MCAP", tmp_path)


def test_attachments_and_indexes_are_skipped_by_their_length_not_followed(tmp_path: Path) -> None:
    index = MessageIndex(channel_id=1, records=[(0, 1 << 60)])  # an offset far beyond the file: never followed
    path = tmp_path / "a.mcap"
    path.write_bytes(mcap_file(attachment("a", bytes(100_000)), index, finished=True))
    assert list(read_mcap(path)) == []


def test_a_record_past_the_end_of_an_unfinished_file_is_a_cut_not_damage(tmp_path: Path) -> None:
    """What a recording killed while writing leaves: read up to there, with the truncated warning."""
    data = mcap_file(chunk(bytes(10))) + b"\x06" + struct.pack("<Q", 5000) + bytes(100)
    with (tmp_path / "cut.mcap").open("wb") as f:
        f.write(data)
    scan = Scan((tmp_path / "cut.mcap").open("rb"))
    with pytest.raises(Damaged):  # its first chunk is 10 zeros: damage, before the cut
        list(scan.items())
    path = tmp_path / "cut2.mcap"
    path.write_bytes(mcap_file() + b"\x06" + struct.pack("<Q", 5000) + bytes(100))
    assert list(read_mcap(path)) == []
    scan = Scan(path.open("rb"))
    list(scan.items())
    assert scan.truncated and not scan.finished


def test_a_message_on_an_unknown_channel_is_not_read(tmp_path: Path) -> None:
    message = Message(channel_id=7, sequence=0, log_time=0, publish_time=0, data=b"{}")
    path = tmp_path / "m.mcap"
    path.write_bytes(mcap_file(message, finished=True))
    assert list(read_mcap(path)) == []


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_recordings_of_every_compression_read_back(tmp_path: Path, compression: str) -> None:
    trace = Trace()
    trace.open()
    for _ in range(50):
        trace.request(0x4802, ident())
        trace.reply(0x4803)
    trace.raw(bytes(5000), Direction.C2S)  # zeros from a peer: they compress very well
    path = tmp_path / "r.mcap"
    with McapWriter(path, load_profile(), chunk_size=4000, compression=compression) as w:
        for record in trace.records:
            w.add(record)
    got: list[Record] = list(read_mcap(path))
    assert got == trace.records


def test_zeros_compress_near_zstds_own_bound() -> None:
    """Why the ratio bound is zstd's own (32768) and not tighter: zeros a peer sends are recorded as they are."""
    assert len(zeros_zstd(8 << 20)) < (8 << 20) / 20_000
