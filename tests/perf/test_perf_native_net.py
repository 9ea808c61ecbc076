"""toolkit.native_net: the native interpreter computes what neat-python's networks compute, bit for bit.

Compared against neat-python 2.0.0's own `FeedForwardNetwork` / `RecurrentNetwork` over: the codegen
zoo (one node per activation x aggregation, and genomes grown with neat's mutation operators, feed-
forward and recurrent, with orphans, disabled genes and OverflowError cases), neat-python's reference
genomes, an evolved 730-input population (random, NaN/inf and special inputs), single-genome and
lockstep population evaluation, and whole episodes through `evaluate_genome` with native on and off.
NaN results must be NaN on both sides; their sign/payload may differ (docs/compiler.md, limit 2).
"""

from __future__ import annotations

import copy
import math
import random
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import neat
import numpy as np
import pytest

from codegen.verify import bits, compare_bits, default_sequences
from sim.native import build as native_build
from toolkit import native_net
from toolkit.neat_config import config_from_text, render_config

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "codegen"))

from codegen_zoo import ALL_ACTIVATIONS, ALL_AGGREGATIONS, grid_genome, make_genome, zoo_config_text  # noqa: E402

pytestmark = pytest.mark.skipif(native_net.library() is None, reason="no C compiler: native evaluation unavailable")

SPECIAL = [0.0, -0.0, 1.0, -1.0, math.inf, -math.inf, math.nan, -math.nan, 1e308, -1e308, 5e-324, -5e-324,
           2.2250738585072014e-308, 1e-300, 60.0, -60.0, 3.4, -3.4, 1e-7, 1e154, -1e154, 1e103, -1e103, 0.5]


def _neat_net(genome: Any, config: Any) -> Any:
    if config.genome_config.feed_forward:
        return neat.nn.FeedForwardNetwork.create(genome, config)
    return neat.nn.RecurrentNetwork.create(genome, config)


def _run(net: Any, seq: list[list[float]]) -> list[list[float] | None]:
    """Outputs per step, None where the network raised OverflowError. No reset after a raise:
    the native network must be left in the same (partially updated) state as neat's."""
    out: list[list[float] | None] = []
    for vec in seq:
        try:
            out.append([float(v) for v in net.activate(vec)])
        except OverflowError:
            out.append(None)
    return out


def _same(expected: list[list[float] | None], got: list[list[float] | None], label: str,
          seq: list[list[float]]) -> None:
    for step, (e, g) in enumerate(zip(expected, got, strict=True)):
        if e is None or g is None:
            assert e is None and g is None, f"{label} step {step}: neat raised {e is None}, native raised {g is None}"
            continue
        ok, _nan = compare_bits([bits(x) for x in e], [bits(x) for x in g])
        assert ok, (f"{label} step {step}: inputs {[x.hex() for x in seq[step]]} neat {[x.hex() for x in e]} "
                    f"native {[x.hex() for x in g]}")


def _sequences(genome: Any, config: Any, seed: int, count: int) -> list[list[float]]:
    from codegen.ir import compile_genome

    program = compile_genome(genome, config.genome_config, config.genome_config.feed_forward)
    seqs = default_sequences(program, seed, count)
    rng = random.Random(seed)
    n = len(config.genome_config.input_keys)
    extra = [[rng.choice(SPECIAL) if rng.random() < 0.5 else rng.gauss(0, 10 ** rng.randint(-3, 3)) for _ in range(n)]
             for _ in range(40)]
    return [v for _name, seq in seqs for v in seq] + extra


@pytest.fixture(scope="module")
def zoo() -> list[tuple[str, Any, Any]]:
    cases: list[tuple[str, Any, Any]] = []
    grid_config = config_from_text(zoo_config_text(True, num_inputs=7, num_outputs=1, num_hidden=0))
    for i, act in enumerate(ALL_ACTIVATIONS):
        for j, agg in enumerate(ALL_AGGREGATIONS):
            n_links = (i + j) % 8 if agg == "median" else (i + j) % 5  # 0 links too: empty aggregations
            cases.append((f"grid-{act}-{agg}", grid_genome(act, agg, n_links, 1000 + 10 * i + j, grid_config),
                          grid_config))
    for seed in range(14):
        for ff in (True, False):
            g, cfg = make_genome(seed, ff)
            cases.append((f"zoo-{seed}-{'ff' if ff else 'rec'}", g, cfg))
    return cases


