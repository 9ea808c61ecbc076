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


def accuracy_table(points: int = 1_000_001, points32: int = 200_001, seed: int = 11) -> list[SweepResult]:
    """The dense sweep of docs/numerics.md: portable math vs the host libm (``python -m codegen.numerics.ulp``)."""
    import ctypes
    import ctypes.util
    import random

    import numpy as np

    from codegen.numerics import portable_math as pm
    from codegen.numerics import portable_math32 as pm32

    rng = random.Random(seed)
    n = points
    rows = [
        sweep("exp", pm.exp, math.exp, grid(-60, 60, n)),
        sweep("exp (elu/selu tail)", pm.exp, math.exp, grid(-745, 0, n // 4)),
        sweep("tanh", pm.tanh, math.tanh, grid(-60, 60, n)),
        sweep("tanh", pm.tanh, math.tanh, grid(-3, 3, n)),
        sweep("sin", pm.sin, math.sin, grid(-60, 60, n)),
        sweep("log (log activation)", pm.log, math.log, [10 ** rng.uniform(-7, 300) for _ in range(n // 2)]),
        sweep("log (softplus, 1+e^z)", pm.log, math.log, [1.0 + math.exp(z) for z in grid(-60, 60, n // 2)]),
        sweep("cube", pm.cube, lambda x: x ** 3, grid(-1000, 1000, n // 2)),
    ]
    lib = ctypes.CDLL(ctypes.util.find_library("m"))

    def libm32(name: str) -> Callable[[float], float]:
        f = getattr(lib, name)
        f.restype = ctypes.c_float
        f.argtypes = [ctypes.c_float]
        return lambda x: f(float(x))

    g32 = [np.float32(x) for x in grid(-60, 60, points32)]
    rows += [
        sweep("expf", pm32.exp, libm32("expf"), g32, bits=32),
        sweep("tanhf", pm32.tanh, libm32("tanhf"), g32, bits=32),
        sweep("sinf", pm32.sin, libm32("sinf"), g32, bits=32),
        sweep("logf", pm32.log, libm32("logf"), [np.float32(10 ** rng.uniform(-7, 38)) for _ in range(points32)],
              bits=32),
    ]
    return rows


if __name__ == "__main__":
    print("| function | range | points | max ulp vs libm | results not bit-identical |")
    print("| --- | --- | ---: | ---: | ---: |")
    for r in accuracy_table():
        print(f"| {r.name} | [{r.lo:.4g}, {r.hi:.4g}] | {r.count} | {r.max_ulp} | {100 * r.mismatches / r.count:.2f}% |")
