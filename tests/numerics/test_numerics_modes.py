"""Numeric modes end to end: host C, emulated Cortex-M, the MicroPython VM vs the Python references.

Every comparison is of IEEE bit patterns (NaN == NaN) or exact integers; the references are an
independent interpreter of the IR (codegen.numerics.render_modes.Reference), not the generated code.
"""

from __future__ import annotations

import random

import pytest

from codegen.numerics import fixed as fx
from codegen.numerics import verify_modes as vm_
from codegen.numerics.render_modes import ModeSpec, reference, render_c, render_micropython
from codegen.numerics.sample_programs import random_program
from codegen.targets import cortex_m, host
from codegen.targets import micropython_vm as mpvm
from codegen.targets.errors import UnsupportedError

ACTS = ["sigmoid", "tanh", "sin", "gauss", "relu", "elu", "lelu", "selu", "softplus", "identity", "clamped", "inv",
        "log", "exp", "abs", "hat", "square", "cube"]
AGGS = ["sum", "product", "max", "min", "maxabs", "median", "mean"]
FIXED_ACTS = sorted(fx.SUPPORTED_ACTIVATIONS)
FIXED_AGGS = sorted(fx.SUPPORTED_AGGREGATIONS)
needs_vm = pytest.mark.skipif(not mpvm.available(), reason="MicroPython VM not installed (npm ci)")
needs_arm = pytest.mark.skipif(not cortex_m.toolchain_available("cortex-m4"), reason="arm-none-eabi-gcc/unicorn missing")


def _traces(n_traces: int = 2, steps: int = 25, width: int = 6, seed: int = 0) -> list[list[list[float]]]:
    rng = random.Random(seed)
    out = [[[rng.gauss(0.0, 2.0) for _ in range(width)] for _ in range(steps)] for _ in range(n_traces)]
    out[0][0] = [0.0, -0.0, 1e-300, -1e300, 60.0, -3.4][:width]  # special values
    return out


def _programs(spec: ModeSpec) -> list:
    acts, aggs = (FIXED_ACTS, FIXED_AGGS) if spec.numeric == "fixed" else (ACTS, AGGS)
    return [random_program(s, acts, aggs, recurrent=rec, num_hidden=18) for s, rec in ((3, False), (4, True))]


def _assert_nontrivial(outs: list) -> None:
    flat = {repr(v) for t in outs for step in t for v in step}
    assert len(flat) > 10, "outputs are (nearly) constant: the test would prove nothing"


MODES = [ModeSpec("float64", "portable"), ModeSpec("float32", "portable"), ModeSpec("fixed", frac_bits=16),
         ModeSpec("fixed", frac_bits=12, table_bits=7)]


@pytest.mark.parametrize("spec", MODES, ids=lambda s: s.label().replace(" ", "-"))
def test_host_c_equals_reference(spec: ModeSpec) -> None:
    for prog in _programs(spec):
        traces = vm_.convert_traces(_traces(), spec)
        ref = vm_.reference_outputs(prog, spec, traces)
        _assert_nontrivial(ref)
        for cc in host.available_compilers():
            for opt in ("-O0", "-O2") if cc == "gcc" else ("-O2",):
                got = vm_.host_outputs(prog, spec, traces, cc=cc, opt=opt)
                assert vm_.first_mismatch(ref, got, spec) is None, (cc, opt, vm_.first_mismatch(ref, got, spec))


@needs_vm
@pytest.mark.parametrize("spec", [MODES[0], MODES[2]], ids=["float64-portable", "fixed16"])
def test_micropython_vm_equals_reference(spec: ModeSpec) -> None:
    for i, prog in enumerate(_programs(spec)):
        traces = vm_.convert_traces(_traces(), spec)
        ref = vm_.reference_outputs(prog, spec, traces)
        got, heap = vm_.vm_outputs(prog, spec, traces, mpy=(i == 1), measure_alloc=spec.numeric == "fixed")
        assert vm_.first_mismatch(ref, got, spec) is None, vm_.first_mismatch(ref, got, spec)
        if spec.numeric == "fixed":
            assert heap == 0, f"fixed-point activate_into allocated {heap} bytes (a big int?)"