def test_library_is_built_with_the_exactness_flags() -> None:
    lib = native_net.library()
    assert lib is not None and lib.path.parent == native_build.cache_dir()
    assert "-ffp-contract=off" in native_net.CFLAGS and not any("fast-math" in f and "no" not in f
                                                                 for f in native_net.CFLAGS)
    assert set(lib.act_id) == set(ALL_ACTIVATIONS)  # every built-in activation, from the compiler's template
    assert set(lib.agg_id) == set(ALL_AGGREGATIONS)


def test_zoo_single_network_bit_identical(zoo: list[tuple[str, Any, Any]]) -> None:
    raised = 0
    for idx, (name, genome, config) in enumerate(zoo):
        seq = _sequences(genome, config, idx, 40)
        ref = _neat_net(genome, config)
        nat = native_net.NativeNetwork(_neat_net(genome, config))
        expected = _run(ref, seq)
        _same(expected, _run(nat, seq), name, seq)
        raised += sum(e is None for e in expected)
        # reset gives a fresh network's behaviour
        nat.reset()
        _same(_run(_neat_net(genome, config), seq[:10]), _run(nat, seq[:10]), f"{name} after reset", seq)
    assert raised > 0  # the zoo reaches neat's OverflowError (z ** 2 / z ** 3), and native raises there too


def test_zoo_lockstep_population_bit_identical(zoo: list[tuple[str, Any, Any]]) -> None:
    groups: dict[int, list[tuple[str, Any, Any]]] = {}
    for case in zoo:
        groups.setdefault(len(case[2].genome_config.input_keys), []).append(case)
    for cases in groups.values():
        refs = [_neat_net(g, c) for _n, g, c in cases]
        pop = native_net.NativePopulation([_neat_net(g, c) for _n, g, c in cases], strict=False)
        assert pop.native_count == len(cases)
        seqs = [_sequences(g, c, i, 25) for i, (_n, g, c) in enumerate(cases)]
        steps = min(len(s) for s in seqs)
        for t in range(steps):
            obs = np.array([s[t] for s in seqs])
            got = pop.activate(obs)
            for gi, ref in enumerate(refs):
                try:
                    exp = [float(v) for v in ref.activate(seqs[gi][t])]
                except OverflowError:
                    assert pop.raised[gi], f"{cases[gi][0]} step {t}: neat raised, native did not"
                    continue
                assert not pop.raised[gi]
                ok, _ = compare_bits([bits(x) for x in exp], [bits(x) for x in got[gi].tolist()])
                assert ok, f"{cases[gi][0]} step {t}: neat {exp} native {got[gi].tolist()}"


def _signed_zero_genome(seed: int, config: neat.Config, act: str, aggs: tuple[str, str],
                        n_links: int = 4) -> neat.DefaultGenome:
    """Two outputs reading every input with weights +-1, bias -0.0: a -0.0 reaches the output only if
    every sum starts from 0.0 as CPython's does and max/min/maxabs keep the first of equal items."""
    rng = random.Random(seed)
    gc = config.genome_config
    g = neat.DefaultGenome(seed)
    for o in gc.output_keys:
        node = neat.genes.DefaultNodeGene(o)
        node.bias, node.response = -0.0, rng.choice((1.0, -1.0))
        node.activation, node.aggregation, node.time_constant = act, aggs[o], 1.0
        g.nodes[o] = node
        keys = list(gc.input_keys)
        rng.shuffle(keys)
        for j, i in enumerate(keys[:n_links]):
            cg = neat.genes.DefaultConnectionGene((i, o), innovation=100 * o + j)
            cg.weight, cg.enabled = rng.choice((1.0, -1.0)), True
            g.connections[cg.key] = cg
    return g


