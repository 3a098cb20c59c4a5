"""``frame_row``, the native writer of a frame's ``decode --format jsonl`` line, against the Python
path it stands in for (`record_json` written by `json_text`): for any payload, the same line or
None (left to Python); ``decode --format jsonl`` of every sample capture and recording the same
with the module and without it.

Payloads are JSON values written in the ways a controller may write them (spaces, exponents, -0,
integral floats, escapes, non-ASCII, repeated keys, deep nesting, 1e400), and arbitrary bytes."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto_probe.native import NATIVE
from proto_probe.protocol.catalog import load_profile
from proto_probe.trace.records import ConnEvent, Direction, JsonlRows, Record
from proto_probe.wire.frame import CrcMismatch, Frame, GarbageSkipped, PayloadNotJson, encode

pytestmark = pytest.mark.skipif(NATIVE is None, reason="native fast path off (not built, or PROTO_PROBE_NATIVE=0)")

PROFILE = load_profile()
REPO = Path(__file__).resolve().parents[2]
PYTHON_ROWS = JsonlRows(PROFILE)
NATIVE_ROWS = JsonlRows(PROFILE, None if NATIVE is None else NATIVE.frame_row)
#: with the writer of runs of frame records too (what ``decode --format jsonl`` uses)
BATCH_ROWS = JsonlRows(
    PROFILE, None if NATIVE is None else NATIVE.frame_row, None if NATIVE is None else NATIVE.frame_rows
)

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=12)
)
values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner, max_size=5),
    max_leaves=25,
)


def _spelled(value: Any, rnd: random.Random) -> str:
    """JSON text of ``value`` written one of several legitimate ways (spacing, exponents, escapes)."""
    ws = ["", " ", "\n\t ", "\r\n"][rnd.randrange(4)]
    if isinstance(value, dict):
        items = [f"{ws}{_spelled(k, rnd)}{ws}:{ws}{_spelled(v, rnd)}" for k, v in value.items()]
        return "{" + ",".join(items) + ws + "}"
    if isinstance(value, list):
        return "[" + ",".join(ws + _spelled(v, rnd) for v in value) + ws + "]"
    if isinstance(value, float):
        ways = [repr(value), f"{value:.17e}", f"{value:.3E}", f"{value:.6g}".replace("inf", "1e400")]
        return ways[rnd.randrange(len(ways))]
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=rnd.random() < 0.3)
    return json.dumps(value)


def _line(rows: JsonlRows, payload: bytes, t: float = 1765600000.123456, seq: int = 7) -> tuple[str, bool]:
    record = Record(seq, t, 3, Direction.S2C, Frame(0x4808, payload, 0))
    return rows.line(record)


def _same(payload: bytes) -> None:
    assert _line(NATIVE_ROWS, payload) == _line(PYTHON_ROWS, payload), payload


@settings(max_examples=600, deadline=None)
@given(value=values, rnd=st.randoms(use_true_random=False))
def test_a_json_payload_gives_the_python_line(value: Any, rnd: Any) -> None:
    _same(_spelled(value, rnd).encode())


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=60))
def test_any_bytes_give_the_python_line(data: bytes) -> None:
    _same(data)


@pytest.mark.parametrize(
    "text",
    [
        "",
        "{}",
        "[]",
        ' {"robot" : 1 , "conveyorID":-0} ',
        '{"a":1,"b":2,"a":3}',  # a repeated key: the last value at the first place (Python's dict)
        '{"v":1E400,"w":-1e400,"x":1.0,"y":1e5,"z":-0.0,"q":0.1e-320}',
        '{"s":"\\u00e9\\n\\"","t":"\u00e9\u4e2d\U0001f600","u":"\\ud83d\\ude00"}',
        '{"n":123456789012345678,"m":1234567890123456789012}',
        "[" * 200 + "]" * 200,
        "[" * 300 + "]" * 300,
        '{"k":' + ",".join(["1"] * 3) + "}",
        "NaN",
        "[1,2,]",
        '"\\x"',
        '{"' + '":1,"'.join(f"k{i}" for i in range(70)) + '":1}',
    ],
)
def test_corner_payloads_give_the_python_line(text: str) -> None:
    _same(text.encode())
    t_line = _line(NATIVE_ROWS, text.encode(), t=0.1 + 0.2)[0]
    assert t_line == _line(PYTHON_ROWS, text.encode(), t=0.1 + 0.2)[0]


def test_a_frame_the_native_writer_takes_is_written_by_it() -> None:
    """The fast path is taken (not every line left to Python): a typical reply is native's own."""
    assert NATIVE is not None
    head = ',"command":"0x4808","name":"X"'
    assert NATIVE.frame_row(1.5, 1, "s2c", head, b'{"robot":1}', 2) == (
        '{"t":1.5,"conn":1,"dir":"s2c","command":"0x4808","name":"X","payload":{"robot":1},"error":null,"seq":2}'
    )
    assert NATIVE.frame_row(1.5, 1, "s2c", head, b'{"s":"\\n"}', 2) is None


