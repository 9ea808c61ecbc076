"""ulp distance between IEEE values, and the dense accuracy sweep reported in docs/numerics.md.

Why a dedicated module: "at most 1-2 ulp from libm" is a claim the docs make and the tests check;
both must measure it the same way (ordered-integer distance of the bit patterns, so the distance
across zero and into subnormals is counted honestly).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass


def _ordered64(x: float) -> int:
    (b,) = struct.unpack("<q", struct.pack("<d", x))
    return b if b >= 0 else -(b & 0x7FFFFFFFFFFFFFFF)


def _ordered32(x: float) -> int:
    (b,) = struct.unpack("<i", struct.pack("<f", x))
    return b if b >= 0 else -(b & 0x7FFFFFFF)


def ulp_distance(a: float, b: float, bits: int = 64) -> int:
    """Number of representable values between a and b (0 = same value; NaN vs NaN = 0)."""
    if a != a or b != b:
        return 0 if (a != a and b != b) else 1 << 62
    f = _ordered64 if bits == 64 else _ordered32
    return abs(f(a) - f(b))


@dataclass(frozen=True)
class SweepResult:
    """Outcome of comparing one portable function against the platform libm."""

    name: str
    lo: float
    hi: float
    count: int
    max_ulp: int
    mismatches: int  # results that are not bit-identical
    worst_x: float


def sweep(name: str, ours: Callable[[float], float], ref: Callable[[float], float],
          xs: Iterable[float], bits: int = 64) -> SweepResult:
    """Compare ``ours`` and ``ref`` on every x; returns the worst ulp distance."""
    n = worst = mism = 0
    worst_x = math.nan
    lo, hi = math.inf, -math.inf
    for x in xs:
        n += 1
        lo, hi = min(lo, x), max(hi, x)
        d = ulp_distance(ours(x), ref(x), bits)
        if d:
            mism += 1
            if d > worst:
                worst, worst_x = d, x
    return SweepResult(name, lo, hi, n, worst, mism, worst_x)


def grid(lo: float, hi: float, n: int) -> list[float]:
    """n evenly spaced points in [lo, hi] (dense sweep of an activation-relevant range)."""
    step = (hi - lo) / (n - 1)
    return [lo + i * step for i in range(n)]