@pytest.mark.parametrize("feed_forward", [True, False])
def test_signed_zeros_through_single_pair_and_quad_paths(feed_forward: bool) -> None:
    config = config_from_text(zoo_config_text(feed_forward, num_inputs=4, num_outputs=2, num_hidden=0))
    genomes = []
    for s, act in enumerate(("identity", "relu", "lelu", "clamped", "abs", "cube")):
        for t, aggs in enumerate([("sum", "sum"), ("mean", "sum"), ("sum", "mean"), ("max", "min"),
                                  ("maxabs", "product"), ("median", "sum")]):
            for n_links in (1, 2, 4):
                genomes.append(_signed_zero_genome(100 * s + 10 * t + n_links, config, act, aggs, n_links))
    plans = [native_net._Plan(_neat_net(g, config), native_net.library()) for g in genomes]
    assert sum(p.n_pairs for p in plans) >= 10  # the interleaved sum paths are exercised
    vals = (0.0, -0.0)
    seq = [[a, b, c, d] for a in vals for b in vals for c in vals for d in vals]
    seq += [[0.0, -0.0, 1.0, -1.0], [math.inf, -0.0, 0.0, 1.0], [math.nan, 0.0, -0.0, 0.0]] + seq
    refs = [_neat_net(g, config) for g in genomes]
    expected = [_run(r, seq) for r in refs]
    for gi, g in enumerate(genomes):
        _same(expected[gi], _run(native_net.NativeNetwork(_neat_net(g, config)), seq), f"genome {gi}", seq)
    pop = native_net.NativePopulation([_neat_net(g, config) for g in genomes])
    for t, vec in enumerate(seq):
        got = pop.activate(np.array([vec] * len(genomes)))
        for gi in range(len(genomes)):
            exp = expected[gi][t]
            assert exp is not None and [bits(x) for x in exp] == [bits(x) for x in got[gi]], f"genome {gi} step {t}"
    assert any(bits(x) == bits(-0.0) for e in expected for out in e if out for x in out)


def test_median_nan_order_and_empty_aggregations() -> None:
    """median of 3..63 links with NaNs lands where CPython's sort puts it; every aggregation of 0 links."""
    config = config_from_text(zoo_config_text(True, num_inputs=63, num_outputs=1, num_hidden=0))
    rng = random.Random(5)
    for n_links in (3, 4, 7, 31, 62, 63):
        g = grid_genome("identity", "median", n_links, n_links, config)
        ref = _neat_net(g, config)
        nat = native_net.NativeNetwork(_neat_net(g, config))
        seq = [[rng.choice((math.nan, -math.nan, 0.0, -0.0, math.inf, rng.gauss(0, 1))) for _ in range(63)]
               for _ in range(60)]
        _same(_run(ref, seq), _run(nat, seq), f"median-{n_links}", seq)


def test_median_over_64_links_falls_back_to_neat() -> None:
    config = config_from_text(zoo_config_text(True, num_inputs=70, num_outputs=1, num_hidden=0))
    g = grid_genome("identity", "median", 64, 1, config)
    net = _neat_net(g, config)
    assert native_net.native_network(net) is net
    assert "median over 64" in (native_net.supported(net) or "")


def test_reference_genomes_bit_identical() -> None:
    from toolkit.sources import load_source

    data = ROOT / "tests" / "data" / "reference-genomes"
    loaded = [load_source(data / "bipedal-walker" / "winner-feedforward.pickle",
                          data / "bipedal-walker" / "config-feedforward"),
              load_source(data / "xor-json" / "xor_winner.json")]
    for i, lg in enumerate(loaded):
        seq = _sequences(lg.genome, lg.config, i, 150)
        nat = native_net.native_network(lg.network())
        assert isinstance(nat, native_net.NativeNetwork)
        _same(_run(lg.network(), seq), _run(nat, seq), f"reference genome {i}", seq)


@pytest.fixture(scope="module")
def wide_population() -> tuple[list[Any], Any]:
    """30 genomes of the 730-input indoor config (full_direct), 3 generations evolved."""
    from toolkit import neat_speedups

    config = config_from_text(render_config("indoor", num_inputs=730, pop_size=30))
    with neat_speedups.installed():
        pop = neat.Population(config, seed=1)

        def fitness(genomes: list[tuple[int, Any]], cfg: Any) -> None:
            for _, g in genomes:
                g.fitness = math.sin(math.fsum(c.weight for c in g.connections.values()))

        pop.run(fitness, 3)
    return list(pop.population.values()), config