SAMPLES = sorted(p.name for p in (REPO / "captures").iterdir() if p.suffix in (".mcap", ".pcapng"))


@pytest.mark.parametrize("name", SAMPLES)
def test_decode_of_a_sample_file_is_the_same_with_the_module_and_without(name: str) -> None:
    outputs = []
    for native in ("1", "0"):
        env = {**os.environ, "PROTO_PROBE_NATIVE": native}
        proc = subprocess.run(
            [sys.executable, "-m", "proto_probe", "decode", str(REPO / "captures" / name), "--format", "jsonl"],
            capture_output=True,
            env=env,
        )
        outputs.append((proc.returncode, proc.stdout))
    assert outputs[0] == outputs[1]
    assert outputs[0][1].count(b"\n") > 10


def test_decimal_fractions_of_any_length_are_written_as_repr_writes_their_float() -> None:
    """A fraction is copied as it is only when it is already repr()'s text (at most 15 significant
    digits, no trailing zero, no exponent needed); every other one is converted: random decimals of
    1 to 17 digits with the point anywhere, both signs, against json.dumps of float()."""
    import random

    rng = random.Random(15)
    texts = ["0.0", "-0.0", "0.0001", "0.00001", "1.50", "9007199254740993.0", "0.30000000000000004", "2.675"]
    for _ in range(20_000):
        digits = "".join(rng.choice("0123456789") for _ in range(rng.randint(1, 17)))
        point = rng.randint(0, len(digits))
        whole = digits[:point].lstrip("0") or "0"
        texts.append(("-" if rng.random() < 0.3 else "") + whole + "." + (digits[point:] or "0"))
    for text in texts:
        line, ok = _line(NATIVE_ROWS, f"[{text}]".encode())
        assert ok and f'"payload":{json.dumps([float(text)], separators=(",", ":"))},' in line, text


@pytest.mark.parametrize(
    "text",
    ['{"a":-0}', '{"v":1E400,"w":-1e400}', "[0.1,72361.0,1e5,-0.0,0.00001,123456789012345678]", "[" * 256 + "]" * 256],
)
def test_the_native_writer_writes_these_itself(text: str) -> None:
    """Not left to Python: the corners above are the native writer's own lines."""
    assert NATIVE is not None
    head = f',"command":"0x4808","name":"{PROFILE.name_of(0x4808)}"'
    line = NATIVE.frame_row(1765600000.123456, 3, "s2c", head, text.encode(), 7)
    assert line is not None and line == _line(PYTHON_ROWS, text.encode())[0]


