"""Legitimate readings of the spec the sim can take instead of its own: ``proto-probe sim --vary``.

A variation is not a fault.  The spec leaves these choices open (how replies are formatted,
the order of keys, how a number is spelled, undocumented extra reply fields, how fast replies
come, what a controller does with input it cannot meaningfully hold or with a set that carries
only some fields, which of the two standard radian/degree conversions it uses), so a conformant
controller may take either side, and a checker must accept both: `tests/sim/test_variations.py`
runs certify and check against every variation in `VARIATIONS` and expects no error finding.

`Variation` is the frozen record of the switches of one sim; `VARIATIONS` is the registry the
CLI (``--vary NAME[=VALUE]``, ``--list-variations``) and the tests iterate.  Pure.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from ..errors import UsageError

PartialSets = Literal["store", "reject"]
Degrees = Literal["math", "ratio"]


@dataclass(frozen=True, slots=True)
class Variation:
    """The variations switched on for one sim; the defaults are the sim's own reading."""

    pretty: bool = False  #: replies indented, with a trailing newline (counted in the frame length)
    key_order: bool = False  #: reply keys in reverse order, at every level
    float_ints: bool = False  #: integral numbers written as floats (``1.0``), echoes and enums too
    extra_field: bool = False  #: an undocumented top-level field in every reply
    latency: float = 0.0  #: every reply sent this many seconds late, in order
    ignore_outside_domain: bool = False  #: requests outside the domain of valid input ignored
    partial_sets: PartialSets = "store"  #: a set carrying only some documented fields: stored or ignored
    degrees: Degrees = "math"  #: the degree twins by math.degrees(x) or by x * 180 / pi

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise UsageError(f"latency must be a finite number of seconds >= 0, got {self.latency!r}")
        if self.partial_sets not in ("store", "reject"):
            raise UsageError(f"partial-sets must be store or reject, got {self.partial_sets!r}")
        if self.degrees not in ("math", "ratio"):
            raise UsageError(f"degrees must be math or ratio, got {self.degrees!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """The variations that differ from the sim's own reading, as ``--vary`` spells them."""
        return tuple(spec.spelled(self) for spec in VARIATIONS if spec.active(self))

    def to_degrees(self, radians: float) -> float:
        """The degree twin of an angle, by the formula this controller uses."""
        if self.degrees == "ratio":
            return radians * 180.0 / math.pi
        return math.degrees(radians)


@dataclass(frozen=True, slots=True)
class VariationSpec:
    """One switch of the registry: its ``--vary`` name, the `Variation` field, its values."""

    name: str
    field: str
    description: str
    #: the values ``NAME=VALUE`` accepts (None: a number of seconds; () a flag without value)
    choices: tuple[str, ...] | None = ()
    #: the value a bare ``--vary NAME`` means, and the value the tests switch on
    switched: str = ""

    def value(self, text: str | None) -> object:
        """The field value of ``--vary NAME`` / ``--vary NAME=TEXT``; UsageError when bad."""
        if self.choices == ():
            if text is not None:
                raise UsageError(f"--vary {self.name} takes no value, got {self.name}={text}")
            return True
        if text is None:
            if not self.switched:
                raise UsageError(f"--vary {self.name} needs a value: {self.name}={self.hint}")
            text = self.switched
        if self.choices is None:
            try:
                return float(text)
            except ValueError:
                raise UsageError(f"--vary {self.name}={text}: not a number of seconds") from None
        if text not in self.choices:
            raise UsageError(f"--vary {self.name}={text}: expected one of {', '.join(self.choices)}")
        return text

    @property
    def hint(self) -> str:
        return "S" if self.choices is None else "|".join(self.choices or ())

    def active(self, variation: Variation) -> bool:
        return bool(getattr(variation, self.field) != getattr(DEFAULT, self.field))

    def spelled(self, variation: Variation) -> str:
        value = getattr(variation, self.field)
        if self.choices == ():
            return self.name
        return f"{self.name}={value:g}" if isinstance(value, float) else f"{self.name}={value}"


VARIATIONS: tuple[VariationSpec, ...] = (
    VariationSpec("pretty", "pretty", "replies pretty-printed (indent 2) with a trailing newline"),
    VariationSpec("key-order", "key_order", "reply keys in reverse order, at every level"),
    VariationSpec(
        "float-ints", "float_ints", "integral numbers written as floats (1.0), robot/conveyorID and enums too"
    ),
    VariationSpec("extra-field", "extra_field", "an undocumented top-level field in every reply"),
    VariationSpec("latency", "latency", "every reply sent S seconds late, in order", None, "0.3"),
    VariationSpec(
        "ignore-outside-domain",
        "ignore_outside_domain",
        "requests with values outside the domain of valid input ignored (no reply, no state change)",
    ),
    VariationSpec(
        "partial-sets",
        "partial_sets",
        "a set carrying only some documented fields: store them (default) or reject the set as a whole",
        ("store", "reject"),
        "reject",
    ),
    VariationSpec(
        "degrees", "degrees", "degree twins by math.degrees (default) or x*180/pi", ("math", "ratio"), "ratio"
    ),
)

BY_NAME: dict[str, VariationSpec] = {v.name: v for v in VARIATIONS}
DEFAULT = Variation()


def variation_line(spec: VariationSpec) -> str:
    """The ``--list-variations`` line of one variation."""
    usage = spec.name if spec.choices == () else f"{spec.name}={spec.hint}"
    return f"{usage:<28} {spec.description}"


def parse_variations(items: Iterable[str]) -> Variation:
    """The `Variation` of ``--vary`` arguments (``NAME`` or ``NAME=VALUE``); UsageError when bad."""
    changes: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition("=")
        spec = BY_NAME.get(name.strip())
        if spec is None:
            raise UsageError(f"unknown variation {name!r}: known variations are {', '.join(BY_NAME)}")
        changes[spec.field] = spec.value(text.strip() if sep else None)
    return dataclasses.replace(DEFAULT, **changes)  # type: ignore[arg-type]