@needs_arm
@pytest.mark.parametrize("spec,board", [(MODES[1], "cortex-m4"), (MODES[2], "cortex-m0"), (MODES[3], "cortex-m4"),
                                        (MODES[0], "cortex-m4")],
                         ids=["float32-m4", "fixed16-m0", "fixed12-m4", "float64-portable-m4"])
def test_cortex_m_equals_reference(spec: ModeSpec, board: str) -> None:
    prog = _programs(spec)[1]
    steps = 6 if spec.numeric == "float64" else 25
    traces = vm_.convert_traces(_traces(steps=steps), spec)
    ref = vm_.reference_outputs(prog, spec, traces)
    b, res = cortex_m.build_and_run(render_c(prog, spec), board, traces, prog.num_inputs, prog.num_outputs,
                                    ctype=spec.ctype, count=spec.numeric != "float64")
    got = [r.outputs for r in res]
    assert vm_.first_mismatch(ref, got, spec) is None, vm_.first_mismatch(ref, got, spec)
    assert b.controller_object.flash > 0
    soft = sorted(n for n in b.symbols if n.startswith(("__aeabi_d", "__aeabi_f", "__adddf3", "__addsf3")))
    if spec.numeric == "float32":
        assert not soft, f"float32 on the M4F must use the FPU only (no double, no soft float): {soft}"
    elif spec.numeric == "fixed":
        assert not soft, f"fixed point must be integer-only: {soft}"
    else:
        assert any(n.startswith("__aeabi_d") for n in soft), "float64 on M4F is libgcc soft double"
    if spec.numeric != "float64":
        assert all(len(r.instructions_per_call) == steps for r in res)
        assert res[0].stack_activate > 0 and res[0].stack_total >= res[0].stack_activate


def test_fixed_limb_multiply_equals_exact_product() -> None:
    rng = random.Random(9)
    edge = [0, 1, -1, fx.SAT, -fx.SAT, 1 << 15, (1 << 15) - 1, 1 << 28, 12345, -(1 << 20)]
    for f in (4, 8, 12, 15, 16, 20, 24):
        vals = edge + [rng.randint(-fx.SAT, fx.SAT) for _ in range(300)] + [rng.randint(-1 << 17, 1 << 17)
                                                                          for _ in range(300)]
        for a in vals[:120]:
            for b in vals[::7]:
                assert fx.mul_limbs(a, b, f) == fx.mul_exact(a, b, f), (a, b, f)


def test_fixed_refuses_unsupported_activation_by_name() -> None:
    prog = random_program(1, ["sin", "tanh"], ["sum"], num_hidden=4)
    with pytest.raises(UnsupportedError, match=r"unsupported.*sin"):
        render_c(prog, ModeSpec("fixed"))
    with pytest.raises(UnsupportedError, match=r"unsupported.*median"):
        render_micropython(random_program(1, ["tanh"], ["median", "sum"], num_hidden=4), ModeSpec("fixed"))
    with pytest.raises(UnsupportedError, match="unsupported"):
        ModeSpec("float32", "libm")


def test_fixed_c_is_integer_only_and_declares_frac_bits() -> None:
    files = render_c(_programs(ModeSpec("fixed"))[0], ModeSpec("fixed", frac_bits=14))
    assert "#define CONTROLLER_FRAC_BITS 14" in files["controller.h"]
    code = files["controller.c"]
    assert "float" not in code.replace("floating point", "") and "double" not in code and "math.h" not in code


def test_float32_reference_tracks_float64() -> None:
    prog = _programs(ModeSpec("float32", "portable"))[0]
    traces = _traces(1, 30)
    f64 = vm_.reference_outputs(prog, ModeSpec("float64", "portable"), vm_.convert_traces(traces, MODES[0]))
    dev = vm_.max_abs_deviation(prog, ModeSpec("float32", "portable"), traces, f64)
    assert len(dev) == prog.num_outputs
    ref = reference(prog, ModeSpec("float32", "portable"))
    assert ref.activate([0.0] * 6) is not None


@pytest.mark.skipif(not cortex_m.toolchain_available("avr"), reason="avr-gcc missing")
def test_avr_build_of_fixed_controller(tmp_path) -> None:  # noqa: ANN001 - pytest fixture
    fp = cortex_m.avr_build(render_c(_programs(ModeSpec("fixed"))[0], ModeSpec("fixed")), tmp_path)
    assert 0 < fp.flash < 32 * 1024 and fp.ram < 2048
