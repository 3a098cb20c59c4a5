"""`new_record` makes the Record its constructor makes (equal, hashed alike, still frozen)."""

from __future__ import annotations

import dataclasses

import pytest

from proto_probe.trace.records import ConnEvent, Direction, Record, new_record
from proto_probe.wire.frame import Frame


@pytest.mark.parametrize(
    "args",
    [(0, 0.0, 1, None, ConnEvent("open", "a -> b")), (7, 1765600000.25, 3, Direction.S2C, Frame(0x4808, b"{}", 12))],
)
def test_new_record_is_the_constructors_record(args: tuple[object, ...]) -> None:
    made, built = new_record(*args), Record(*args)  # type: ignore[arg-type]
    assert made == built and hash(made) == hash(built) and repr(made) == repr(built)
    assert type(made) is Record and made.command == built.command
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.seq = 1  # type: ignore[misc]
