"""Constants of the portable math library, derived here from exact rationals.

Why derive instead of copying digits: every coefficient is the correctly rounded value of an exact
rational (Taylor coefficients 1/n!, the atanh series 2/(2n+1)) or of a high-precision decimal
(ln 2 from `decimal`, pi from a 60-digit literal). The same numbers are then printed into the C
header (hex-float literals) and used by the Python references, so the two can only agree.

Two formats are described: ``F64`` (IEEE binary64) and ``F32`` (IEEE binary32). Splits such as
``LN2HI`` have trailing zero bits so that ``k * LN2HI`` is exact for every ``k`` the algorithms use
(Cody-Waite argument reduction).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from decimal import Decimal, localcontext
from fractions import Fraction

# 60 significant digits of pi: far beyond the ~150 bits the 4-part pi/2 split needs.
_PI_DIGITS = "3.14159265358979323846264338327950288419716939937510582097494459230781640628620899863"


def _ln2() -> Fraction:
    with localcontext() as ctx:
        ctx.prec = 80
        return Fraction(Decimal(2).ln())


def _pi() -> Fraction:
    return Fraction(Decimal(_PI_DIGITS))


def round_to_bits(value: Fraction, bits: int) -> Fraction:
    """Round ``value`` to ``bits`` significant bits, ties to even (no exponent range limit)."""
    if value == 0:
        return Fraction(0)
    sign = -1 if value < 0 else 1
    a = abs(value)
    e = math.floor(math.log2(a.numerator) - math.log2(a.denominator))
    # fix possible off-by-one of the float log estimate
    while Fraction(2) ** e > a:
        e -= 1
    while Fraction(2) ** (e + 1) <= a:
        e += 1
    scale = Fraction(2) ** (bits - 1 - e)
    scaled = a * scale
    n = scaled.numerator // scaled.denominator
    rem = scaled - n
    if rem > Fraction(1, 2) or (rem == Fraction(1, 2) and n % 2 == 1):
        n += 1
    return sign * Fraction(n) / scale


@dataclass(frozen=True)
class FloatFormat:
    """Everything the algorithms need to know about one IEEE binary format."""

    name: str  # "f64" | "f32"
    precision: int  # significand bits including the hidden bit (53 | 24)
    bias: int  # exponent bias (1023 | 127)
    ctype: str  # "double" | "float"
    k_bits: int  # bits reserved for the reduction multiple k (|k| < 2**k_bits)
    sin_k_bits: int
    consts: dict[str, float] = field(default_factory=dict)
    exp_coef: tuple[float, ...] = ()  # 1/2!, 1/3!, ..., 1/d!
    log_coef: tuple[float, ...] = ()  # 2/3, 2/5, ...
    sin_coef: tuple[float, ...] = ()  # -1/3!, 1/5!, ...
    cos_coef: tuple[float, ...] = ()  # 1/4!, -1/6!, ...

    def round(self, value: Fraction) -> float:
        """Correctly rounded value in this format, returned as a Python float (exact)."""
        return float(round_to_bits(value, self.precision))

    def hexlit(self, value: float) -> str:
        """C99 hex-float literal (exact), with the ``f`` suffix for binary32."""
        if value != value or value in (math.inf, -math.inf):
            raise ValueError("non-finite constant")
        return trim_hex(float(value).hex()) + ("f" if self.ctype == "float" else "")


def _split_parts(value: Fraction, bits: int, parts: int, last_bits: int) -> list[Fraction]:
    out: list[Fraction] = []
    rest = value
    for i in range(parts):
        b = last_bits if i == parts - 1 else bits
        p = _truncate_bits(rest, b) if i < parts - 1 else round_to_bits(rest, b)
        out.append(p)
        rest = rest - p
    return out


def _truncate_bits(value: Fraction, bits: int) -> Fraction:
    """Truncate toward zero to ``bits`` significant bits (keeps the remainder the same sign)."""
    a = abs(value)
    e = math.floor(math.log2(a.numerator) - math.log2(a.denominator))
    while Fraction(2) ** e > a:
        e -= 1
    while Fraction(2) ** (e + 1) <= a:
        e += 1
    scale = Fraction(2) ** (bits - 1 - e)
    n = (a * scale).numerator // (a * scale).denominator
    return (1 if value > 0 else -1) * Fraction(n) / scale


def _make(name: str, precision: int, bias: int, ctype: str, k_bits: int, sin_k_bits: int,
          exp_deg: int, log_terms: int, sin_deg: int, cos_deg: int) -> FloatFormat:
    ln2 = _ln2()
    pi = _pi()
    r = lambda v: float(round_to_bits(v, precision))  # noqa: E731
    ln2hi = _truncate_bits(ln2, precision - k_bits)
    ln2lo = ln2 - ln2hi
    pio2 = pi / 2
    hb = precision - sin_k_bits
    p1, p2, p3, p4 = _split_parts(pio2, hb, 4, precision)
    max_finite = (2 - Fraction(2) ** (1 - precision)) * Fraction(2) ** bias
    tiny = {"f64": (-27, 22.0, -26, 330, -300, 8.0e5), "f32": (-13, 10.0, -12, 40, -30, 400.0)}[name]
    consts = {
        "INVLN2": r(1 / ln2),
        "LN2HI": float(ln2hi),
        "LN2LO": r(ln2lo),
        "TWO_OVER_PI": r(2 / pi),
        "PIO4": r(pio2 / 2),
        "PIO2_1": float(p1),
        "PIO2_2": float(p2),
        "PIO2_3": float(p3),
        "PIO2_4": float(p4),
        # sqrt(1/2) from a 160-bit integer square root, then rounded
        "SQRT_HALF": r(Fraction(math.isqrt(2 * 4**160), 2**160) / 2),
        "SPLIT": float(2 ** ((precision + 1) // 2) + 1),
        # exp(x) overflows above the largest x whose exp is finite: floor(log(max_finite)) in format
        "EXP_OVF": float(_truncate_bits(_log_fraction(max_finite), precision)),
        # below this exp(x) < 2^(min_subnormal_exp - 1): the result rounds to +0
        "EXP_UNF": -float(round_to_bits(Fraction(bias + precision + 1) * ln2, precision)),
        # |x| below: tanh(x) rounds to x; above: tanh(x) rounds to +-1
        "TANH_TINY": math.ldexp(1.0, tiny[0]),
        "TANH_BIG": tiny[1],
        # |x| below: sin(x) rounds to x
        "SIN_TINY": math.ldexp(1.0, tiny[2]),
        # sin's Cody-Waite reduction is exact only while |k| < 2**sin_k_bits: beyond, NaN
        "SIN_MAX": tiny[5],
        # outside [CUBE_SMALL, CUBE_BIG] x**3 is formed as (x*x)*x (overflow/underflow region)
        "CUBE_BIG": math.ldexp(1.0, tiny[3]),
        "CUBE_SMALL": math.ldexp(1.0, tiny[4]),
    }
    fact = [math.factorial(n) for n in range(0, 40)]
    exp_coef = tuple(r(Fraction(1, fact[n])) for n in range(2, exp_deg + 1))
    log_coef = tuple(r(Fraction(2, 2 * n + 1)) for n in range(1, log_terms + 1))
    sin_coef = tuple(r(Fraction((-1) ** n, fact[2 * n + 1])) for n in range(1, (sin_deg - 1) // 2 + 1))
    cos_coef = tuple(r(Fraction((-1) ** n, fact[2 * n])) for n in range(2, cos_deg // 2 + 1))
    return FloatFormat(name, precision, bias, ctype, k_bits, sin_k_bits, consts,
                       exp_coef, log_coef, sin_coef, cos_coef)


def _log_fraction(x: Fraction) -> Fraction:
    with localcontext() as ctx:
        ctx.prec = 80
        return Fraction((Decimal(x.numerator) / Decimal(x.denominator)).ln())


F64 = _make("f64", 53, 1023, "double", k_bits=11, sin_k_bits=20,
            exp_deg=14, log_terms=11, sin_deg=19, cos_deg=20)
F32 = _make("f32", 24, 127, "float", k_bits=8, sin_k_bits=8,
            exp_deg=8, log_terms=5, sin_deg=13, cos_deg=12)


def trim_hex(text: str) -> str:
    """``float.hex()`` without trailing zero hex digits (``0x1.8000000000000p+1`` -> ``0x1.8p+1``)."""
    mant, _, exp = text.partition("p")
    if "." in mant:
        mant = mant.rstrip("0").rstrip(".")
    return f"{mant}p{exp}"


def f32(x: float) -> float:
    """Round a Python float to binary32 (exact representation returned as a float)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


for _fmt in (F32,):
    # Every binary32 constant must be exactly representable (checked, not assumed).
    for _k, _v in _fmt.consts.items():
        assert f32(_v) == _v, (_k, _v)
