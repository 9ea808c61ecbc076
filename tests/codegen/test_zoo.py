"""Export + bit-exact verification over a zoo of genomes, for C (gcc and clang, -O0 and -O3) and for
the MicroPython module under CPython.

The zoo has two parts: a grid with one node per (activation, aggregation) pair, so every built-in
meets special values directly, and genomes grown with neat-python's own mutation operators
(feed-forward and recurrent, with disabled genes and orphan nodes). All C controllers of the zoo
are linked into one harness per compiler and flag set, to keep the test fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import neat
import pytest
from codegen_multi import build_multi, run_multi
from codegen_zoo import ALL_ACTIVATIONS, ALL_AGGREGATIONS, make_genome, zoo_config_text, zoo_grid

from codegen.ir import Program, compile_genome
from codegen.render import render
from codegen.verify import (
    PyTarget,
    bits,
    compare_bits,
    default_sequences,
    find_compilers,
)
from toolkit.neat_config import config_from_text
from toolkit.sources import validate_genome

ZOO_SEEDS = range(14)


@dataclass
class Case:
    name: str
    genome: neat.DefaultGenome
    config: neat.Config
    feed_forward: bool
    program: Program
    sequences: list[tuple[str, list[list[float]]]]
    expected: list[list[list[float] | None]]  # per sequence, per step; None where neat-python raised

    def network(self):
        if self.feed_forward:
            return neat.nn.FeedForwardNetwork.create(self.genome, self.config)
        return neat.nn.RecurrentNetwork.create(self.genome, self.config)


def _reference(case_net, recurrent: bool, seq: list[list[float]], make) -> list[list[float] | None]:
    net = make()
    out: list[list[float] | None] = []
    for vec in seq:
        try:
            out.append([float(v) for v in net.activate(vec)])
        except OverflowError:
            out.append(None)
            net = make()
    return out


def _make_case(name: str, genome, config, ff: bool, seed: int, random_count: int) -> Case:
    validate_genome(genome, config, ff)
    program = compile_genome(genome, config.genome_config, ff)
    sequences = default_sequences(program, seed, random_count)
    case = Case(name, genome, config, ff, program, sequences, [])
    case.expected = [_reference(None, not ff, seq, case.network) for _n, seq in sequences]
    return case


@pytest.fixture(scope="module")
def zoo() -> list[Case]:
    cases: list[Case] = []
    grid_config = config_from_text(zoo_config_text(True, num_inputs=7, num_outputs=1, num_hidden=0))
    for i, j, act, agg, g in zoo_grid(grid_config):
        cases.append(_make_case(f"grid-{act}-{agg}", g, grid_config, True, i * 7 + j, 30))
    for seed in ZOO_SEEDS:
        for ff in (True, False):
            g, cfg = make_genome(seed, ff)
            cases.append(_make_case(f"zoo-{seed}-{'ff' if ff else 'rec'}", g, cfg, ff, seed, 120))
    return cases


def test_zoo_covers_every_builtin_and_both_network_kinds(zoo: list[Case]) -> None:
    grown = [c for c in zoo if c.name.startswith("zoo")]
    for ff in (True, False):
        progs = [c.program for c in grown if c.feed_forward == ff]
        assert set().union(*(p.activations() for p in progs)) == set(ALL_ACTIVATIONS)
        assert set().union(*(p.aggregations() for p in progs)) == set(ALL_AGGREGATIONS)
    assert any(c.program.report.orphan_nodes for c in grown if c.feed_forward)
    assert any(c.program.report.enabled_connections < c.program.report.genome_connections for c in grown)
    assert any(c.program.state_nodes() for c in grown if not c.feed_forward)
    assert any(ref.kind == "zero" for c in grown if not c.feed_forward for n in c.program.nodes
               for ref in [lk.source for lk in n.links])
    # neat-python really raises OverflowError somewhere in the zoo (square/cube of huge values).
    assert any(out is None for c in zoo for exp in c.expected for out in exp)


def _check(case: Case, got_by_seq: list[list[list[int]]], label: str) -> int:
    nan_only = 0
    for (seq_name, seq), expected, got in zip(case.sequences, case.expected, got_by_seq, strict=True):
        for step, (vec, exp, g) in enumerate(zip(seq, expected, got, strict=True)):
            if exp is None:
                continue
            same, only_nan = compare_bits([bits(x) for x in exp], g)
            assert same, (f"{label} {case.name} {seq_name} step {step}: inputs {[x.hex() for x in vec]} "
                          f"neat {[f'{bits(x):016x}' for x in exp]} got {[f'{b:016x}' for b in g]}")
            nan_only += only_nan
    return nan_only


COMPILERS = find_compilers()


@pytest.mark.parametrize("opt", ["-O0", "-O3"])
@pytest.mark.parametrize("compiler", COMPILERS or [pytest.param("gcc", marks=pytest.mark.skip("no C compiler"))])
def test_c_target_is_bit_identical(zoo: list[Case], tmp_path: Path, compiler: str, opt: str) -> None:
    exe = build_multi([c.program for c in zoo], tmp_path, compiler, opt)
    script = []
    for idx, case in enumerate(zoo):
        for (_n, seq), expected in zip(case.sequences, case.expected, strict=True):
            script.append(("r", idx, None))
            for vec, exp in zip(seq, expected, strict=True):
                script.append(("a", idx, vec))
                if exp is None:
                    script.append(("r", idx, None))
    outs = iter(run_multi(exe, script))
    for case in zoo:
        got_by_seq = [[next(outs) for _ in seq] for _n, seq in case.sequences]
        _check(case, got_by_seq, f"{compiler} {opt}")


def test_both_compilers_are_installed() -> None:
    """The issue requires gcc *and* clang; a machine with one of them must not pass silently."""
    assert COMPILERS == ["gcc", "clang"], f"found only {COMPILERS}"


def test_micropython_target_is_bit_identical_under_cpython(zoo: list[Case], tmp_path: Path) -> None:
    for idx, case in enumerate(zoo):
        path = tmp_path / f"m{idx}.py"
        path.write_text(render(case.program, "micropython", "controller")["controller.py"])
        mod = PyTarget(path)
        got_by_seq = []
        for (_n, seq), expected in zip(case.sequences, case.expected, strict=True):
            mod.reset()
            got = []
            for vec, exp in zip(seq, expected, strict=True):
                got.append(mod.activate_bits(vec))
                if exp is None:
                    mod.reset()
            got_by_seq.append(got)
        _check(case, got_by_seq, "micropython")
