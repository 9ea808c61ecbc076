"""Portable float32 math: the numpy reference for ``--numeric float32``.

Why numpy scalars: every operation on ``np.float32`` operands is one IEEE binary32 operation
rounded to nearest, exactly what C ``float`` code does with FLT_EVAL_METHOD 0 (x86-64 SSE,
Cortex-M4F's FPv4). The functions mirror the float instantiation of
``firmware_templates/numerics/portable_math.h.j2`` operation for operation; the constants are the
same ``F32`` numbers printed there as hex literals. Nothing here may mix in a Python float (that
would compute in binary64).
"""

from __future__ import annotations

import numpy as np

from codegen.numerics.constants import F32

__all__ = ["exp", "log", "tanh", "sin", "cube", "f32"]

f32 = np.float32
_C = {k: np.float32(v) for k, v in F32.consts.items()}
_EXP = tuple(np.float32(v) for v in F32.exp_coef)
_LOG = tuple(np.float32(v) for v in F32.log_coef)
_SIN = tuple(np.float32(v) for v in F32.sin_coef)
_COS = tuple(np.float32(v) for v in F32.cos_coef)
_ZERO = np.float32(0.0)
_HALF = np.float32(0.5)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)
_INF = np.float32(np.inf)
_NAN = np.float32(np.nan)
_SPLIT = _C["SPLIT"]

DD = tuple[np.float32, np.float32]


def _horner(c: tuple[np.float32, ...], x: np.float32, start: int) -> np.float32:
    n = len(c) - 1
    p = c[n]
    while n > start:
        n -= 1
        p = c[n] + x * p
    return p


def _two_sum(a: np.float32, b: np.float32) -> DD:
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast_two_sum(a: np.float32, b: np.float32) -> DD:
    s = a + b
    return s, b - (s - a)


def _two_prod(a: np.float32, b: np.float32) -> DD:
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, (((ah * bh - p) + ah * bl) + al * bh) + al * bl


def _round_int(t: np.float32) -> int:
    if t >= _ZERO:
        return int(t + _HALF)
    return int(t - _HALF)


def _ldexp(y: np.float32, k: int) -> np.float32:
    return np.float32(np.ldexp(y, k))


def exp(x: np.float32) -> np.float32:
    """expf(x), same bits as ``pmf_exp``."""
    x = np.float32(x)
    if x != x:
        return x
    if x > _C["EXP_OVF"]:
        return _INF
    if x < _C["EXP_UNF"]:
        return _ZERO
    k = _round_int(x * _C["INVLN2"])
    fk = np.float32(k)
    hi = x - fk * _C["LN2HI"]
    lo = fk * _C["LN2LO"]
    r = hi - lo
    rerr = (hi - r) - lo
    q = (r * r) * _horner(_EXP, r, 0)
    h = _ONE + r
    e = (_ONE - h) + r
    y = h + (e + (rerr + q))
    return _ldexp(y, k)


def _expm1_small(r: np.float32, rerr: np.float32) -> DD:
    zh, zl = _two_prod(r, r)
    hz = _HALF * zh
    hze = _HALF * zl
    c = (r * zh) * _horner(_EXP, r, 1)
    sh, sl = _fast_two_sum(r, hz)
    sl = sl + (((hze + c) + rerr) + rerr * r)
    return _fast_two_sum(sh, sl)


def _expm1_pos(y: np.float32) -> DD:
    k = _round_int(y * _C["INVLN2"])
    if k == 0:
        return _expm1_small(y, _ZERO)
    fk = np.float32(k)
    hi = y - fk * _C["LN2HI"]
    lo = fk * _C["LN2LO"]
    r = hi - lo
    rerr = (hi - r) - lo
    eh, el = _expm1_small(r, rerr)
    ah, al = _fast_two_sum(_ONE, eh)
    al = al + el
    ah = _ldexp(ah, k)
    al = _ldexp(al, k)
    sh, sl = _two_sum(ah, -_ONE)
    sl = sl + al
    return _fast_two_sum(sh, sl)


def tanh(x: np.float32) -> np.float32:
    """tanhf(x), same bits as ``pmf_tanh``."""
    x = np.float32(x)
    ax = -x if x < _ZERO else x
    if x != x:
        return x
    if ax < _C["TANH_TINY"]:
        return x
    if ax > _C["TANH_BIG"]:
        r = _ONE
    else:
        th, tl = _expm1_pos(ax + ax)
        dh, dl = _two_sum(th, _TWO)
        dl = dl + tl
        q = th / dh
        ph, pl = _two_prod(q, dh)
        rem = (((th - ph) - pl) + tl) - q * dl
        r = q + rem / dh
    if x < _ZERO:
        return -r
    return r


def log(x: np.float32) -> np.float32:
    """logf(x), same bits as ``pmf_log``."""
    x = np.float32(x)
    if x != x:
        return x
    if x < _ZERO:
        return _NAN
    if x == _ZERO:
        return -_INF
    if x == _INF:
        return x
    m, e = np.frexp(x)
    m = np.float32(m)
    e = int(e)
    if m < _C["SQRT_HALF"]:
        m = m + m
        e -= 1
    f = m - _ONE
    s = f / (_TWO + f)
    z = s * s
    rr = z * _horner(_LOG, z, 0)
    hfsq = (_HALF * f) * f
    fe = np.float32(e)
    return fe * _C["LN2HI"] - ((hfsq - (s * (hfsq + rr) + fe * _C["LN2LO"])) - f)


def _sin_k(r: np.float32, rr: np.float32) -> np.float32:
    z = r * r
    v = z * r
    return r + ((v * _horner(_SIN, z, 0)) + (rr - (_HALF * z) * rr))


def _cos_k(r: np.float32, rr: np.float32) -> np.float32:
    zh, zl = _two_prod(r, r)
    hz = _HALF * zh
    hze = _HALF * zl
    w = _ONE - hz
    err = (_ONE - w) - hz
    c = (zh * zh) * _horner(_COS, zh, 0)
    return w + (((err - hze) + c) - r * rr)


def sin(x: np.float32) -> np.float32:
    """sinf(x) for |x| <= 400 (NaN beyond), same bits as ``pmf_sin``."""
    x = np.float32(x)
    if x != x:
        return x
    if x == _INF or x == -_INF:
        return _NAN
    ax = -x if x < _ZERO else x
    if ax < _C["SIN_TINY"]:
        return x
    if ax <= _C["PIO4"]:
        return _sin_k(x, _ZERO)
    if ax > _C["SIN_MAX"]:
        return _NAN
    k = _round_int(x * _C["TWO_OVER_PI"])
    fk = np.float32(k)
    a = x - fk * _C["PIO2_1"]
    sh, sl = _two_sum(a, -(fk * _C["PIO2_2"]))
    s2h, s2l = _two_sum(sh, -(fk * _C["PIO2_3"]))
    sl = sl + s2l
    sl = sl - fk * _C["PIO2_4"]
    r, rr = _fast_two_sum(s2h, sl)
    n = k & 3
    if n == 0:
        return _sin_k(r, rr)
    if n == 1:
        return _cos_k(r, rr)
    if n == 2:
        return -_sin_k(r, rr)
    return -_cos_k(r, rr)


def cube(x: np.float32) -> np.float32:
    """x**3 rounded once to binary32, same bits as ``pmf_cube``."""
    x = np.float32(x)
    ax = -x if x < _ZERO else x
    if ax > _C["CUBE_BIG"] or ax < _C["CUBE_SMALL"]:
        return (x * x) * x
    hh, hl = _two_prod(x, x)
    ph, pl = _two_prod(hh, x)
    return ph + (pl + hl * x)
