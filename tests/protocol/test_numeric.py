"""The one numeric comparison policy (proto_probe.protocol.numeric): properties over huge and tiny
magnitudes, integral floats, both degree formulas and NaN, each with a mutation the policy
must catch; then STATE-DEG-RAD and PAIR-ECHO through the real rule engine."""

from __future__ import annotations

import copy
import json
import math
import sys
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from proto_probe.protocol.numeric import (
    EXACT,
    MODULO_LIMIT,
    Difference,
    FieldPath,
    Tolerance,
    as_int,
    degrees_agree,
    differences,
    dotted,
    format_path,
    member,
    parse_path,
    render,
    replaced,
    same,
    summarize,
    tolerance,
    value_at,
    without_paths,
)
from proto_probe.sim.faults import FaultSet
from proto_probe.sim.reply import Reply
from proto_probe.trace.messages import identity
from tests.helpers.traces import Trace, found, ident, payload

TOL = Tolerance(1e-6, 1e-6)  #: profile.yaml parameters.tolerance
ANGLE, REL = 0.01, 1e-6  #: rules.yaml STATE-DEG-RAD angle_deg and rel

finite = st.floats(allow_nan=False, allow_infinity=False)
any_float = st.floats()
exact_ints = st.integers(-(2**53), 2**53)
json_values = st.recursive(
    st.none() | st.booleans() | exact_ints | finite | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner, max_size=4),
    max_leaves=20,
)


