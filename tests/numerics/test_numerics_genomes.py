"""A real evolved genome (neat-python's BipedalWalker winner) through every mode and target.

This is the issue's "done when" check on a genome the toolkit did not make: host C, emulated
Cortex-M4 and the MicroPython VM agree bit for bit in portable float64, float32 (host vs M4) and
fixed; and the footprint of that ~50-weight genome on M4F float32 meets the issue's targets.
"""

from __future__ import annotations

import random

import neat
import pytest
from reference_genome import REFERENCE_GENOME, reference_genome

from codegen.numerics import footprint
from codegen.numerics import verify_modes as vm_
from codegen.numerics.render_modes import ModeSpec, render_c
from codegen.targets import cortex_m
from codegen.targets import micropython_vm as mpvm
from toolkit.sources import load_source

GENOME_DIR = REFERENCE_GENOME


@pytest.fixture(scope="module")
def walker():  # noqa: ANN201 - returns (program, neat network)
    src = load_source(GENOME_DIR / "winner-feedforward.pickle", GENOME_DIR / "config-feedforward")
    prog = reference_genome()
    return prog, neat.nn.FeedForwardNetwork.create(src.genome, src.config)


def _traces(n: int) -> list[list[list[float]]]:
    rng = random.Random(4)
    return [[[rng.uniform(-1.5, 1.5) for _ in range(24)] for _ in range(n)]]


@pytest.mark.parametrize("spec", [ModeSpec("float64", "portable"), ModeSpec("float32", "portable"), ModeSpec("fixed")],
                         ids=["float64-portable", "float32", "fixed"])
def test_walker_identical_on_all_targets(walker, spec: ModeSpec) -> None:  # noqa: ANN001
    prog, _ = walker
    traces = vm_.convert_traces(_traces(4 if spec.numeric == "float64" else 20), spec)
    ref = vm_.reference_outputs(prog, spec, traces)
    for cc in ("gcc", "clang"):
        assert vm_.first_mismatch(ref, vm_.host_outputs(prog, spec, traces, cc=cc), spec) is None
    if cortex_m.toolchain_available("cortex-m4"):
        for opt in ("-O2", "-Os"):
            _, res = cortex_m.build_and_run(render_c(prog, spec), "cortex-m4", traces, prog.num_inputs,
                                            prog.num_outputs, ctype=spec.ctype, count=False, opt=opt)
            assert vm_.first_mismatch(ref, [r.outputs for r in res], spec) is None, opt
    if spec.numeric != "float32" and mpvm.available():
        got, heap = vm_.vm_outputs(prog, spec, traces, mpy=True, measure_alloc=spec.numeric == "fixed")
        assert vm_.first_mismatch(ref, got, spec) is None
        assert heap in (None, 0)


def test_walker_modes_stay_close_to_neat_python(walker) -> None:  # noqa: ANN001
    prog, net = walker
    traces = _traces(60)
    f64 = [[net.activate(v) for v in t] for t in traces]
    d64 = vm_.max_abs_deviation(prog, ModeSpec("float64", "portable"), traces, f64)
    d32 = vm_.max_abs_deviation(prog, ModeSpec("float32", "portable"), traces, f64)
    dfx = vm_.max_abs_deviation(prog, ModeSpec("fixed"), traces, f64)
    assert max(d64) < 1e-12 and max(d32) < 1e-4 and max(dfx) < 2e-2, (d64, d32, dfx)


@pytest.mark.skipif(not cortex_m.toolchain_available("cortex-m4"), reason="arm-none-eabi-gcc/unicorn missing")
def test_walker_footprint_meets_m4f_targets(walker) -> None:  # noqa: ANN001
    prog, _ = walker
    spec = ModeSpec("float32", "portable")
    row = footprint.measure("walker", render_c(prog, spec), "cortex-m4", spec.label(), footprint.weight_count(prog),
                            prog.num_inputs, prog.num_outputs, "float", opt="-Os")
    assert footprint.weight_count(prog) < 60
    assert row.flash < 2048 and row.ram + row.stack < 256 and row.instructions < 2000, row


def test_verify_mode_api_reports_identity_and_measurements(walker) -> None:  # noqa: ANN001
    prog, net = walker
    traces = _traces(6)
    f64 = [[net.activate(v) for v in t] for t in traces]
    boards = ("cortex-m0",) if cortex_m.toolchain_available("cortex-m0") else ()
    rep = vm_.verify_mode(prog, ModeSpec("fixed", frac_bits=14), traces, compilers=("gcc",), boards=boards,
                          micropython_vm=mpvm.available(), mpy=False, float64_outputs=f64).to_dict()
    assert rep["bit_identical"] and not rep["mismatches"], rep
    assert "host-gcc" in rep["targets"] and rep["steps"] == 6
    assert max(rep["deviation_from_float64"]) < 0.05
    if boards:
        assert rep["measurements"]["cortex-m0"]["instructions_max"] > 0
    policy = vm_.ModePolicy(prog, ModeSpec("float32", "portable"))
    policy.reset()
    action = policy(traces[0][0])
    assert len(action) == 4 and all(isinstance(a, float) for a in action)
