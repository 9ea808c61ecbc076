"""Portable math: C (gcc/clang, -O0/-O2) gives the Python reference's bits; accuracy vs libm.

These tests fail if one operation of the C template and the Python/numpy twin disagree in order
or constant, or if a compiler contracts or reorders the arithmetic.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import random
import struct

import numpy as np
import pytest

from codegen.numerics import portable_math as pm
from codegen.numerics import portable_math32 as pm32
from codegen.numerics.portable_c import render_header
from codegen.numerics.ulp import grid, sweep, ulp_distance
from codegen.targets import host

FUNCS = ("exp", "log", "tanh", "sin", "cube")

_HARNESS64 = """#include "portable_math.h"
#include <stdio.h>
int main(void) {
    unsigned long long b, o; double x, r[5]; int i;
    while (scanf("%llx", &b) == 1) {
        memcpy(&x, &b, 8);
        r[0] = pm_exp(x); r[1] = pm_log(x); r[2] = pm_tanh(x); r[3] = pm_sin(x); r[4] = pm_cube(x);
        for (i = 0; i < 5; i++) { memcpy(&o, &r[i], 8); printf("%016llx ", o); }
        printf("\\n");
    }
    return 0;
}
"""
_HARNESS32 = """#include "portable_mathf.h"
#include <stdio.h>
int main(void) {
    unsigned long b; uint32_t u, o; float x, r[5]; int i;
    while (scanf("%lx", &b) == 1) {
        u = (uint32_t)b; memcpy(&x, &u, 4);
        r[0] = pmf_exp(x); r[1] = pmf_log(x); r[2] = pmf_tanh(x); r[3] = pmf_sin(x); r[4] = pmf_cube(x);
        for (i = 0; i < 5; i++) { memcpy(&o, &r[i], 4); printf("%08lx ", (unsigned long)o); }
        printf("\\n");
    }
    return 0;
}
"""


def _b64(v: float) -> str:
    return f'{struct.unpack("<Q", struct.pack("<d", v))[0]:016x}'


def _b32(v: np.float32) -> str:
    return f"{int(np.float32(v).view(np.uint32)):08x}"


@pytest.fixture(scope="module")
def inputs32() -> list[np.float32]:
    rng = random.Random(5)
    xs = [0.0, -0.0, math.inf, -math.inf, math.nan, 1e-45, -1e-45, 1.1754944e-38, 3.4028235e38,
          88.72283, 88.7229, -103.9, -104.0, 1e-7, 60.0, -60.0, 400.0, 401.0]
    xs += [rng.uniform(-60, 60) for _ in range(3000)]
    xs += [rng.choice((-1.0, 1.0)) * 10 ** rng.uniform(-12, 4) for _ in range(1500)]
    out = [np.float32(x) for x in xs]
    out += [np.uint32(rng.getrandbits(32)).view(np.float32) for _ in range(1000)]
    return out


@pytest.mark.parametrize("cc", host.available_compilers())
@pytest.mark.parametrize("opt", ["-O0", "-O2", "-O3"])
def test_c_float64_bits_equal_python(cc: str, opt: str, inputs64: list[float]) -> None:
    files = {"portable_math.h": render_header("float64"), "h.c": _HARNESS64}
    out = host.build_and_run(files, ["h.c"], "\n".join(_b64(x) for x in inputs64), cc=cc, opt=opt,
                             extra_flags=["-Wdouble-promotion", "-Wconversion"]).splitlines()
    assert len(out) == len(inputs64)
    fns = [getattr(pm, f) for f in FUNCS]
    for x, line in zip(inputs64, out, strict=True):
        want = " ".join(_b64(f(x)) for f in fns)
        assert line.strip() == want, f"x={x!r} ({_b64(x)}): C {line.strip()} != Python {want}"


@pytest.mark.parametrize("cc", host.available_compilers())
@pytest.mark.parametrize("opt", ["-O0", "-O2", "-O3"])
def test_c_float32_bits_equal_numpy(cc: str, opt: str, inputs32: list[np.float32]) -> None:
    files = {"portable_mathf.h": render_header("float32"), "h.c": _HARNESS32}
    out = host.build_and_run(files, ["h.c"], "\n".join(_b32(x) for x in inputs32), cc=cc, opt=opt,
                             extra_flags=["-Wdouble-promotion", "-Wconversion"]).splitlines()
    fns = [getattr(pm32, f) for f in FUNCS]
    with np.errstate(all="ignore"):
        for x, line in zip(inputs32, out, strict=True):
            want = " ".join(_b32(f(x)) for f in fns)
            assert line.strip() == want, f"x={x!r}: C {line.strip()} != numpy {want}"


def test_python_source_matches_between_reference_and_micropython_text() -> None:
    # the reference is exec'd from the very text MicroPython modules embed
    src = pm.python_source()
    assert "def pm_exp(x):" in src and "import" not in src.replace("# ---", "")


# accuracy against the host libm (glibc here); bounds are the documented ones
_BOUNDS64 = {"exp": 1, "log": 1, "tanh": 2, "sin": 1, "cube": 1}


def _sweep_inputs(name: str, rng: random.Random) -> list[float]:
    if name == "exp":
        return grid(-60, 60, 12001) + [rng.uniform(-745, 709.7) for _ in range(3000)]
    if name == "log":
        return grid(1e-7, 10, 12001) + [10 ** rng.uniform(-7, 300) for _ in range(3000)]
    if name == "cube":
        return [rng.uniform(-100, 100) for _ in range(8000)] + [10 ** rng.uniform(-90, 90) for _ in range(2000)]
    return grid(-60, 60, 12001) + [rng.uniform(-3, 3) for _ in range(4000)]


@pytest.mark.parametrize("name", FUNCS)
def test_float64_within_documented_ulp_of_libm(name: str) -> None:
    ref = (lambda x: x ** 3) if name == "cube" else getattr(math, name)
    res = sweep(name, getattr(pm, name), ref, _sweep_inputs(name, random.Random(1)))
    assert res.max_ulp <= _BOUNDS64[name], res


def _libm32(name: str):  # noqa: ANN202 - ctypes callable
    lib = ctypes.CDLL(ctypes.util.find_library("m"))
    f = getattr(lib, name + "f")
    f.restype = ctypes.c_float
    f.argtypes = [ctypes.c_float]
    return lambda x: f(float(x))


@pytest.mark.parametrize("name", ["exp", "log", "tanh", "sin"])
def test_float32_within_documented_ulp_of_libm(name: str) -> None:
    xs = [np.float32(x) for x in _sweep_inputs(name, random.Random(2))[::3] if abs(x) < 3e38]
    res = sweep(name, getattr(pm32, name), _libm32(name), xs, bits=32)
    assert res.max_ulp <= _BOUNDS64[name], res


def test_special_values() -> None:
    assert pm.exp(-math.inf) == 0.0 and pm.exp(math.inf) == math.inf and math.isnan(pm.exp(math.nan))
    assert pm.log(0.0) == -math.inf and math.isnan(pm.log(-1.0)) and pm.log(math.inf) == math.inf
    assert math.copysign(1.0, pm.tanh(-0.0)) == -1.0 and pm.tanh(-100.0) == -1.0
    assert math.copysign(1.0, pm.sin(-0.0)) == -1.0 and math.isnan(pm.sin(math.inf))
    assert pm.exp(-745.2) == 0.0 and pm.exp(-745.0) == 5e-324 == math.exp(-745.0)
    assert ulp_distance(pm.exp(709.78), math.exp(709.78)) <= 1
    assert pm.cube(-3.0) == -27.0 and pm.cube(1e200) == math.inf
