"""The genome compiler's zoo through every numeric mode and every real target, bit for bit.

This is issue 4's "done when" for the zoo (the shipped walker genome is test_numerics_genomes.py):
host C (gcc and clang), Cortex-M4 (and M0 for fixed point) in Unicorn and the real MicroPython VM
(``.py`` and mpy-cross ``.mpy``) give exactly the bits of the mode's Python reference:
- portable float64: host gcc/clang, Cortex-M4 (-O2, -Os), MicroPython VM (.py, .mpy);
- float32: host gcc/clang, Cortex-M4F (-O2, -Os) against the numpy float32 reference;
- fixed Q15.16 and Q19.12: host gcc/clang, Cortex-M4, Cortex-M0, MicroPython VM (.py, .mpy, and
  zero heap allocation in ``activate_into``) against the exact-integer reference.
NaN equals NaN (``verify_modes.same``: IEEE-754 leaves a NaN's sign and payload open).

The zoo is tests/codegen's: the grid (one node per activation x aggregation pair, built as
``codegen_zoo.grid_genome`` builds) and the genomes grown with neat-python's mutation operators
(``codegen_zoo.make_genome``, seeds 0..13, feed-forward and recurrent, disabled genes, orphans).
Fixed point refuses sin, exp, log, inv and median, so most grown genomes are refused there (checked:
"unsupported" plus the names); to keep recurrent and orphan structure covered in fixed point, each
grown genome also has a twin with those functions swapped for supported ones.

Fast because batched (``codegen.numerics.verify_batch``): one build per target and flag set for
all genomes of a mode, one emulation per chunk of steps, one VM run for all modules.
"""

from __future__ import annotations

import dataclasses
import math
import random
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "codegen"))
from codegen_zoo import ALL_ACTIVATIONS, ALL_AGGREGATIONS, make_genome, zoo_config_text, zoo_grid  # noqa: E402

from codegen.ir import Program, compile_genome  # noqa: E402
from codegen.numerics import fixed as fx  # noqa: E402
from codegen.numerics import verify_batch as vb  # noqa: E402
from codegen.numerics import verify_modes as vm_  # noqa: E402
from codegen.numerics.render_modes import ModeSpec, check_supported, render_c, render_micropython  # noqa: E402
from codegen.targets import cortex_m  # noqa: E402
from codegen.targets import micropython_vm as mpvm  # noqa: E402
from codegen.targets.errors import UnsupportedError  # noqa: E402
from codegen.verify import SPECIAL_VALUES  # noqa: E402
from toolkit.neat_config import config_from_text  # noqa: E402
from toolkit.sources import validate_genome  # noqa: E402

ZOO_SEEDS = range(14)  # as tests/codegen/test_zoo.py
FIXED_SWAP = {"sin": "tanh", "exp": "sigmoid", "log": "softplus", "inv": "identity"}
MODES = {
    "float64-portable": ModeSpec("float64", "portable"),
    "float32": ModeSpec("float32", "portable"),
    "fixed-Q15.16": ModeSpec("fixed"),
    "fixed-Q19.12": ModeSpec("fixed", frac_bits=12, table_bits=6),
}
TARGETS = {  # mode -> targets; "cc:opt", "cortex-mN:opt", "vm", "vm-mpy"
    "float64-portable": ["gcc:-O2", "clang:-O2", "gcc:-O0", "cortex-m4:-O2", "cortex-m4:-Os", "vm", "vm-mpy"],
    "float32": ["gcc:-O2", "clang:-O2", "clang:-O0", "cortex-m4:-O2", "cortex-m4:-Os"],
    "fixed-Q15.16": ["gcc:-O2", "clang:-O2", "cortex-m4:-O2", "cortex-m0:-O2", "cortex-m0:-Os", "vm", "vm-mpy"],
    "fixed-Q19.12": ["gcc:-O2", "cortex-m0:-Os", "vm"],
}


@dataclass
class Member:
    name: str
    program: Program
    traces: list[list[list[float]]]  # float64 input vectors; reset before each trace


