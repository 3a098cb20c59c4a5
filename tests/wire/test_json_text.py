"""`json_text` writes what ``json.dumps`` writes with its arguments, by the C encoder called directly."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto_probe.wire.frame import json_text

values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=20,
)


def _dumps(value: Any, allow_nan: bool) -> str:
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=allow_nan)


@settings(max_examples=100, deadline=None)
@given(value=values)
def test_json_text_is_json_dumps(value: Any) -> None:
    assert json_text(value, nan="write") == _dumps(value, True)
    try:
        expected: str | None = _dumps(value, False)
    except ValueError:
        expected = None
    if expected is None:
        with pytest.raises(ValueError):
            json_text(value, nan="reject")
    else:
        assert json_text(value, nan="reject") == expected


def test_json_text_refuses_what_json_dumps_refuses() -> None:
    with pytest.raises(ValueError, match="Out of range float"):
        json_text({"x": [math.inf]}, nan="reject")
    with pytest.raises(TypeError, match="not JSON serializable"):
        json_text({"x": {1, 2}}, nan="write")
    loop: list[Any] = []
    loop.append(loop)
    with pytest.raises(ValueError, match="Circular reference"):
        json_text(loop, nan="write")
    assert json_text("é\n", nan="write") == '"é\\n"'
