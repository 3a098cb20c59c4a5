"""The simulated belt: an encoder that counts with time, wrapping between its limits.

The belt runs at ``speed`` mm/s; the encoder counts ``encoderResolution`` counts per mm, in the
sign of ``encoderDirection``.  Both position modes use this model: in encoder mode
(``posRecordMode`` 0) the counts are what an encoder on such a belt would show, in
constant-speed mode (1) the controller derives the same counts from the configured speed.

The count wraps between ``minEncoderVal`` and ``maxEncoderVal`` (both included), like an
int32 hardware counter with the default limits; ``circles`` counts the wraps.  The reachable
range is kept within +-2**53 so that every count is exact as a JSON double.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: counts beyond this are not exact as a JSON number (double)
EXACT_LIMIT = 2**53


@dataclass(frozen=True, slots=True)
class EncoderReading:
    value: int  #: the count shown, within [min, max]
    circles: int  #: how many times the count wrapped (negative when running backwards)


@dataclass(frozen=True, slots=True)
class Belt:
    """The encoder's motion since ``t0``: ``raw(t) = raw0 + rate * (t - t0)`` counts, unwrapped."""

    raw0: float = 0.0
    t0: float = 0.0
    rate: float = 0.0  #: counts per second
    minimum: int = -(2**31)
    maximum: int = 2**31 - 1

    @staticmethod
    def rate_of(speed: float, resolution: float, direction: int) -> float:
        rate = float(speed) * float(resolution) * (1 if direction >= 0 else -1)
        return rate if math.isfinite(rate) else 0.0

    def raw(self, now: float) -> float:
        raw = self.raw0 + self.rate * (now - self.t0)
        if not math.isfinite(raw):
            return 0.0
        return max(-EXACT_LIMIT, min(EXACT_LIMIT, raw))

    def reading(self, now: float) -> EncoderReading:
        count = math.floor(self.raw(now))
        width = self.maximum - self.minimum + 1
        if width <= 1:  # limits that leave no room: the counter sits at its minimum
            return EncoderReading(self.minimum if width == 1 else count, 0)
        circles, offset = divmod(count - self.minimum, width)
        return EncoderReading(self.minimum + offset, circles)

    def retuned(
        self, now: float, *, speed: float, resolution: float, direction: int, minimum: float, maximum: float
    ) -> Belt:
        """The same belt from ``now`` on with new parameters; the count continues where it is."""
        lo = _clamp_limit(minimum, -(2**31))
        hi = _clamp_limit(maximum, 2**31 - 1)
        return Belt(self.raw(now), now, self.rate_of(speed, resolution, direction), lo, hi)


def _clamp_limit(value: float, default: int) -> int:
    if not math.isfinite(value):
        return default
    return int(max(-EXACT_LIMIT, min(EXACT_LIMIT, math.floor(value))))