def _traces(program: Program, seed: int) -> list[list[list[float]]]:
    """A random trace (consecutive steps: recurrent state evolves) and a special-value trace."""
    rng = random.Random(seed)
    n = program.num_inputs
    rand = [[rng.gauss(0.0, rng.choice((1e-3, 0.1, 0.5, 1.0, 3.0, 10.0, 1e3))) for _ in range(n)] for _ in range(16)]
    special = [[0.0] * n, [-0.0] * n, [math.nan] * n, [math.inf] * n, [-math.inf] * n]
    for i in program.used_inputs:
        for sv in rng.sample(SPECIAL_VALUES, 3):
            v = [rng.gauss(0.0, 1.0) for _ in range(n)]
            v[i] = sv
            special.append(v)
    special += [[rng.choice(SPECIAL_VALUES) if rng.random() < 0.4 else rng.gauss(0.0, 1.5) for _ in range(n)]
                for _ in range(20)]
    return [rand, special]


def _fixed_twin(program: Program) -> Program:
    nodes = [dataclasses.replace(nd, activation=FIXED_SWAP.get(nd.activation, nd.activation),
                                 aggregation="mean" if nd.aggregation == "median" else nd.aggregation)
             for nd in program.nodes]
    return dataclasses.replace(program, nodes=nodes)


@pytest.fixture(scope="module")
def zoo() -> list[Member]:
    members: list[Member] = []
    grid_config = config_from_text(zoo_config_text(True, num_inputs=7, num_outputs=1, num_hidden=0))
    for i, j, act, agg, g in zoo_grid(grid_config):
        validate_genome(g, grid_config, True)
        prog = compile_genome(g, grid_config.genome_config, True)
        members.append(Member(f"grid-{act}-{agg}", prog, _traces(prog, i * 7 + j)))
    for seed in ZOO_SEEDS:
        for ff in (True, False):
            g, cfg = make_genome(seed, ff)
            validate_genome(g, cfg, ff)
            prog = compile_genome(g, cfg.genome_config, ff)
            name = f"zoo-{seed}-{'ff' if ff else 'rec'}"
            members.append(Member(name, prog, _traces(prog, 100 + seed)))
            members.append(Member(name + "-fixed-twin", _fixed_twin(prog), _traces(prog, 200 + seed)))
    return members


def _supported(members: list[Member], spec: ModeSpec) -> list[Member]:
    out = []
    for m in members:
        try:
            check_supported(m.program, spec)
        except UnsupportedError:
            continue
        out.append(m)
    return out


@dataclass
class Batch:
    spec: ModeSpec
    members: list[Member]
    jobs: list[vb.Job]
    reference: list[list[list[Any]]]


_BATCHES: dict[str, Batch] = {}


def _batch(zoo: list[Member], mode: str) -> Batch:
    if mode not in _BATCHES:
        spec = MODES[mode]
        members = _supported(zoo, spec)
        jobs: list[vb.Job] = []
        ref: list[list[list[Any]]] = []
        for k, m in enumerate(members):
            conv = vm_.convert_traces(m.traces, spec)
            jobs += [(k, t) for t in conv]
            ref += vm_.reference_outputs(m.program, spec, conv)
        _BATCHES[mode] = Batch(spec, members, jobs, ref)
    return _BATCHES[mode]


