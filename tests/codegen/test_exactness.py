"""Targeted exactness hazards: libm folding, pow vs repeated multiplication, median with NaN,
the interpreter's sum() semantics. Each test first shows that the hazard is real."""

from __future__ import annotations

import math
import random
import sys
from fractions import Fraction
from pathlib import Path

import neat
import pytest
from codegen_helpers import config, genome

from codegen.ir import UnsupportedInterpreter, compile_genome
from codegen.render import render
from codegen.verify import (
    BASE_FLAGS,
    CTarget,
    NeatReference,
    PyTarget,
    build_c,
    find_compilers,
    open_loop,
)

# glibc's pow(z, 3.0) is not correctly rounded here; gcc folds pow(const, 3.0) with MPFR (correctly
# rounded), so constant folding would change the last bit.
FOLD_Z = 1.951725772672344


def _ff_reference(g, cfg):
    return lambda: NeatReference(lambda: neat.nn.FeedForwardNetwork.create(g, cfg), False)


def test_the_fold_hazard_is_real() -> None:
    assert float(Fraction(FOLD_Z) ** 3) != FOLD_Z**3  # glibc pow differs from the correctly rounded cube


@pytest.mark.parametrize("compiler", find_compilers())
def test_orphan_cube_with_constant_argument_is_not_folded(tmp_path: Path, compiler: str) -> None:
    cfg = config(1)
    g = genome([(0, "cube", "sum", FOLD_Z, 1.0)], [])  # orphan output: cube(bias) is a compile-time constant
    prog = compile_genome(g, cfg.genome_config)
    expected = neat.nn.FeedForwardNetwork.create(g, cfg).activate([0.0])
    assert expected == [FOLD_Z**3]
    for opt in ("-O0", "-O1", "-O2", "-O3"):
        t = CTarget(build_c(prog, tmp_path, compiler, opt), 1)
        try:
            assert t.activate([0.0]) == expected, f"{compiler} {opt}"
        finally:
            t.close()


def test_direct_libm_call_would_be_folded_by_gcc(tmp_path: Path) -> None:
    """Control: the same code calling pow() directly gives different bits at -O2 with gcc."""
    if "gcc" not in find_compilers():
        pytest.skip("gcc not installed")
    cfg = config(1)
    g = genome([(0, "cube", "sum", FOLD_Z, 1.0)], [])
    prog = compile_genome(g, cfg.genome_config)
    files = render(prog, "c")
    c = files["controller.c"]
    assert "controller_libm_pow(v, w)" in c
    files["controller.c"] = c.replace("controller_libm_pow(v, w)", "pow(v, w)")
    t = CTarget(build_c(prog, tmp_path, "gcc", "-O2", sources=files), 1)
    try:
        assert t.activate([0.0]) != [FOLD_Z**3]
    finally:
        t.close()


def test_cube_is_pow_not_repeated_multiplication(tmp_path: Path) -> None:
    rng = random.Random(3)
    zs = [rng.uniform(-3, 3) for _ in range(400)]
    assert sum(z * z * z != z**3 for z in zs) > 50  # z*z*z would be wrong for many inputs
    cfg = config(1)
    g = genome([(0, "cube", "sum", 0.0, 1.0)], [(-1, 0, 1.0)])
    prog = compile_genome(g, cfg.genome_config)
    targets = [CTarget(build_c(prog, tmp_path, cc, "-O3"), 1) for cc in find_compilers()]
    try:
        res = open_loop(prog, _ff_reference(g, cfg), targets, [("cube", [[z] for z in zs])], strict_nan=True)
        assert all(r.identical and r.compared == len(zs) for r in res)
    finally:
        for t in targets:
            t.close()


def _naive_median(vals: list[float]) -> float:
    v = list(vals)
    for i in range(1, len(v)):  # plain insertion sort, also stable and correct without NaN
        j = i
        while j > 0 and v[j] < v[j - 1]:
            v[j], v[j - 1] = v[j - 1], v[j]
            j -= 1
    n = len(v)
    return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2.0