def _wide_observations(rng: np.random.Generator, steps: int, n: int) -> np.ndarray:
    obs = rng.uniform(0.0, 1.0, size=(steps, n, 730))
    specials = np.array(SPECIAL)
    mask = rng.random(obs.shape) < 0.02  # sprinkle NaN/inf/huge/subnormal values
    obs[mask] = rng.choice(specials, size=int(mask.sum()))
    obs[0, :, :] = np.nan
    obs[1, :, :] = np.inf
    obs[2, :, ::2] = -np.inf
    return obs


def test_evolved_730_input_population_bit_identical(wide_population: tuple[list[Any], Any]) -> None:
    genomes, config = wide_population
    assert any(len(_neat_net(g, config).node_evals) > 2 for g in genomes)  # hidden nodes evolved
    refs = [_neat_net(g, config) for g in genomes]
    singles = [native_net.NativeNetwork(_neat_net(g, config)) for g in genomes]
    pop = native_net.NativePopulation([_neat_net(g, config) for g in genomes])
    assert pop.native_count == len(genomes)
    assert sum(p.n_pairs for p in [native_net._Plan(r, native_net.library()) for r in refs]) >= len(genomes)
    obs = _wide_observations(np.random.default_rng(3), 12, len(genomes))
    for t in range(obs.shape[0]):
        got = pop.activate(obs[t])
        for g, (ref, single) in enumerate(zip(refs, singles, strict=True)):
            row = obs[t, g].tolist()
            exp = [bits(x) for x in ref.activate(row)]
            for label, vals in (("population", got[g].tolist()), ("single list", single.activate(row)),
                                ("single array", single.activate_array(obs[t, g]).tolist())):
                ok, _ = compare_bits(exp, [bits(x) for x in vals])
                assert ok, f"{label} genome {g} step {t}"
    assert pop.activate(obs[5]).tobytes() == pop.activate(obs[5]).tobytes()  # feed-forward: stateless


def test_recurrent_730_input_population_and_partial_reset() -> None:
    text = render_config("indoor", num_inputs=730, pop_size=8).replace(
        "feed_forward            = True", "feed_forward            = False")
    config = config_from_text(text)
    assert not config.genome_config.feed_forward
    genomes = list(neat.Population(config, seed=4).population.values())
    rng = random.Random(2)
    gc = config.genome_config
    for g in genomes:  # add recurrent structure: self loops and output -> output links
        for o in gc.output_keys:
            for src in (o, 1 - o):
                cg = gc.connection_gene_type((src, o), innovation=10_000 + 10 * o + src)
                cg.weight, cg.enabled = rng.gauss(0, 1), True
                g.connections[cg.key] = cg
    refs = [_neat_net(g, config) for g in genomes]
    pop = native_net.NativePopulation([_neat_net(g, config) for g in genomes])
    obs = _wide_observations(np.random.default_rng(5), 10, len(genomes))
    obs[:3] = np.random.default_rng(6).uniform(0, 1, size=(3, len(genomes), 730))
    for t in range(obs.shape[0]):
        if t == 6:  # genomes 0 and 3 start a new episode; the others keep their state
            pop.reset([0, 3])
            refs[0].reset()
            refs[3].reset()
        got = pop.activate(obs[t])
        for g, ref in enumerate(refs):
            ok, _ = compare_bits([bits(x) for x in ref.activate(obs[t, g].tolist())], [bits(x) for x in got[g]])
            assert ok, f"recurrent genome {g} step {t}"


