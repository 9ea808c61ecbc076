"""toolkit.neat_speedups must be *exactly* neat-python 2.0.0: same distances (bit for bit), same
children, same random stream, same populations and species over whole seeded runs."""

from __future__ import annotations

import copy
import pickle
import random
import struct
import warnings
from typing import Any

import neat
import numpy as np
import pytest
from neat.genes import DefaultConnectionGene
from neat.genome import DefaultGenome
from perf_synthetic import config_text, load_config, synthetic_fitness

from toolkit import neat_speedups as ns


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def evolved_genomes(text: str, generations: int, seed: int) -> tuple[list[Any], neat.Config]:
    """Genomes after a few generations of plain neat-python: varied structure, disabled genes,
    mixed activations/aggregations, hidden nodes (and so disjoint and excess genes between them)."""
    ns.uninstall()
    config = load_config(text)
    pop = neat.Population(config, seed=seed)
    pop.run(synthetic_fitness, generations)
    genomes = list(pop.population.values())
    synthetic_fitness([(g.key, g) for g in genomes], config)
    return genomes, config


@pytest.fixture(scope="module")
def varied() -> tuple[list[Any], neat.Config]:
    return evolved_genomes(
        config_text(num_inputs=10, pop=40, threshold=1.5, enabled_mutate_rate=0.2), 6, seed=3
    )


def test_population_is_varied(varied: tuple[list[Any], neat.Config]) -> None:
    """Guard for the tests below: the genomes really differ in the ways distance must handle."""
    genomes, _ = varied
    assert any(not c.enabled for g in genomes for c in g.connections.values())
    assert len({frozenset(g.connections) for g in genomes}) > 10
    assert len({n.activation for g in genomes for n in g.nodes.values()}) > 1
    assert len({n.aggregation for g in genomes for n in g.nodes.values()}) > 1
    assert any(len(g.nodes) > 2 for g in genomes)


def test_distance_bit_identical(varied: tuple[list[Any], neat.Config]) -> None:
    genomes, config = varied
    gc = config.genome_config
    cache = ns.FastGenomeDistanceCache(gc)
    neat_cache = neat.species.GenomeDistanceCache(gc)
    empty = DefaultGenome(10_000)  # no genes at all: both terms take neat's "empty" branches
    nodes_only = DefaultGenome(10_001)
    nodes_only.nodes = copy.deepcopy(genomes[0].nodes)
    pool = genomes + [empty, nodes_only]
    n = 0
    for a in pool:
        for b in pool:
            ref = ns._ORIG_GENOME_DISTANCE(a, b, gc)
            assert bits(ns.fast_distance(a, b, gc)) == bits(ref), (a.key, b.key)
            # The caches are symmetric (d(b, a) is served from d(a, b), whose bits may differ: the
            # sums run in a different order), so the fast cache is compared with neat's own cache.
            assert bits(cache(a, b)) == bits(neat_cache(a, b)), (a.key, b.key)
            n += 1
    assert n == len(pool) ** 2


def test_distance_cache_bookkeeping_matches_neat(varied: tuple[list[Any], neat.Config]) -> None:
    """speciate() reports mean/stdev over `distances.values()`: the dict must be the same too."""
    genomes, config = varied
    ref = neat.species.GenomeDistanceCache(config.genome_config)
    fast = ns.FastGenomeDistanceCache(config.genome_config)
    rng = random.Random(0)
    for _ in range(300):
        a, b = rng.choice(genomes), rng.choice(genomes)
        assert bits(ref(a, b)) == bits(fast(a, b))
    assert list(ref.distances.items()) == list(fast.distances.items())
    assert (ref.hits, ref.misses) == (fast.hits, fast.misses)


def test_summation_order_matters() -> None:
    """Why the cumsum: an order-free sum (numpy's pairwise np.sum) does NOT give neat's bits. If this
    ever stops finding a difference, the exactness tests above would no longer be meaningful."""
    rng = np.random.default_rng(1)
    found = False
    for _ in range(200):
        terms = np.abs(rng.normal(size=1460)) * 0.5
        seq = 0.0
        for t in terms.tolist():
            seq += t
        assert bits(float(np.cumsum(terms)[-1])) == bits(seq)
        found = found or bits(float(np.sum(terms))) != bits(seq)
    assert found


class _OddDistanceGene(DefaultConnectionGene):
    def distance(self, other: Any, config: Any) -> float:
        return 42.0


def test_custom_gene_distance_falls_back(varied: tuple[list[Any], neat.Config]) -> None:
    genomes, config = varied
    a, b = copy.deepcopy(genomes[0]), copy.deepcopy(genomes[1])
    for g in (a, b):
        for k, c in list(g.connections.items()):
            odd = _OddDistanceGene(c.key, innovation=c.innovation)
            odd.weight, odd.enabled = c.weight, c.enabled
            g.connections[k] = odd
    gc = config.genome_config
    ref = ns._ORIG_GENOME_DISTANCE(a, b, gc)
    assert ns.fast_distance(a, b, gc) == ref
    assert ns.FastGenomeDistanceCache(gc)(a, b) == ref


