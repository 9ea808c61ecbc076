"""The real MicroPython VM (WebAssembly under Node): libm differs, portable math does not.

Skipped only when the npm package is not installed (``npm ci``); CI installs it.
"""

from __future__ import annotations

import math
import struct

import pytest

from codegen.numerics import portable_math as pm
from codegen.targets import micropython_vm as vm

pytestmark = pytest.mark.skipif(not vm.available(), reason="MicroPython VM not installed (npm ci)")

_FUNCS = ("exp", "log", "tanh", "sin", "cube")


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def _portable_module() -> str:
    body = "\n".join(f"    pm_{f}(x[0])," for f in _FUNCS)
    return ("import math\n" + pm.python_source()
            + "\nNUM_OUTPUTS = 5\n\ndef reset():\n    pass\n\n"
            + f"def activate(x):\n    return [\n{body}\n    ]\n")


def test_vm_libm_tanh_differs_from_cpython_but_portable_agrees() -> None:
    # the measurement: musl-derived tanh in MicroPython vs glibc in CPython
    src = "import math\n" + pm.python_source() + (
        "\nNUM_OUTPUTS = 2\ndef reset():\n    pass\n"
        "def activate(x):\n    return [math.tanh(x[0]), pm_tanh(x[0])]\n")
    (libm, portable), = vm.run_traces(src, [[[0.3]]]).outputs[0]
    assert _bits(libm) != _bits(math.tanh(0.3))
    assert abs(struct.unpack("<q", _bits(libm))[0] - struct.unpack("<q", _bits(math.tanh(0.3)))[0]) == 1
    assert _bits(portable) == _bits(pm.tanh(0.3))


@pytest.mark.parametrize("mpy", [False, True], ids=["py", "mpy"])
def test_portable_math_bits_in_vm_equal_cpython(mpy: bool, inputs64: list[float]) -> None:
    xs = inputs64[:2500]
    src = _portable_module()
    module = vm.compile_mpy(src) if mpy else src
    run = vm.run_traces(module, [[[x] for x in xs]], mpy=mpy)
    got = run.outputs[0]
    assert len(got) == len(xs)
    for x, outs in zip(xs, got, strict=True):
        want = [getattr(pm, f)(x) for f in _FUNCS]
        for f, g, w in zip(_FUNCS, outs, want, strict=True):
            same = (g != g and w != w) or _bits(g) == _bits(w)
            assert same, f"{f}({x!r}): VM {g!r} != CPython {w!r}"


def test_mpy_cross_output_is_a_v6_mpy() -> None:
    data = vm.compile_mpy("X = 1.5\n")
    assert data[:2] == b"M\x06"
    assert vm.vm_version().startswith("micropython 1.27")
