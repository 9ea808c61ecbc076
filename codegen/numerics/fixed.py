"""Fixed-point arithmetic (Qm.n in int32) shared by the C, MicroPython and Python-reference renderers.

Why this design:
* Every stored value (inputs, weights, node values, sums) is saturated to |v| <= SAT = 2**29 - 1, so
  the sum of two values stays below 2**30 and is a MicroPython small int (31-bit on most ports):
  no big-int allocation, ever.
* Multiplication ``mul(a, b) = sat(sign * floor((|a|*|b| + 2**(F-1)) / 2**F))`` (round half away
  from zero) is computed from 15-bit limbs, so no intermediate exceeds 2**30 either, and C needs
  only 16x16->32-bit multiplies (cheap on Cortex-M0 and AVR). The Python reference computes the
  same number from exact big integers, an independent check of the limb algorithm.
* Transcendental activations are tables of ``2**table_bits + 1`` exact integers (computed here at
  export in float64 and rounded) sampled on a power-of-two interval, with linear interpolation in
  integer arithmetic. Outside the table the function's exact limit/asymptote is used.
* Activations that have no bounded, exact integer form (sin: 19 periods over the clamp; exp, log,
  inv: unbounded) and the median aggregation are refused with an error that says "unsupported".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from codegen.targets.errors import UnsupportedError

SAT = (1 << 29) - 1
SUPPORTED_ACTIVATIONS = frozenset({"sigmoid", "tanh", "gauss", "relu", "elu", "lelu", "selu", "softplus",
                                   "identity", "clamped", "abs", "hat", "square", "cube"})
SUPPORTED_AGGREGATIONS = frozenset({"sum", "product", "max", "min", "maxabs", "mean"})
_WHY = {
    "sin": "sin(5z) spans 19 periods inside neat-python's clamp; no bounded table reproduces it",
    "exp": "exp(z) up to e**60 does not fit any int32 Q format",
    "log": "log(z) needs an unbounded input range down to 1e-7",
    "inv": "1/z is unbounded near 0 (and needs a division)",
    "median": "median needs a sort whose float tie behaviour has no integer counterpart here",
}

SELU_LAMBDA = 1.0507009873554804934193349852946
SELU_ALPHA = 1.6732632423543772848170429916717


def sat(v: int) -> int:
    """Saturate to [-SAT, SAT]."""
    return SAT if v > SAT else (-SAT if v < -SAT else v)


def quantize(x: float, frac_bits: int) -> int:
    """round(x * 2**F) half away from zero, saturated; NaN -> 0 (documented)."""
    if x != x:
        return 0
    if x in (math.inf, -math.inf):
        return SAT if x > 0 else -SAT
    y = abs(x) * (1 << frac_bits)
    if y >= SAT:
        q = SAT
    else:
        q = int(y + 0.5)  # y < 2**29: the float add is exact enough (y has < 53 significant bits above 0.5)
    return q if x >= 0 else -q


def dequantize(v: int, frac_bits: int) -> float:
    """v / 2**F as a float (exact for |v| < 2**53)."""
    return v / (1 << frac_bits)


def mul_exact(a: int, b: int, frac_bits: int) -> int:
    """Reference product: exact big-int arithmetic (the limb algorithm must agree)."""
    neg = (a < 0) != (b < 0)
    q = (abs(a) * abs(b) + (1 << (frac_bits - 1))) >> frac_bits
    q = min(q, SAT)
    return -q if neg else q


def mul_limbs(a: int, b: int, frac_bits: int) -> int:
    """The product exactly as the C and MicroPython code computes it (every value < 2**30)."""
    f = frac_bits
    neg = (a < 0) != (b < 0)
    aa = -a if a < 0 else a
    bb = -b if b < 0 else b
    a1, a0 = aa >> 15, aa & 0x7FFF
    b1, b0 = bb >> 15, bb & 0x7FFF
    t = a0 * b0
    d0 = t & 0x7FFF
    t = (a1 * b0 + a0 * b1) + (t >> 15)
    d1 = t & 0x7FFF
    d2 = a1 * b1 + (t >> 15)
    if d2 >= (1 << (f - 1)):
        q = SAT
    else:
        if f <= 15:
            q = (d2 << (30 - f)) + (d1 << (15 - f)) + ((d0 + (1 << (f - 1))) >> f)
        else:
            q = (d2 << (30 - f)) + ((d1 + (1 << (f - 16))) >> (f - 15))
        if q > SAT:
            q = SAT
    return -q if neg else q


@dataclass(frozen=True)
class Table:
    """One activation table: value(z) for raw z in [lo, lo + 2**(width_log2+F)) by interpolation."""

    name: str
    lo: int  # raw
    shift: int  # s: knot spacing 2**s raw units
    count: int  # segments (2**table_bits)
    values: tuple[int, ...]  # count + 1 knots

    @property
    def hi(self) -> int:
        return self.lo + (self.count << self.shift)


def _knots(fn: Callable[[float], float], lo_val: float, width_log2: int, frac_bits: int,
           table_bits: int, name: str) -> Table:
    shift = width_log2 + frac_bits - table_bits
    if shift < 1:
        raise UnsupportedError(f"fixed mode: table for {name} needs table_bits <= {width_log2 + frac_bits - 1}")
    lo = quantize(lo_val, frac_bits)
    count = 1 << table_bits
    vals = tuple(quantize(fn(dequantize(lo + (i << shift), frac_bits)), frac_bits) for i in range(count + 1))
    for i in range(count):
        if abs(vals[i + 1] - vals[i]) >= (1 << (29 - shift)):
            fix = "raise table_bits (at most 12) or lower" if table_bits < 12 else "lower"
            raise UnsupportedError(f"fixed mode: {name} table too steep for F={frac_bits}, table_bits={table_bits}; "
                                   f"{fix} frac_bits (F <= 22 takes every table at table_bits 12)")
    return Table(name, lo, shift, count, vals)


def _sigmoid(z: float) -> float:
    z = max(-60.0, min(60.0, 5.0 * z))
    return 1.0 / (1.0 + math.exp(-z))


def _tanh(z: float) -> float:
    return math.tanh(max(-60.0, min(60.0, 2.5 * z)))


def _gauss(z: float) -> float:
    z = max(-3.4, min(3.4, z))
    return math.exp(-5.0 * z * z)


def _softplus(z: float) -> float:
    z = max(-60.0, min(60.0, 5.0 * z))
    return 0.2 * math.log1p(math.exp(z))


def _expm1(z: float) -> float:
    return math.expm1(z)


# name -> (function, table start, log2 of table width)
TABLE_SPECS: dict[str, tuple[Callable[[float], float], float, int]] = {
    "sigmoid": (_sigmoid, -4.0, 3),
    "tanh": (_tanh, -4.0, 3),
    "gauss": (_gauss, -4.0, 3),
    "softplus": (_softplus, -4.0, 3),
    "elu": (_expm1, -16.0, 4),   # z <= 0 branch: exp(z) - 1
    "selu": (lambda z: SELU_LAMBDA * SELU_ALPHA * math.expm1(z), -16.0, 4),
}


@dataclass(frozen=True)
class FixedSpec:
    """Q format parameters: F fraction bits, 2**table_bits segments per activation table."""

    frac_bits: int = 16
    table_bits: int = 8

    def __post_init__(self) -> None:
        if not 4 <= self.frac_bits <= 24:
            raise ValueError("fixed mode: frac_bits must be in 4..24")
        if not 2 <= self.table_bits <= 12:
            raise ValueError("fixed mode: table_bits must be in 2..12")

    def q(self, x: float) -> int:
        return quantize(x, self.frac_bits)

    def table(self, name: str) -> Table:
        fn, lo, w = TABLE_SPECS[name]
        return _knots(fn, lo, w, self.frac_bits, self.table_bits, name)


def check_supported(activations: set[str], aggregations: set[str]) -> None:
    """Raise UnsupportedError naming every activation/aggregation fixed mode cannot do exactly."""
    bad = sorted(activations - SUPPORTED_ACTIVATIONS) + sorted(aggregations - SUPPORTED_AGGREGATIONS)
    if bad:
        reasons = "; ".join(f"{n}: {_WHY.get(n, 'no exact integer form')}" for n in bad)
        raise UnsupportedError(f"fixed-point mode: unsupported {'/'.join(bad)} ({reasons})")


def table_eval(t: Table, z: int, below: int | None, above: int | None) -> int:
    """Interpolated table value; ``below``/``above`` override the end knots outside the table."""
    if z < t.lo:
        return t.values[0] if below is None else below
    if z >= t.hi:
        return t.values[-1] if above is None else above
    u = z - t.lo
    i = u >> t.shift
    fr = u & ((1 << t.shift) - 1)
    a = t.values[i]
    return a + (((t.values[i + 1] - a) * fr + (1 << (t.shift - 1))) >> t.shift)