@pytest.mark.parametrize("n", [3, 8, 31, 63])
def test_median_with_nan_matches_cpython_sort_below_64(tmp_path: Path, n: int) -> None:
    rng = random.Random(n)
    seq = []
    for _ in range(300):
        vec = [rng.choice((math.nan, rng.gauss(0, 1), -0.0, 0.0)) if rng.random() < 0.3 else rng.gauss(0, 1)
               for _ in range(n)]
        seq.append(vec)
    if n >= 8:  # a simpler sort places the NaNs elsewhere: the test would notice
        assert any(math.isnan(_naive_median(v)) != math.isnan(neat.math_util.median2(v))
                   or (not math.isnan(_naive_median(v)) and _naive_median(v) != neat.math_util.median2(v))
                   for v in seq)
    cfg = config(n)
    g = genome([(0, "identity", "median", 0.0, 1.0)], [(-(i + 1), 0, 1.0) for i in range(n)])
    prog = compile_genome(g, cfg.genome_config)
    path = tmp_path / "m.py"
    path.write_text(render(prog, "micropython")["controller.py"])
    targets = [CTarget(build_c(prog, tmp_path, cc, "-O2"), 1) for cc in find_compilers()] + [PyTarget(path)]
    try:
        res = open_loop(prog, _ff_reference(g, cfg), targets, [("nan-median", seq)])
        for r in res:
            assert r.identical, r.mismatches[0].describe()
    finally:
        for t in targets:
            t.close()


def test_median_of_many_without_nan_is_exact(tmp_path: Path) -> None:
    n = 70
    rng = random.Random(70)
    seq = [[rng.choice((rng.gauss(0, 1), 0.0, -0.0, 1.0)) for _ in range(n)] for _ in range(200)]
    cfg = config(n)
    g = genome([(0, "identity", "median", 0.0, 1.0)], [(-(i + 1), 0, 1.0) for i in range(n)])
    prog = compile_genome(g, cfg.genome_config)
    targets = [CTarget(build_c(prog, tmp_path, cc, "-O2"), 1) for cc in find_compilers()]
    try:
        res = open_loop(prog, _ff_reference(g, cfg), targets, [("median70", seq)], strict_nan=True)
        assert all(r.identical for r in res)
    finally:
        for t in targets:
            t.close()


def test_sum_starts_from_int_zero() -> None:
    # sum([-0.0]) is +0.0 in CPython: the generated code must add 0.0 first, not start from x0.
    assert math.copysign(1.0, sum([-0.0])) == 1.0
    cfg = config(1)
    g = genome([(0, "identity", "sum", -0.0, 1.0)], [(-1, 0, 1.0)])
    prog = compile_genome(g, cfg.genome_config)
    assert "s = 0.0 + in[0]" in render(prog, "c")["controller.c"]


def test_python_312_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = config(1)
    g = genome([(0, "identity", "sum", 0.0, 1.0)], [(-1, 0, 1.0)])
    monkeypatch.setattr(sys, "version_info", (3, 12, 0, "final", 0))
    with pytest.raises(UnsupportedInterpreter, match="Neumaier"):
        compile_genome(g, cfg.genome_config)


def test_generated_c_uses_only_allowed_headers_and_no_allocation() -> None:
    from codegen_zoo import make_genome

    g, cfg = make_genome(3, False)
    c = render(compile_genome(g, cfg.genome_config, False), "c", "rover_nn")
    src = c["rover_nn.c"] + c["rover_nn.h"]
    includes = {line.split()[1] for line in src.splitlines() if line.startswith("#include")}
    assert includes == {"<math.h>", "<stdint.h>", "<string.h>", '"rover_nn.h"'}
    import re

    assert not re.search(r"\b(malloc|calloc|realloc|free|alloca|printf)\s*\(", src)
    assert not re.search(r"\[\s*[a-z_]\w*\s*\]\s*;", src.split("_activate(const double *in, double *out)\n{")[-1])
    assert "void rover_nn_activate(const double *in, double *out);" in src
    assert "#define ROVER_NN_NUM_INPUTS" in src and "rover_nn_used_inputs[ROVER_NN_NUM_USED_INPUTS]" in src
    assert BASE_FLAGS[:5] == ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]