def _crossover_case(fn: Any, child_key: int, p1: Any, p2: Any, gc: Any, seed: int) -> tuple[bytes, float]:
    random.seed(seed)
    child = DefaultGenome(child_key)
    fn(child, p1, p2, gc)
    return pickle.dumps(child), random.random()


@pytest.mark.parametrize("feed_forward", [True, False])
def test_crossover_identical(feed_forward: bool) -> None:
    genomes, config = evolved_genomes(
        config_text(num_inputs=8, num_hidden=1, pop=30, feed_forward=feed_forward, enabled_mutate_rate=0.3),
        5,
        11,
    )
    gc = config.genome_config
    rng = random.Random(5)
    pairs = [(g, g) for g in genomes[:5]] + [(rng.choice(genomes), rng.choice(genomes)) for _ in range(60)]
    for i, (p1, p2) in enumerate(pairs):
        ref = _crossover_case(ns._ORIG_CONFIGURE_CROSSOVER, 900 + i, p1, p2, gc, seed=i)
        assert _crossover_case(ns.fast_configure_crossover, 900 + i, p1, p2, gc, seed=i) == ref
        # ... and with the per-reproduce parent cache active (parent1 is parent2 included: CPython's
        # `s | s` short-cut would change the union's order if the code did not guard against it).
        ns._parent_cache = {}
        try:
            for _ in range(2):
                assert _crossover_case(ns.fast_configure_crossover, 900 + i, p1, p2, gc, seed=i) == ref
        finally:
            ns._parent_cache = None


def test_crossover_cycle_check_matches_creates_cycle() -> None:
    """Hand-made feed-forward parents whose union has cycles: neat drops the same genes we drop."""
    config = load_config(config_text(num_inputs=3, num_hidden=0, pop=4, initial="unconnected"))
    gc = config.genome_config
    edges = [(-1, 2), (2, 3), (3, 4), (4, 2), (3, 0), (4, 1), (-2, 4), (1, 3), (0, 2), (2, 2), (-3, 0)]
    p1, p2 = DefaultGenome(1), DefaultGenome(2)
    for g in (p1, p2):
        for k in range(5):
            g.nodes[k] = DefaultGenome.create_node(gc, k)
    for inn, (i, o) in enumerate(edges, start=1):
        for g, w in ((p1, 0.25 * inn), (p2, -0.5 * inn)):
            cg = DefaultConnectionGene((i, o), innovation=inn)
            cg.weight, cg.enabled = w, inn % 3 != 0
            g.connections[(i, o)] = cg
    p1.fitness, p2.fitness = 1.0, 0.0
    for seed in range(20):
        ref = _crossover_case(ns._ORIG_CONFIGURE_CROSSOVER, 7, p1, p2, gc, seed)
        assert _crossover_case(ns.fast_configure_crossover, 7, p1, p2, gc, seed) == ref
    child = pickle.loads(ref[0])
    assert len(child.connections) < len(edges)  # some genes really were dropped as cycles


def test_innovation_collision_warns_like_neat(varied: tuple[list[Any], neat.Config]) -> None:
    genomes, config = varied
    p1, p2 = copy.deepcopy(genomes[0]), copy.deepcopy(genomes[1])
    victim = list(p2.connections.values())[-1]  # last, so it wins p2's {innovation: gene} map
    clash = next(c for c in p1.connections.values() if c.key != victim.key)
    victim.innovation = clash.innovation
    p1.fitness, p2.fitness = 1.0, 0.0
    with warnings.catch_warnings(record=True) as w_ref:
        warnings.simplefilter("always")
        ref = _crossover_case(ns._ORIG_CONFIGURE_CROSSOVER, 5, p1, p2, config.genome_config, 1)
    with warnings.catch_warnings(record=True) as w_fast:
        warnings.simplefilter("always")
        fast = _crossover_case(ns.fast_configure_crossover, 5, p1, p2, config.genome_config, 1)
    assert fast == ref
    assert [str(w.message) for w in w_fast] == [str(w.message) for w in w_ref] != []


@pytest.mark.parametrize("single_structural,init_type", [(False, "gaussian"), (True, "uniform")])
def test_mutate_identical(single_structural: bool, init_type: str) -> None:
    genomes, config = evolved_genomes(
        config_text(num_inputs=8, pop=20, single_structural=single_structural, weight_init_type=init_type),
        3,
        2,
    )
    snapshot = pickle.dumps((genomes, config.genome_config))
    for seed in range(40):
        out = []
        for fn in (ns._ORIG_MUTATE, ns.fast_mutate):
            gs, gc = pickle.loads(snapshot)
            random.seed(seed)
            for g in gs[: 1 + seed % 7]:
                fn(g, gc)
            out.append((pickle.dumps(gs), random.random(), gc.innovation_tracker.global_counter))
        assert out[0] == out[1]