def floatify(value: Any) -> Any:
    """Every integer of ``value`` spelled as a float (as a controller writing ``1.0`` would)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return float(value)
    if isinstance(value, list):
        return [floatify(v) for v in value]
    if isinstance(value, dict):
        return {k: floatify(v) for k, v in value.items()}
    return value


def beyond(a: float, tol: Tolerance) -> float:
    """A value ``tol`` cannot call equal to ``a`` (overflowing to inf at the top: still different)."""
    return a + math.copysign(10 * max(tol.abs, tol.rel * abs(a)), a if a else 1.0)


# -- stored numbers ---------------------------------------------------------------------------


@given(finite, st.floats(-0.4, 0.4))
def test_numbers_within_the_relative_tolerance_are_equal_at_any_magnitude(a: float, r: float) -> None:
    b = a * (1 - abs(r) * TOL.rel)  # towards zero: never overflows
    assert TOL.close(a, b) and TOL.close(b, a)
    assert differences({"v": [a]}, {"v": [b]}, TOL) == []


@given(finite)
def test_a_change_beyond_the_tolerance_is_a_difference_at_any_magnitude(a: float) -> None:
    b = beyond(a, TOL)
    assert not TOL.close(a, b)
    assert differences({"p": {"v": a}}, {"p": {"v": b}}, TOL) == [Difference(("p", "v"), a, b)]


@given(st.floats(min_value=1e-308, max_value=1e-290), st.floats(-0.4, 0.4))
def test_tiny_magnitudes_compare_relatively_without_an_absolute_floor(a: float, r: float) -> None:
    tol = Tolerance(0.0, 1e-6)
    assert tol.close(a, a * (1 + r * 1e-6))
    assert not tol.close(a, a * 2) and not tol.close(a, -a)
    assert TOL.close(a, 2 * a)  # with the profile's absolute floor, 1e-300 and 2e-300 are both ~0


def test_infinities_and_huge_integers() -> None:
    inf = math.inf
    assert TOL.close(inf, inf) and TOL.close(-inf, -inf)
    assert not TOL.close(inf, -inf) and not TOL.close(inf, sys.float_info.max) and not TOL.close(1e308, inf)
    assert not TOL.close(1.7e308, -1.7e308)  # the difference overflows: still a difference
    assert TOL.close(10**400, 10**400 + 1) and not TOL.close(10**400, 10**401)
    assert not TOL.close(10**400, inf) and not TOL.close(2**1100, 1e308)
    assert not EXACT.close(2**60, 2**60 + 1) and EXACT.close(2**60, float(2**60))
    assert TOL.close(2**1024 - 1, sys.float_info.max)  # beyond the doubles, exact arithmetic


@given(st.one_of(any_float, st.integers()), st.one_of(any_float, st.integers()))
def test_nan_and_anything_never_raise(a: Any, b: Any) -> None:
    assert TOL.close(a, b) in (True, False)
    assert same([a], [b], TOL) in (True, False)
    differences({"a": a, "l": [a]}, {"a": b, "l": [b]}, TOL)
    render(a)
    summarize(differences([a], [b], TOL))
    if isinstance(a, float) and isinstance(b, float):
        assert degrees_agree(a, b, ANGLE, REL) in (True, False)


def test_nan_equals_only_nan() -> None:
    nan = math.nan
    assert TOL.close(nan, nan) and not TOL.close(nan, 0.0) and not TOL.close(1, nan)
    assert differences([nan], [1.0], TOL) == [Difference((0,), nan, 1.0)]


# -- JSON equality -----------------------------------------------------------------------------


@given(json_values)
def test_integral_floats_equal_integers_everywhere(value: Any) -> None:
    spelled = floatify(value)
    assert same(value, spelled) and same(spelled, value)
    assert differences(value, spelled, EXACT) == [] and differences(spelled, value, EXACT) == []
    assert member(spelled, [value]) and member(value, ["other", spelled])


@given(exact_ints)
def test_an_integer_and_its_float_are_one_enum_member(n: int) -> None:
    assert member(float(n), [n]) and member(n, [float(n)])
    assert not member(n + 0.5, [n]) or abs(n) >= 2**52  # beyond 2**52 doubles have no halves
    assert differences({"a": {"b": [n]}}, {"a": {"b": [float(n)]}}, EXACT) == []
    assert differences({"a": {"b": [n]}}, {"a": {"b": [n + 1]}}, EXACT) == [Difference(("a", "b", 0), n, n + 1)]


def test_a_bool_is_never_a_number() -> None:
    assert not same(True, 1) and not same(1.0, True) and not same(False, 0)
    assert not member(True, [1, 2]) and not member(1, [True]) and member(True, [1, True])
    assert as_int(True) is None and as_int(False) is None


@pytest.mark.parametrize(
    ("expected", "actual", "diffs"),
    [
        ({"a": 1}, {}, []),  # a missing field is the schema rules' finding
        ({"a": [1, 2, 3]}, {"a": [1, 2]}, []),  # so is a missing entry
        ({"a": True}, {"a": 1}, []),  # and a value of another type
        ({"a": {"b": 1}}, {"a": [1]}, []),
        ({"a": "x"}, {"a": "y"}, [(("a",), "x", "y")]),
        ({"a": None}, {"a": None}, []),
        ({"a": [1, 2]}, {"a": [1, 2, None]}, []),  # a longer list: 0x483C's 7th entry
        ({"p": {2: {1: 5.0}}}, {"p": [[0], [0], [0, 6, 0]]}, [(("p", 2, 1), 5.0, 6)]),
        ({"e": [8, 0]}, {"e": [8.0, 0.0]}, []),
    ],
)
def test_a_state_comparison_judges_what_both_sides_have(expected: Any, actual: Any, diffs: list[Any]) -> None:
    assert differences(expected, actual, TOL) == [Difference(*d) for d in diffs]


# -- identifiers -------------------------------------------------------------------------------


def test_integral_floats_are_identifiers() -> None:
    assert as_int(1.0) == 1 and as_int(-3) == -3 and as_int(2**70) == 2**70
    assert as_int(1.5) is None and as_int(math.inf) is None and as_int(math.nan) is None and as_int("1") is None
    assert identity({"robot": 1.0, "conveyorID": 2.0}) == (1, 2)
    assert identity({"robot": True, "conveyorID": 2}) is None
    assert identity({"robot": 1, "dstConveyorID": 3.0}, "dstConveyorID") == (1, 3)


# -- radians and degrees -----------------------------------------------------------------------


# -- field paths --------------------------------------------------------------------------------

DOC: dict[str, Any] = {"pos": [1, {"x": None}], "conveyor": {"encoderValue": 7, "speed": 1.5}}


@pytest.mark.parametrize(
    ("text", "path", "shown"),
    [
        ("conveyor.encoderValue", ("conveyor", "encoderValue"), "conveyor.encoderValue"),
        ("pos.1.x", ("pos", 1, "x"), "pos[1].x"),
    ],
)
def test_a_path_reads_as_data_spells_it_and_shows_as_a_difference_does(text: str, path: Any, shown: str) -> None:
    assert parse_path(text) == path and dotted(path) == text and format_path(path) == shown


def test_values_are_found_replaced_and_masked_by_path_without_touching_the_document() -> None:
    before = copy.deepcopy(DOC)
    assert value_at(DOC, ("pos", 1, "x"), "absent") is None  # None is a value
    absent: list[FieldPath] = [("pos", 2), ("pos", "1"), ("conveyor", 0), ("nope",)]
    assert [value_at(DOC, p, "absent") for p in absent] == ["absent"] * 4
    assert replaced(DOC, ("pos", 1, "x"), 3) == {**DOC, "pos": [1, {"x": 3}]}
    assert replaced(DOC, ("track", "a"), 3) == {**DOC, "track": {"a": 3}}  # objects missing on the way are made
    assert replaced(None, ("a",), 1) == {"a": 1}
    assert without_paths(DOC, [("conveyor", "encoderValue"), ("conveyor", "speed"), ("nope", "x")]) == {
        "pos": DOC["pos"],
        "conveyor": {},
    }
    assert before == DOC


@given(finite)
def test_both_degree_formulas_agree_with_any_radian_value(rad: float) -> None:
    """Including radians whose degrees overflow: x * 180 / pi beyond ~1e306 rad, math.degrees beyond ~3e306."""
    assert degrees_agree(rad, math.degrees(rad), ANGLE, REL)
    assert degrees_agree(rad, rad * 180 / math.pi, ANGLE, REL)
    assert degrees_agree(rad, rad * (180 / math.pi), ANGLE, REL)


def test_a_degree_twin_that_overflowed_agrees() -> None:
    assert degrees_agree(-1.5e308, -math.inf, ANGLE, REL)
    assert degrees_agree(2e306, math.inf, ANGLE, REL)  # x * 180 / pi overflows, math.degrees does not
    assert degrees_agree(2e306, math.degrees(2e306), ANGLE, REL)
    assert degrees_agree(1e307, sys.float_info.max, ANGLE, REL)  # a controller saturating instead
    assert not degrees_agree(-1.5e308, math.inf, ANGLE, REL)  # the wrong sign
    assert not degrees_agree(1e300, math.inf, ANGLE, REL)  # 5.7e301 degrees is a finite double
    assert not degrees_agree(1.0, math.inf, ANGLE, REL) and degrees_agree(math.inf, math.inf, ANGLE, REL)


@given(st.floats(-170.0, 170.0), st.integers(-1000, 1000))
def test_small_angles_agree_modulo_360(rad: float, turns: int) -> None:
    deg = math.degrees(rad) + 360.0 * turns
    assert degrees_agree(rad, deg, ANGLE, REL)
    assert degrees_agree(rad, deg + ANGLE / 2, ANGLE, REL)
    assert not degrees_agree(rad, deg + 1.0, ANGLE, REL)  # the sim's deg-mismatch fault: 1 degree off
    assert not degrees_agree(rad, deg + 3 * ANGLE, ANGLE, REL)


@given(st.floats(MODULO_LIMIT * 10, 1e300), st.booleans())
def test_huge_angles_compare_relatively(deg: float, negative: bool) -> None:
    deg = -deg if negative else deg
    rad = math.radians(deg)
    assert degrees_agree(rad, math.degrees(rad), ANGLE, REL)
    assert not degrees_agree(rad, math.degrees(rad) * (1 + 10 * REL), ANGLE, REL)
    assert not degrees_agree(rad, -math.degrees(rad), ANGLE, REL)


# -- rendering ---------------------------------------------------------------------------------


@given(finite)
def test_rendered_floats_round_trip(x: float) -> None:
    assert json.loads(render(x)) == x and float(render(x)) == x


def test_values_render_as_json_spells_them() -> None:
    assert [render(v) for v in (True, False, None, 'a"b', 2.5, [1, 2.0], {"k": "v"})] == [
        "true",
        "false",
        "null",
        '"a\\"b"',
        "2.5",
        "[1, 2.0]",
        '{"k": "v"}',
    ]
    assert render(-8.250810000000001e254) == "-8.250810000000001e+254"
    assert render(10**5000).startswith("an integer of") and render(-math.inf) == "-Infinity"
    assert str(Difference(("pos", 3), 1.0000001, 1.0000002)) == "pos[3]: expected 1.0000001, got 1.0000002"


def test_tolerance_data() -> None:
    assert tolerance({"abs": 0.5}) == Tolerance(0.5, 1e-6) and tolerance(None) == Tolerance()
    for bad in ({"abs": -1}, {"tol": 1}, [1]):
        with pytest.raises(ValueError):
            tolerance(bad)


# -- through the rule engine -------------------------------------------------------------------


def _raw(body: dict[str, Any]) -> bytes:
    """JSON as the sim writes it: an infinity as 1e+9999 (JSON has no Infinity)."""
    text = json.dumps(body, separators=(",", ":"))
    return text.replace("-Infinity", "-1e+9999").replace("Infinity", "1e+9999").encode()


def _huge_twins_trace(deg_of: Any) -> Trace:
    tr = Trace()
    tr.request(0x483B, ident())
    wait = payload(0x483C)
    wait["pos"][3:6] = [-1.44004e253, 3.3e200, -1.5e308]
    wait["posDeg"][3:6] = [deg_of(v) for v in wait["pos"][3:6]]
    tr.reply(0x483C, _raw(wait))
    tr.request(0x4816, ident())
    sensor = payload(0x4817)
    sensor["sensorPos"].update(A=-1.44004e253, B=7.1e-300, C=2e306)
    sensor["sensorPosDeg"].update({k: deg_of(sensor["sensorPos"][k]) for k in "ABC"})
    tr.reply(0x4817, _raw(sensor))
    return tr


@pytest.mark.parametrize("deg_of", [math.degrees, lambda x: x * 180 / math.pi], ids=["math.degrees", "x*180/pi"])
def test_huge_radians_with_either_degree_formula_give_no_finding(deg_of: Any) -> None:
    findings, engine = _huge_twins_trace(deg_of).run()
    assert findings == [], [str(f) for f in findings]
    assert engine.coverage.rules["STATE-DEG-RAD"]["checked"] == 2


def test_huge_twins_that_disagree_are_found_and_shown_with_every_digit() -> None:
    findings = _huge_twins_trace(lambda x: math.degrees(x) * (1 + 1e-4)).check()
    assert found(findings) == {("STATE-DEG-RAD", "0x483C"), ("STATE-DEG-RAD", "0x4817")}
    f = next(f for f in findings if f.command == "0x483C")
    assert "posDeg[3] is -8.25164e+254 deg" not in f.message
    shown = f.message.split("posDeg[3] is ")[1].split(" deg")[0]
    assert float(shown) == math.degrees(-1.44004e253) * (1 + 1e-4)


def test_the_sims_deg_mismatch_fault_is_still_caught() -> None:
    tr = Trace()
    tr.request(0x480E, ident())
    (faulty,) = FaultSet(["deg-mismatch"]).alter(0x480E, [Reply(0x480F, payload(0x480F))])
    tr.reply(0x480F, faulty.payload)
    assert found(tr.check()) == {("STATE-DEG-RAD", "0x480F")}


@pytest.mark.parametrize(("echo", "expected"), [(1.0, set()), (2.0, {("PAIR-ECHO", "0x4817")})])
def test_identifiers_spelled_as_floats_are_echoes(echo: float, expected: set[Any]) -> None:
    tr = Trace()
    tr.request(0x4816, ident())
    tr.reply(0x4817, payload(0x4817, robot=1.0, conveyorID=echo))
    assert found(tr.check()) == expected


@pytest.mark.parametrize(("kind", "expected"), [(1.0, set()), (0.0, {("WF-SENSOR-IDENT", "0x481A")})])
def test_a_setting_spelled_as_a_float_is_its_integer(kind: float, expected: set[Any]) -> None:
    tr = Trace()
    params = payload(0x4804, robot=1.0, conveyorID=1.0)
    params["identification"]["type"] = kind
    tr.request(0x4804, params)
    tr.request(0x481A, ident())
    tr.reply(0x4819)
    assert found(tr.check()) == expected