def test_unsupported_functions_fall_back_to_neat(zoo: list[tuple[str, Any, Any]]) -> None:
    genome = copy.deepcopy(next(c for c in zoo if c[0] == "zoo-3-ff")[1])  # the fixture is shared
    config = config_from_text(zoo_config_text(True))

    def mine(z: float) -> float:
        return z * 0.5

    config.genome_config.add_activation("mine", mine)
    config.genome_config.activation_options = ["mine"]
    genome.nodes[0].activation = "mine"
    net = _neat_net(genome, config)
    assert native_net.native_network(net) is net
    assert "not a neat-python built-in" in (native_net.supported(net) or "")
    other = next(c for c in zoo if c[0] == "zoo-4-ff")
    pop = native_net.NativePopulation([net, _neat_net(other[1], other[2])], strict=False)
    assert pop.fallback == [0] and pop.native_count == 1
    seq = _sequences(other[1], other[2], 1, 20)
    ref_a, ref_b = _neat_net(genome, config), _neat_net(other[1], other[2])
    for vec in seq:
        got = pop.activate(np.array([vec, vec]))
        for g, ref in enumerate((ref_a, ref_b)):
            try:
                exp = ref.activate(vec)
            except OverflowError:
                assert pop.raised[g]
                continue
            assert compare_bits([bits(x) for x in exp], [bits(x) for x in got[g]])[0]


def test_rover_native_switches_force_neat(monkeypatch: pytest.MonkeyPatch, wide_population: tuple[list[Any], Any]) -> None:
    from toolkit.evaluators import NetworkPolicy

    genomes, config = wide_population
    assert isinstance(NetworkPolicy(genomes[0], config).native, native_net.NativeNetwork)
    assert NetworkPolicy(genomes[0], config, native=False).native is None
    net = _neat_net(genomes[0], config)
    for switch in ("ROVER_NATIVE", "ROVER_NATIVE_NET"):
        with monkeypatch.context() as m:
            m.setenv(switch, "0")
            assert NetworkPolicy(genomes[0], config).native is None
            assert native_net.native_network(net) is net
            assert native_net.NativePopulation([net]).fallback == [0]
    assert native_net.native_network(net) is not net


def test_no_compiler_warns_once_and_falls_back(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(native_net, "_STATE", {})
    monkeypatch.setattr(native_net, "_find_compiler", lambda: None)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    g, cfg = make_genome(1, True)
    net = _neat_net(g, cfg)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert native_net.native_network(net) is net
        assert native_net.native_network(net) is net
    assert len([w for w in caught if w.category is RuntimeWarning]) == 1
    assert "no C compiler" in (native_net.unavailable_reason() or "")


def test_parallel_builds_share_one_cached_library(tmp_path: Path) -> None:
    """Two processes building into an empty cache at once both end with the same loadable library."""
    code = ("import sys; from toolkit import native_net as n; "
            "lib = n.build_library(sys.argv[1]); print(lib.path, lib.dll.rn_abi())")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True,
                              cwd=ROOT) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1] and outs[0].endswith(f" {native_net.ABI}")
    assert [p.name for p in tmp_path.iterdir()] == [Path(outs[0].split()[0]).name]  # no temp files left


@pytest.mark.parametrize("feed_forward", [True, False])
def test_evaluate_genome_same_fitness_native_on_and_off(monkeypatch: pytest.MonkeyPatch, feed_forward: bool) -> None:
    from sim.layout import make_layout
    from toolkit.evaluators import EnvSpec, NetworkPolicy, evaluate_genome

    layout = make_layout("indoor").to_dict()
    text = render_config("indoor", num_inputs=len(layout["inputs"]), pop_size=4)
    if not feed_forward:
        text = text.replace("feed_forward            = True", "feed_forward            = False")
    config = config_from_text(text)
    genomes = list(neat.Population(config, seed=9).population.values())[:2]
    env = EnvSpec("indoor", layout, max_time_s=4.0).make()
    try:
        policy = NetworkPolicy(genomes[0], config)
        assert isinstance(policy.native, native_net.NativeNetwork)
        on = [evaluate_genome(g, config, env, [11, 12]) for g in genomes]
        monkeypatch.setenv("ROVER_NATIVE_NET", "0")  # networks only (ROVER_NATIVE=0 would switch the LIDAR too)
        assert NetworkPolicy(genomes[0], config).native is None
        off = [evaluate_genome(g, config, env, [11, 12]) for g in genomes]
    finally:
        env.close()
    assert [(f.hex(), s) for f, s in on] == [(f.hex(), s) for f, s in off]
    assert all(s > 0 for _f, s in on)