def test_where_neat_raises_overflow_the_targets_return_inf(tmp_path: Path) -> None:
    cfg = config(1, 2)
    g = genome([(0, "square", "sum", 0.0, 1.0), (1, "cube", "sum", 0.0, 1.0)], [(-1, 0, 1.0), (-1, 1, 1.0)])
    net = neat.nn.FeedForwardNetwork.create(g, cfg)
    with pytest.raises(OverflowError):
        net.activate([-1e200])
    prog = compile_genome(g, cfg.genome_config)
    path = tmp_path / "m.py"
    path.write_text(render(prog, "micropython")["controller.py"])
    targets = [CTarget(build_c(prog, tmp_path, cc, "-O2"), 2) for cc in find_compilers()] + [PyTarget(path)]
    try:
        for t in targets:
            assert t.activate([-1e200]) == [math.inf, -math.inf]
            assert t.activate([1e120]) == [1e240, math.inf]
    finally:
        for t in targets:
            t.close()


def test_cppcheck_finds_nothing_in_generated_c(tmp_path: Path) -> None:
    import shutil
    import subprocess

    from codegen_zoo import make_genome

    if not shutil.which("cppcheck"):
        pytest.skip("cppcheck not installed")
    for seed, ff in ((1, True), (2, False)):
        g, cfg = make_genome(seed, ff)
        files = render(compile_genome(g, cfg.genome_config, ff), "c", f"g{seed}")
        for name, text in files.items():
            (tmp_path / name).write_text(text)
    proc = subprocess.run(["cppcheck", "--std=c99", "--enable=warning,portability,performance", "--error-exitcode=1",
                           "--inline-suppr", "--quiet", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_interleaved_independent_sums_stay_exact(tmp_path: Path) -> None:
    rng = random.Random(11)
    n_in, n_out, n_hid = 30, 3, 10
    cfg = config(n_in, n_out)
    nodes = [(k, "tanh", "sum" if k % 3 else "mean", rng.gauss(0, 1), rng.gauss(1, 0.3)) for k in range(n_out)]
    nodes += [(100 + h, "identity", "sum", rng.gauss(0, 1), 1.0) for h in range(n_hid)]
    conns = [(-(i + 1), 100 + h, rng.gauss(0, 1)) for h in range(n_hid) for i in rng.sample(range(n_in), 20)]
    conns += [(100 + h, k, rng.gauss(0, 1)) for k in range(n_out) for h in range(n_hid)]
    conns += [(-(i + 1), k, rng.gauss(0, 1)) for k in range(n_out) for i in range(0, n_in, 3)]
    rng.shuffle(conns)
    g = genome(nodes, conns)
    prog = compile_genome(g, cfg.genome_config)
    c = render(prog, "c")["controller.c"]
    assert c.count("independent sums interleaved") == 3  # 8 + 2 hidden sums, then the 3 outputs
    seq = [[rng.gauss(0, 10) for _ in range(n_in)] for _ in range(300)]
    targets = [CTarget(build_c(prog, tmp_path, cc, opt), n_out) for cc in find_compilers() for opt in ("-O0", "-O3")]
    try:
        res = open_loop(prog, _ff_reference(g, cfg), targets, [("wide", seq)], strict_nan=True)
        assert all(r.identical and r.compared == 300 for r in res)
    finally:
        for t in targets:
            t.close()


def _cpu_has_fma() -> bool:
    try:
        return " fma " in f" {Path('/proc/cpuinfo').read_text()} ".replace("\n", " ")
    except OSError:
        return False


def test_fma_contraction_is_the_hazard_the_flags_prevent(tmp_path: Path) -> None:
    """With FMA hardware, gnu99 + -ffp-contract=fast changes bits; the required flags do not."""
    if not _cpu_has_fma() or "gcc" not in find_compilers():
        pytest.skip("needs gcc and an FMA-capable CPU")
    from codegen_zoo import make_genome

    g, cfg = make_genome(4, True, num_inputs=12, num_outputs=3)
    prog = compile_genome(g, cfg.genome_config)
    rng = random.Random(4)
    seq = [[rng.gauss(0, 3) for _ in range(12)] for _ in range(400)]
    ok = CTarget(build_c(prog, tmp_path, "gcc", "-O2", extra_flags=["-march=native"]), 3)
    bad = CTarget(build_c(prog, tmp_path, "gcc", "-O2", extra_flags=["-march=native", "-std=gnu99",
                                                                      "-ffp-contract=fast"]), 3)
    try:
        good_res, bad_res = open_loop(prog, _ff_reference(g, cfg), [ok, bad], [("fma", seq)])
        assert good_res.identical
        assert not bad_res.identical
    finally:
        ok.close()
        bad.close()