def test_deep_nesting_needs_little_stack(tmp_path: Path) -> None:
    """A hostile payload nested as deep as the check allows, in a thread with a 128 KiB stack (musl's
    default): the writer's recursion keeps no per-level key table on the C stack."""
    code = (
        "import threading\n"
        "from proto_probe.native import NATIVE\n"
        "threading.stack_size(131072)\n"
        "out = []\n"
        "def run():\n"
        "    for p in ('[' * 256 + ']' * 256, '{\"a\":' * 256 + '1' + '}' * 256):\n"
        "        out.append(NATIVE.frame_row(0.5, 1, 's2c', '', p.encode(), 1) is not None)\n"
        "t = threading.Thread(target=run); t.start(); t.join()\n"
        "print(out)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[True, True]"


@pytest.mark.parametrize("rows", [NATIVE_ROWS, BATCH_ROWS], ids=["frame_row", "frame_rows"])
def test_the_lines_read_before_a_failure_are_written(rows: JsonlRows) -> None:
    """A reader that fails part way (a damaged file): the lines of the records it gave are out."""
    from proto_probe.errors import InputError

    def records() -> Any:
        for seq in range(5):
            yield Record(seq, 1.5, 1, Direction.C2S, Frame(0x4807, b'{"robot":1,"conveyorID":1}', 0))
        raise InputError("damaged")

    written: list[str] = []
    with pytest.raises(InputError):
        rows.write(records(), written.append)
    assert "".join(written).count("\n") == 5


@pytest.mark.parametrize("with_runs", [False, True])
def test_the_lines_before_a_record_whose_own_line_fails_are_written(with_runs: bool) -> None:
    class Failing(JsonlRows):
        __slots__ = ()

        def line(self, record: Record) -> tuple[str, bool]:
            if record.seq == 2:
                raise TypeError("a record no reader makes")
            return super().line(record)

    assert NATIVE is not None
    rows = Failing(PROFILE, NATIVE.frame_row, NATIVE.frame_rows if with_runs else None)
    records = [Record(seq, 1.5, 1, Direction.C2S, Frame(0x4807, b'{"robot":1}', 0)) for seq in range(2)]
    records.append(Record(2, 1.5, 1, Direction.C2S, Frame(0x4807, b'{"s":"\\n"}', 0)))  # left to line()
    written: list[str] = []
    with pytest.raises(TypeError):
        rows.write(records, written.append)
    assert "".join(written).count("\n") == 2


@pytest.mark.parametrize(
    "record",
    [
        Record(0, float("nan"), 1, Direction.C2S, Frame(0x4807, b"{}", 0)),
        Record(0, float("inf"), 1, Direction.C2S, Frame(0x4807, b"{}", 0)),
        Record(0, 1.5, True, Direction.C2S, Frame(0x4807, b"{}", 0)),
        Record(True, 1.5, 1, Direction.C2S, Frame(0x4807, b"{}", 0)),
    ],
    ids=["nan time", "inf time", "bool conn", "bool seq"],
)
def test_odd_values_no_reader_makes_give_the_python_line(record: Record) -> None:
    python: list[str] = []
    PYTHON_ROWS.write([record], python.append)
    for rows in (NATIVE_ROWS, BATCH_ROWS):
        native: list[str] = []
        rows.write([record], native.append)
        assert native == python


_items = st.one_of(
    st.builds(
        Frame,
        st.sampled_from([0x4807, 0x4808, 0x4811, 0x1234, 0x7266]),
        st.sampled_from([b"", b"{}", b'{"robot":1,"conveyorID":1}', b'{"s":"\\n"}', b"[1,", b"\xff", b"1e400"])
        | st.binary(max_size=12),
        st.integers(0, 1000),
    ),
    st.just(PayloadNotJson(0, encode(0x4808, b"[1,"), "JSON text", "cut", 0x4808)),
    st.just(CrcMismatch(5, encode(0x4808, b"{}")[:-1] + b"\x00", "CRC 0x1", "0x2")),
    st.just(GarbageSkipped(0, b"xyz", "sync 4E66", "xyz")),
    st.just(ConnEvent("open", "SYN")),
)


@st.composite
def _records(draw: st.DrawFn) -> list[Record]:
    out = []
    for seq, item in enumerate(draw(st.lists(_items, max_size=40))):
        d = None if isinstance(item, ConnEvent) and draw(st.booleans()) else draw(st.sampled_from(list(Direction)))
        t = draw(st.sampled_from([1765600000.25, 0.1 + 0.2, 3.0])) if draw(st.integers(0, 9)) else 5  # an int: rare
        conn = draw(st.sampled_from([1, 2, 2**70])) if draw(st.integers(0, 9)) else 1
        out.append(Record(seq if draw(st.integers(0, 19)) else 2**64 + seq, t, conn, d, item))
    return out


@settings(max_examples=300, deadline=None)
@given(records=_records(), batch=st.integers(1, 7))
def test_runs_of_records_give_the_python_lines(records: list[Record], batch: int) -> None:
    """``frame_rows`` over runs of frames, errors, events, odd times and numbers: the lines and the
    verdict the Python path gives, in any batching."""
    python: list[str] = []
    native: list[str] = []
    clean = JsonlRows(PROFILE).write(records, python.append)
    assert (
        JsonlRows(PROFILE, BATCH_ROWS._frame_row, BATCH_ROWS._frame_rows).write(records, native.append, batch) == clean
    )
    assert "".join(native) == "".join(python)


def test_the_run_writer_stops_at_the_first_record_it_leaves() -> None:
    """It can fail: frame_rows writes the run itself and stops where Python must write one."""
    assert NATIVE is not None
    frame = Frame(0x4808, b'{"robot":1}', 0)
    records = [Record(i, 1.5, 1, Direction.S2C, frame) for i in range(3)]
    records.insert(2, Record(9, 1.5, 1, Direction.S2C, Frame(0x4808, b'{"s":"\\n"}', 0)))
    heads = {0x4808: ',"command":"0x4808","name":"X"'}
    dirs = tuple((d, d.value) for d in Direction)
    end, text = NATIVE.frame_rows(records, 0, Record, Frame, dirs, heads)
    row = '{"t":1.5,"conn":1,"dir":"s2c","command":"0x4808","name":"X","payload":{"robot":1},"error":null,"seq":%d}\n'
    assert (end, text) == (2, row % 0 + row % 1)
    assert NATIVE.frame_rows(records, 3, Record, Frame, dirs, heads) == (4, row % 2)
    assert NATIVE.frame_rows(records, 0, Record, Frame, dirs, {}) == (0, "")  # a command without its head
    assert NATIVE.frame_rows(records, 0, Record, Frame, dirs[:1], heads) == (0, "")  # a direction not given
    with pytest.raises(TypeError):
        NATIVE.frame_rows(records, 0, Frame, Frame, dirs, heads)
    with pytest.raises(TypeError):
        NATIVE.frame_rows(records, 0, Record, Frame, ((Direction.C2S,),), heads)


def test_a_time_that_is_not_a_float_is_left_to_python() -> None:
    record = Record(0, 5, 1, Direction.C2S, Frame(0x4807, b"{}", 0))  # an int time: no source makes one
    assert NATIVE_ROWS.line(record) == PYTHON_ROWS.line(record)
    assert NATIVE_ROWS.line(record)[0].startswith('{"t":5,')