def test_zoo_covers_every_builtin_in_every_mode(zoo: list[Member]) -> None:
    grown = [m for m in zoo if m.name.startswith("zoo") and not m.name.endswith("twin")]
    for rec in (False, True):
        progs = [m.program for m in grown if m.program.recurrent == rec]
        assert set().union(*(p.activations() for p in progs)) == set(ALL_ACTIVATIONS)
        assert set().union(*(p.aggregations() for p in progs)) == set(ALL_AGGREGATIONS)
    assert any(m.program.report.orphan_nodes for m in grown if not m.program.recurrent)
    assert any(m.program.report.enabled_connections < m.program.report.genome_connections for m in grown)
    # Every float mode takes the whole zoo; fixed point takes every supported pair of the grid, the
    # twins (all structures, recurrent included) and the grown genomes without refused functions.
    for mode in ("float64-portable", "float32"):
        assert len(_batch(zoo, mode).members) == len(zoo)
    fixed = _batch(zoo, "fixed-Q15.16").members
    names = {m.name for m in fixed}
    n_act = len(fx.SUPPORTED_ACTIVATIONS)
    assert sum(m.name.startswith("grid-") for m in fixed) == n_act * (len(ALL_AGGREGATIONS) - 1)
    assert all(f"zoo-{s}-{k}-fixed-twin" in names for s in ZOO_SEEDS for k in ("ff", "rec"))
    assert set().union(*(m.program.activations() for m in fixed)) == set(fx.SUPPORTED_ACTIVATIONS)
    assert set().union(*(m.program.aggregations() for m in fixed)) == set(fx.SUPPORTED_AGGREGATIONS)
    assert any(m.program.state_nodes() for m in fixed)


def test_fixed_refuses_the_rest_of_the_zoo_naming_each_function(zoo: list[Member]) -> None:
    spec = MODES["fixed-Q15.16"]
    refused = [m for m in zoo if m not in _batch(zoo, "fixed-Q15.16").members]
    assert len(refused) >= 42  # grid: 4 activations x 7 aggregations + 14 x median; plus grown genomes
    for m in refused:
        bad = sorted((m.program.activations() - fx.SUPPORTED_ACTIVATIONS)
                     | (m.program.aggregations() - fx.SUPPORTED_AGGREGATIONS))
        assert bad, m.name
        for render in (check_supported, render_c, render_micropython):
            with pytest.raises(UnsupportedError) as err:
                render(m.program, spec)
            msg = str(err.value)
            assert "unsupported" in msg and all(b in msg for b in bad), (m.name, msg)


def _available(target: str) -> str | None:
    """Why ``target`` cannot run here, or None."""
    tool = target.split(":")[0]
    if tool in ("gcc", "clang"):
        return None if shutil.which(tool) else f"{tool} not installed"
    if tool.startswith("cortex-m"):
        return None if cortex_m.toolchain_available(tool) else "arm-none-eabi-gcc/unicorn/pyelftools missing"
    if tool == "vm-mpy":
        try:
            import mpy_cross  # noqa: F401
        except ImportError:
            return "mpy-cross not installed"
    return None if mpvm.available() else "MicroPython VM not installed (npm ci)"


def _run_target(b: Batch, target: str, heap: dict[int, int] | None = None) -> list[list[list[Any]]]:
    tool, _, opt = target.partition(":")
    programs = [m.program for m in b.members]
    if tool in ("gcc", "clang"):
        return vb.host_outputs_batch(programs, b.spec, b.jobs, cc=tool, opt=opt)
    if tool.startswith("cortex-m"):
        return vb.cortex_m_outputs_batch(programs, b.spec, b.jobs, tool, opt=opt)
    return vb.vm_outputs_batch(programs, b.spec, b.jobs, mpy=tool == "vm-mpy", heap=heap)


CASES = [(mode, target) for mode, targets in TARGETS.items() for target in targets]


@pytest.mark.parametrize(("mode", "target"), CASES, ids=[f"{m}-{t}" for m, t in CASES])
def test_zoo_is_bit_identical_on_target(zoo: list[Member], mode: str, target: str) -> None:
    why = _available(target)
    if why:
        pytest.skip(why)
    b = _batch(zoo, mode)
    heap: dict[int, int] | None = {} if b.spec.numeric == "fixed" and target.startswith("vm") else None
    got = _run_target(b, target, heap)
    assert len(got) == len(b.reference)
    failures = []
    for j, (idx, _trace) in enumerate(b.jobs):
        mm = vm_.first_mismatch([b.reference[j]], [got[j]], b.spec)
        if mm:
            failures.append(f"{b.members[idx].name}: {mm}")
    assert not failures, f"{mode} on {target}: {len(failures)} traces differ:\n" + "\n".join(failures[:20])
    if heap is not None:
        assert set(heap) == set(range(len(b.members)))
        assert not {b.members[i].name: n for i, n in heap.items() if n}, heap


