"""Render the portable math header (``portable_math.h``) for float64 or float32.

Why rendered: the constants come from ``codegen.numerics.constants`` (exact rationals, printed as
hex-float literals), so the header cannot drift from the Python references that use the same
numbers.
"""

from __future__ import annotations

from codegen.numerics.constants import F32, F64, FloatFormat
from codegen.templating import render

_FORMAT_CONTEXT = {
    "f64": {
        "T": "double", "U": "uint64_t", "p": "pm_", "bias": 1023, "mant": 52, "emin": -1022,
        "emax": 1023, "pad": 1000, "expmask": "0x7ff", "keepmask": "UINT64_C(0x800fffffffffffff)",
        "subscale": "0x1p54", "qnan": "UINT64_C(0x7ff8000000000000)", "subbits": 54, "zero": "0.0", "half": "0.5", "one": "1.0", "two": "2.0",
    },
    "f32": {
        "T": "float", "U": "uint32_t", "p": "pmf_", "bias": 127, "mant": 23, "emin": -126,
        "emax": 127, "pad": 100, "expmask": "0xff", "keepmask": "UINT32_C(0x807fffff)",
        "subscale": "0x1p25f", "qnan": "UINT32_C(0x7fc00000)", "subbits": 25, "zero": "0.0f", "half": "0.5f", "one": "1.0f",
        "two": "2.0f",
    },
}


def fmt_for(numeric: str) -> FloatFormat:
    """The FloatFormat of a numeric mode name ("float64"/"f64" or "float32"/"f32")."""
    if numeric in ("float64", "f64"):
        return F64
    if numeric in ("float32", "f32"):
        return F32
    raise ValueError(f"no portable float math for numeric mode {numeric!r}")


def function_prefix(numeric: str) -> str:
    """C prefix of the portable functions: ``pm_`` (double) or ``pmf_`` (float)."""
    return _FORMAT_CONTEXT[fmt_for(numeric).name]["p"]  # type: ignore[return-value]


def render_header(numeric: str = "float64", guard: str | None = None) -> str:
    """Text of ``portable_math.h`` (float64) or ``portable_mathf.h`` (float32)."""
    fmt = fmt_for(numeric)
    ctx = dict(_FORMAT_CONTEXT[fmt.name])
    ctx["guard"] = guard or ("ROVER_PORTABLE_MATH_H" if fmt is F64 else "ROVER_PORTABLE_MATHF_H")
    ctx["c"] = {k: _lit(fmt, v) for k, v in fmt.consts.items()}
    for key in ("exp_coef", "log_coef", "sin_coef", "cos_coef"):
        ctx[key] = [_lit(fmt, v) for v in getattr(fmt, key)]
    text = render("numerics/portable_math.h.j2", **ctx)
    if fmt is F64:  # inside the header's include guard, before its closing #endif
        head, sep, tail = text.rpartition("#endif")
        if not sep or tail.strip() not in ("", f"/* {ctx['guard']} */"):
            raise ValueError("portable_math.h.j2 no longer ends with its include guard's #endif")
        text = head + _softdouble_block() + sep + tail
    return text


def _softdouble_block() -> str:
    """``rover_softdouble.c``, for ``portable_math.h`` on ARM cores whose double arithmetic is in software.

    Why in the header: every float64 controller includes it, so however the exported sources are
    built, the correctly rounded add/sub replace libgcc's (which misrounds on the M4,
    docs/numerics.md). The definitions are weak and include-guarded: compiling the shipped
    ``rover_softdouble.c`` as well, or two controllers in one firmware, does not clash.
    """
    from codegen.templating import TEMPLATE_ROOT

    src = (TEMPLATE_ROOT / "numerics" / "rover_softdouble.c").read_text()
    return ("\n/* ---- correctly rounded double add/sub where double is in software: rover_softdouble.c ----\n"
            " * (ARM without a double-precision FPU: Cortex-M0/M3/M4F; -DROVER_LIBGCC_DOUBLE keeps the\n"
            " * toolchain's routines) */\n"
            "#if defined(__arm__) && (!defined(__ARM_FP) || !(__ARM_FP & 8)) && !defined(ROVER_LIBGCC_DOUBLE)\n"
            + src + "#endif\n")


def _lit(fmt: FloatFormat, v: float) -> str:
    text = fmt.hexlit(v)
    return f"({text})" if text.startswith("-") else text
