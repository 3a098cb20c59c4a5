"""A proxy recording (raw chunks, decoded again by the reader's observer) reads the same with the
native module's frame cutter and slot filler as with the Python decoders and constructors."""

from __future__ import annotations

from pathlib import Path

import pytest

from proto_probe.native import NATIVE
from proto_probe.recording import reader
from proto_probe.recording.reader import read_mcap
from tests.helpers.hostile import write_seeds

pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")


def _rows(path: Path) -> list[tuple[object, ...]]:
    return [(r.seq, r.t, r.conn, r.dir, r.item, getattr(r.item, "offset", None)) for r in read_mcap(path)]


@pytest.mark.parametrize("name", ["proxy", "payloads"])
def test_a_proxy_recording_reads_the_same_with_and_without_the_native_module(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_seeds(tmp_path)[name]
    fast = _rows(path)
    for name in ("json_valid", "cut_frames", "fill"):
        monkeypatch.setattr(reader, name, None)
    assert fast == _rows(path)
    assert len(fast) >= 10 and any(type(r[4]).__name__ == "Frame" for r in fast)
