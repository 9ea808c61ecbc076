"""Hardening of the numeric-mode C: cppcheck clean, and ASan/UBSan runs that still match the reference."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest

from codegen.numerics import fixed as fx
from codegen.numerics import verify_modes as vm_
from codegen.numerics.render_modes import ModeSpec, render_c
from codegen.numerics.sample_programs import random_program

ACTS = ["sigmoid", "tanh", "sin", "gauss", "relu", "elu", "lelu", "selu", "softplus", "identity", "clamped", "inv",
        "log", "exp", "abs", "hat", "square", "cube"]
AGGS = ["sum", "product", "max", "min", "maxabs", "median", "mean"]
SPECS = [ModeSpec("float64", "portable"), ModeSpec("float32", "portable"), ModeSpec("fixed")]


def _program(spec: ModeSpec):  # noqa: ANN202
    if spec.numeric == "fixed":
        return random_program(4, sorted(fx.SUPPORTED_ACTIVATIONS), sorted(fx.SUPPORTED_AGGREGATIONS), recurrent=True,
                              num_hidden=18)
    return random_program(4, ACTS, AGGS, recurrent=True, num_hidden=18)


@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="cppcheck missing")
@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.numeric)
def test_cppcheck_clean(spec: ModeSpec, tmp_path: Path) -> None:
    for name, text in render_c(_program(spec), spec).items():
        (tmp_path / name).write_text(text)
    proc = subprocess.run(["cppcheck", "--error-exitcode=1", "--enable=warning,performance,portability", "--std=c99",
                           "--quiet", "-I", str(tmp_path), str(tmp_path / "controller.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.numeric)
def test_sanitizers_clean_and_exact(spec: ModeSpec) -> None:
    prog = _program(spec)
    rng = random.Random(2)
    traces = vm_.convert_traces([[[rng.gauss(0, 3) for _ in range(6)] for _ in range(20)]], spec)
    ref = vm_.reference_outputs(prog, spec, traces)
    got = vm_.host_outputs(prog, spec, traces, cc="gcc", opt="-O1",
                           extra_flags=["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g"])
    assert vm_.first_mismatch(ref, got, spec) is None