def run_population(text: str, fast: bool, generations: int, seed: int) -> list[bytes]:
    """Pickled (population, species membership, representatives, innovation counter) per generation."""
    states: list[bytes] = []
    with ns.installed(fast):
        config = load_config(text)
        pop = neat.Population(config, seed=seed)

        class Snap(neat.reporting.BaseReporter):
            def end_generation(self, config: Any, population: Any, species_set: Any) -> None:
                states.append(
                    pickle.dumps(
                        (
                            sorted(population.items()),
                            sorted(species_set.genome_to_species.items()),
                            sorted((k, s.representative.key) for k, s in species_set.species.items()),
                            pop.reproduction.innovation_tracker.global_counter,
                        )
                    )
                )

        pop.add_reporter(Snap())
        pop.run(synthetic_fitness, generations)
        states.append(pickle.dumps((random.random(), pop.best_genome)))
    return states


@pytest.mark.parametrize(
    "text,generations",
    [
        (config_text(num_inputs=30, pop=30, threshold=3.0), 6),  # few species, wide genomes
        (config_text(num_inputs=10, pop=60, threshold=1.6), 10),  # many species, stagnation
        (config_text(num_inputs=10, num_hidden=2, pop=30, feed_forward=False), 6),  # recurrent
        (config_text(num_inputs=10, pop=30, initial="partial_direct 0.3", single_structural=True), 6),
    ],
    ids=["wide", "many-species", "recurrent", "partial"],
)
def test_population_runs_identical(text: str, generations: int) -> None:
    ref = run_population(text, False, generations, seed=4)
    fast = run_population(text, True, generations, seed=4)
    assert len(ref) == generations + 1
    for gen, (a, b) in enumerate(zip(ref, fast, strict=True)):
        assert a == b, f"generation {gen} differs"
    assert len(set(ref)) == len(ref)  # the generations really changed (the check can fail)


def test_population_runs_identical_at_730_inputs() -> None:
    """The benchmark's shape (730 inputs, full_direct), kept small in population for CI time."""
    text = config_text(num_inputs=730, pop=12, threshold=3.0, structural=0.5)
    assert run_population(text, True, 2, seed=9) == run_population(text, False, 2, seed=9)


def test_install_is_idempotent_and_reversible() -> None:
    originals = (
        DefaultGenome.configure_crossover,
        DefaultGenome.mutate,
        neat.species.GenomeDistanceCache,
        neat.reproduction.DefaultReproduction.reproduce,
    )
    assert not ns.is_installed()
    assert ns.install() is True
    assert ns.install() is False
    assert DefaultGenome.configure_crossover is ns.fast_configure_crossover
    assert neat.species.GenomeDistanceCache is ns.FastGenomeDistanceCache
    assert ns.uninstall() is True
    assert ns.uninstall() is False
    assert (
        DefaultGenome.configure_crossover,
        DefaultGenome.mutate,
        neat.species.GenomeDistanceCache,
        neat.reproduction.DefaultReproduction.reproduce,
    ) == originals
    ns.install()
    with ns.installed(False):
        assert not ns.is_installed()
    assert ns.is_installed()


def test_install_refuses_unverified_neat(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(neat, "__version__", "9.9.9", raising=False)
    with pytest.raises(RuntimeError, match="verified against neat-python 2.0.0"):
        ns.install()
    assert not ns.is_installed()


def test_gc_is_restored_after_reproduce(varied: tuple[list[Any], neat.Config]) -> None:
    import gc

    assert gc.isenabled()
    text = config_text(num_inputs=5, pop=10)
    with ns.installed():
        pop = neat.Population(load_config(text), seed=1)
        pop.run(synthetic_fitness, 2)
        assert gc.isenabled()


@pytest.mark.parametrize("value", ["fs_neat_nohidden", "partial_direct 0.1"])
def test_sparse_initial_connection_options(value: str) -> None:
    mode, _, frac = value.partition(" ")
    assert ns.sparse_initial_connection(mode, float(frac) if frac else None) == value
    config = load_config(config_text(num_inputs=730, pop=4, initial=value))
    pop = neat.Population(config, seed=1)
    sizes = {len(g.connections) for g in pop.population.values()}
    expected = 2 if mode.startswith("fs_neat") else round(1460 * 0.1)
    assert sizes == {expected}


def test_sparse_initial_connection_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        ns.sparse_initial_connection("partial_direct", 1.5)
    with pytest.raises(ValueError):
        ns.sparse_initial_connection("fs_neat", 0.5)
    with pytest.raises(ValueError):
        ns.sparse_initial_connection("dense")


def test_distance_exact_for_int_weights_and_flags(varied: tuple[list[Any], neat.Config]) -> None:
    """No per-gene type checks: int weights and 0/1/2 flags must still give neat's exact answer."""
    genomes, config = varied
    gc = config.genome_config
    a, b = copy.deepcopy(genomes[2]), copy.deepcopy(genomes[3])
    for n, c in enumerate(a.connections.values()):
        c.weight = int(round(c.weight * 3))
        c.enabled = (0, 1, 2, True, False)[n % 5]
    for c in b.connections.values():
        c.enabled = int(c.enabled)
    for x, y in ((a, b), (b, a), (a, a)):
        assert bits(ns.fast_distance(x, y, gc)) == bits(ns._ORIG_GENOME_DISTANCE(x, y, gc))
