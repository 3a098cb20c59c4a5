"""`decode` and `check` read a capture with the cyclic collector's young passes spaced
(`commands._common.collector_spaced`), and leave the collector as they found it."""

from __future__ import annotations

import gc
from pathlib import Path
from typing import Any

import pytest

from proto_probe.cli import main
from proto_probe.commands import _common
from tests.helpers.captures import write_pcap
from tests.helpers.traces import clean_session


def test_the_young_threshold_is_spaced_inside_and_restored_after_even_on_an_error() -> None:
    before = gc.get_threshold()
    with _common.collector_spaced(12345):
        assert gc.get_threshold() == (12345, *before[1:])
    assert gc.get_threshold() == before
    with pytest.raises(RuntimeError), _common.collector_spaced():
        assert gc.get_threshold()[0] == _common.YOUNG_COLLECTION
        raise RuntimeError("a reader's error")
    assert gc.get_threshold() == before


def test_a_collector_turned_off_is_left_off() -> None:
    before = gc.get_threshold()
    gc.set_threshold(0, *before[1:])
    try:
        with _common.collector_spaced():
            assert gc.get_threshold()[0] == 0
        assert gc.get_threshold()[0] == 0
    finally:
        gc.set_threshold(*before)


@pytest.mark.parametrize(
    ("command", "module", "name"), [("decode", "decode", "emit"), ("check", "files", "check_files")]
)
def test_decode_and_check_read_with_the_collector_spaced(
    command: str,
    module: str,
    name: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import proto_probe.check.files as files
    import proto_probe.commands.decode as decode

    target: Any = {"decode": decode, "files": files}[module]
    real = getattr(target, name)
    seen: list[int] = []

    def spying(*args: Any, **kwargs: Any) -> Any:
        seen.append(gc.get_threshold()[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(target, name, spying)
    path = write_pcap(clean_session().records, tmp_path / "clean.pcap")
    before = gc.get_threshold()
    assert main([command, str(path)]) == 0
    assert seen == [_common.YOUNG_COLLECTION]
    assert gc.get_threshold() == before
    capsys.readouterr()
