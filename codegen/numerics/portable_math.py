"""Portable float64 math: the CPython reference for ``--math portable``.

Why: libm differs between platforms (glibc, musl, newlib), so a network verified against the host
libm is not proven on a microcontroller. These functions use only IEEE-754 basic operations,
``int()`` truncation and the exact IEEE operations scaleB/logB (``math.ldexp``/``math.frexp``), so
every conforming platform computes the same bits. The source is rendered from
``firmware_templates/numerics/portable_math.py.j2``; the very same text is pasted into generated
MicroPython modules, and ``portable_math.h.j2`` is its operation-for-operation C twin.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

from codegen.numerics.constants import F64
from codegen.templating import render

__all__ = ["exp", "log", "tanh", "sin", "cube", "python_source"]


@lru_cache(maxsize=1)
def python_source() -> str:
    """The portable-math Python/MicroPython source (expects ``math`` to be imported)."""
    return render(
        "numerics/portable_math.py.j2",
        consts={k: repr(v) for k, v in F64.consts.items()},
        exp_coef=[repr(c) for c in F64.exp_coef],
        log_coef=[repr(c) for c in F64.log_coef],
        sin_coef=[repr(c) for c in F64.sin_coef],
        cos_coef=[repr(c) for c in F64.cos_coef],
    )


def _load() -> dict[str, object]:
    namespace: dict[str, object] = {"math": math, "__name__": "codegen.numerics._portable_math_rendered"}
    exec(compile(python_source(), "<portable_math.py.j2>", "exec"), namespace)  # noqa: S102
    return namespace


_NS = _load()

exp: Callable[[float], float] = _NS["pm_exp"]  # type: ignore[assignment]
"""exp(x), full double range; < 0.51 ulp by design (Cody-Waite reduction + degree-14 Taylor)."""
log: Callable[[float], float] = _NS["pm_log"]  # type: ignore[assignment]
"""log(x), full range incl. subnormals; log(<0) = NaN, log(0) = -inf."""
tanh: Callable[[float], float] = _NS["pm_tanh"]  # type: ignore[assignment]
"""tanh(x) via a double-double expm1 and a corrected division."""
sin: Callable[[float], float] = _NS["pm_sin"]  # type: ignore[assignment]
"""sin(x), accurate for |x| < 2**19 * pi/2 (activations use |x| <= 60)."""
cube: Callable[[float], float] = _NS["pm_cube"]  # type: ignore[assignment]
"""x**3 formed in double-double and rounded once (matches a correctly rounded pow(x, 3))."""
