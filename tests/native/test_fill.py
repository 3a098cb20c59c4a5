"""``fill``, the native maker of slotted instances: for the classes it makes (records, frames, messages,
answered requests) the same object its constructor makes (equal, hashed alike, still frozen), every
value referenced once more and released with it; any other class refused with a TypeError."""

from __future__ import annotations

import dataclasses
import gc
import sys
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from proto_probe.native import NATIVE
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.messages import Message
from proto_probe.trace.pairing import Answered, Pending
from proto_probe.trace.records import ConnEvent, Direction, Record
from proto_probe.wire.frame import Frame, GarbageSkipped

pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")

PROFILE = load_profile()
_values = st.one_of(st.none(), st.integers(), st.floats(allow_nan=False), st.binary(max_size=8), st.text(max_size=4))


def _fill(cls: Any, *values: object) -> Any:
    assert NATIVE is not None
    return NATIVE.fill(cls, *values)


@given(st.integers(0, 0xFFFF), st.binary(max_size=64), st.integers(-1, 2**40), st.floats(allow_nan=False))
def test_records_and_frames_are_those_their_constructors_make(command: int, data: bytes, offset: int, t: float) -> None:
    frame = _fill(Frame, command, data, offset)
    assert frame == Frame(command, data, offset) and hash(frame) == hash(Frame(command, data, offset))
    assert (frame.command, frame.payload, frame.offset, frame.raw) == (command, data, offset, Frame(command, data).raw)
    for direction in (Direction.C2S, Direction.S2C, None):
        record = _fill(Record, 3, t, 2, direction, frame)
        assert record == Record(3, t, 2, direction, frame) and hash(record) == hash(Record(3, t, 2, direction, frame))
        assert repr(record) == repr(Record(3, t, 2, direction, frame))
    with pytest.raises(dataclasses.FrozenInstanceError):
        record.seq = 4
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.payload = b""


@given(_values, _values, st.booleans())
def test_messages_and_answered_requests_are_as_constructed(payload: Any, other: Any, doubt: bool) -> None:
    record = Record(1, 0.5, 1, Direction.C2S, Frame(0x4807, b"{}"))
    spec = PROFILE.messages[0x4807]
    fields = (record, 0x4807, spec, payload, (), None, ())
    msg = _fill(Message, *fields)
    assert msg == Message(*fields) and msg.valid == Message(*fields).valid and msg.seq == 1
    reply = _fill(Message, record, 0x4808, PROFILE.messages[0x4808], other, (), None, ())
    answered = _fill(Answered, msg, reply, 0.25, doubt)
    assert answered == Answered(msg, reply, 0.25, doubt) and repr(answered) == repr(Answered(msg, reply, 0.25, doubt))
    with pytest.raises(dataclasses.FrozenInstanceError):
        answered.delay = 0.0


def test_each_value_is_referenced_once_more_and_released_with_the_object() -> None:
    payload = b"unique payload bytes " * 3
    item = object()
    before = sys.getrefcount(payload), sys.getrefcount(item)
    made = [_fill(Record, 1, 2.0, 3, None, item) for _ in range(1000)]
    made += [_fill(Frame, 1, payload, 0) for _ in range(1000)]
    assert (sys.getrefcount(payload), sys.getrefcount(item)) == (before[0] + 1000, before[1] + 1000)
    del made
    gc.collect()
    assert (sys.getrefcount(payload), sys.getrefcount(item)) == before


class _Plain:
    pass


class _WithDict:
    __slots__ = ("__dict__", "a")


class _WithWeakref:
    __slots__ = ("__weakref__", "a")


@dataclasses.dataclass(slots=True)
class _Base:
    a: int


@dataclasses.dataclass(slots=True)
class _Derived(_Base):
    b: int


@pytest.mark.parametrize(
    ("cls", "values", "says"),
    [
        (_Plain, (), "object slots only"),
        (_WithDict, (1,), "object slots only"),
        (_WithWeakref, (1,), "object slots only"),
        (_Derived, (1, 2), "object slots only"),  # inherited slots would be left empty
        (GarbageSkipped, (0, b"", 1), "object slots only"),
        (int, (1,), "object slots only"),
        (Frame, (1, b""), "has 3 slots, got 2 values"),
        (Record, (1, 2.0, 3, None, None, None), "has 5 slots, got 6 values"),
    ],
)
def test_a_class_it_cannot_fill_whole_is_refused(cls: type, values: tuple[object, ...], says: str) -> None:
    with pytest.raises(TypeError, match=says):
        _fill(cls, *values)


def test_not_a_class_is_refused() -> None:
    assert NATIVE is not None
    with pytest.raises(TypeError, match="cls must be a class"):
        NATIVE.fill(3)
    with pytest.raises(TypeError, match="cls must be a class"):
        NATIVE.fill()


def test_a_pending_request_is_the_one_its_constructor_makes_and_stays_mutable() -> None:
    """The session fills `Pending` in its slots' order (`Session.sent`): the names here are that order."""
    assert Pending.__slots__ == ("deadline", "doubt", "expects", "gap", "optional", "request", "resolved")
    record = Record(1, 0.5, 1, Direction.C2S, Frame(0x4807, b"{}"))
    msg = Message(record, 0x4807, PROFILE.messages[0x4807], {}, (), None, ())
    made = _fill(Pending, 3.5, None, (0x4808,), False, True, msg, False)
    built = Pending(msg, (0x4808,), 3.5, True)
    assert {n: getattr(made, n) for n in Pending.__slots__} == {n: getattr(built, n) for n in Pending.__slots__}
    made.resolved = True
    assert made.resolved


def test_connection_events_are_filled_too() -> None:
    event = _fill(ConnEvent, "gap", "", 12)
    assert event == ConnEvent("gap", "", 12) and hash(event) == hash(ConnEvent("gap", "", 12))


def test_the_classes_filled_list_their_slots_in_their_fields_order() -> None:
    """``fill`` takes the values in ``__slots__`` order, the callers in the constructor's: the same here."""
    for cls in (Record, Frame, Message, Answered, ConnEvent):
        assert cls.__slots__ == tuple(f.name for f in dataclasses.fields(cls)), cls


class _Big:
    __slots__ = tuple("abcdefghijklmnopqrstuvwxyz")


class _Small:
    __slots__ = ("a",)


class _Twice:
    __slots__ = ("a", "b")


class _Meta(type):
    def __eq__(cls, other: object) -> bool:
        return isinstance(other, _Meta)

    def __hash__(cls) -> int:
        return 1


class _BigAlike(metaclass=_Meta):
    __slots__ = tuple("abcdefghijklmnopqrstuvwxyz")


class _SmallAlike(metaclass=_Meta):
    __slots__ = ("A",)


def test_a_slot_that_is_not_the_class_own_storage_is_refused() -> None:
    """A name re-pointed at another class's member (an offset beyond the instance) or at another slot of
    the same class (two values in one slot) is refused, not written."""
    _Small.a = _Big.__dict__["z"]  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="not one of its own object slots"):
        _fill(_Small, object())
    _Twice.a = _Twice.__dict__["b"]  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="not one of its own object slots"):
        _fill(_Twice, object(), object())


def test_classes_equal_by_their_metaclass_do_not_share_a_layout() -> None:
    assert _fill(_BigAlike, *range(26)).z == 25
    with pytest.raises(TypeError, match="has 1 slots, got 26 values"):
        _fill(_SmallAlike, *range(26))
    assert _fill(_SmallAlike, 7).A == 7