@pytest.mark.parametrize("mode", list(MODES))
def test_zoo_inputs_exercise_the_networks(zoo: list[Member], mode: str) -> None:
    """The comparison is not vacuous: most outputs are finite, non-zero and vary between inputs."""
    b = _batch(zoo, mode)
    vals = [float(x) if b.spec.numeric != "fixed" else fx.dequantize(int(x), b.spec.frac_bits)
            for t in b.reference for row in t for x in row]
    finite = [v for v in vals if math.isfinite(v)]
    assert len(vals) > 5000
    assert len(finite) > 0.8 * len(vals) and sum(v != 0.0 for v in finite) > 0.6 * len(vals)
    if b.spec.numeric != "fixed":
        assert len(finite) < len(vals)  # NaN/inf outputs occur, and are compared too
    assert len({vm_.word(x, b.spec) for t in b.reference for row in t for x in row}) > 0.3 * len(vals)


def test_batched_build_matches_one_program_builds(zoo: list[Member]) -> None:
    """The batch harness dispatches to the right controller: same bits as a per-program build."""
    if not shutil.which("gcc"):
        pytest.skip("gcc not installed")
    b = _batch(zoo, "fixed-Q15.16")
    picks = [k for k, m in enumerate(b.members) if m.program.recurrent][:2]
    programs = [b.members[k].program for k in picks]
    jobs = [(n, t) for n, k in enumerate(picks) for i, t in b.jobs if i == k]
    got = vb.host_outputs_batch(programs, b.spec, jobs)
    for n, k in enumerate(picks):
        single = vm_.host_outputs(b.members[k].program, b.spec, [t for i, t in b.jobs if i == k])
        assert [g for (i, _t), g in zip(jobs, got, strict=True) if i == n] == single


def test_fixed_orphan_mean_node_builds_under_werror() -> None:
    """Regression (found by the zoo): a fixed-point program whose only mean node has no links used to
    fail the -Wall -Werror build ('<name>_fx_div_n defined but not used')."""
    from codegen.ir import Link, Node, Ref

    if not shutil.which("gcc"):
        pytest.skip("gcc not installed")
    nodes = [Node(0, "identity", "mean", 0.25, 1.5, ()),
             Node(1, "tanh", "sum", -0.5, 1.0, (Link(Ref("input", -1, 0), 0.75), Link(Ref("node", 0, 0), 2.0)))]
    prog = Program(recurrent=False, input_keys=[-1], output_keys=[0, 1], nodes=nodes,
                   outputs=[Ref("node", 0, 0), Ref("node", 1, 1)], used_inputs=[0],
                   reference={"neat_python": "test", "implementation": "CPython", "python": "3.11"})
    spec = ModeSpec("fixed")
    traces = vm_.convert_traces([[[0.0], [1.0], [-3.0], [math.nan]]], spec)
    ref = vm_.reference_outputs(prog, spec, traces)
    assert ref[0][0] == [fx.quantize(0.25, 16), ref[0][0][1]]
    assert vm_.first_mismatch(ref, vm_.host_outputs(prog, spec, traces), spec) is None
    if cortex_m.toolchain_available("cortex-m0"):
        _, res = cortex_m.build_and_run(render_c(prog, spec), "cortex-m0", traces, 1, 2, ctype="int32_t", count=False)
        assert vm_.first_mismatch(ref, [r.outputs for r in res], spec) is None


def test_fixed_table_limit_names_the_way_out() -> None:
    """Q7.24 has no sigmoid/tanh table that interpolates inside int32 at any table_bits (<= 12): the
    error says to lower frac_bits; F <= 22 with 12 table bits takes every table."""
    for tb in (8, 12):
        with pytest.raises(UnsupportedError, match="lower frac_bits"):
            fx.FixedSpec(24, tb).table("sigmoid")
    for act in fx.TABLE_SPECS:
        fx.FixedSpec(22, 12).table(act)
