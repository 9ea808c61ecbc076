"""Trained parameters go back into a copy of the genome exactly (torch float64 -> Python float)."""

from __future__ import annotations

import pickle
import struct

import pytest

torch = pytest.importorskip("torch")

from conftest import CHAMPION  # noqa: E402

from toolkit.bundle import ChampionBundle, make_network  # noqa: E402
from toolkit.rl.graph import (  # noqa: E402
    check_equivalence,
    layout_ranges,
    module_for,
    program_for,
    random_vectors,
    write_back,
)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _genomes():
    from codegen_zoo import make_genome

    bundle = ChampionBundle.load(CHAMPION)
    yield "champion", bundle.genome, bundle.config(), layout_ranges(bundle.layout)
    for seed in (0, 5, 9):
        g, c = make_genome(seed, True)
        yield f"zoo-{seed}", g, c, None


@pytest.mark.parametrize("case", list(_genomes()), ids=lambda c: c[0])
def test_unchanged_parameters_give_the_identical_genome(case):
    _name, genome, config, _ranges = case
    module = module_for(genome, config.genome_config)
    back = write_back(module, genome)
    assert back is not genome
    assert pickle.dumps(back, protocol=4) == pickle.dumps(genome, protocol=4)


@pytest.mark.parametrize("case", list(_genomes()), ids=lambda c: c[0])
def test_perturbed_parameters_round_trip(case):
    _name, genome, config, ranges = case
    before = pickle.dumps(genome, protocol=4)
    module = module_for(genome, config.genome_config)
    gen = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen, dtype=torch.float64))
    back = write_back(module, genome)
    assert pickle.dumps(genome, protocol=4) == before  # the parent is untouched
    weights, biases, responses = module.parameter_lists()
    for (src, dst), w in zip(module.link_keys, weights, strict=True):
        assert _bits(back.connections[(src, dst)].weight) == _bits(w)
    for key, b, r in zip(module.node_keys, biases, responses, strict=True):
        assert _bits(back.nodes[key].bias) == _bits(b) and _bits(back.nodes[key].response) == _bits(r)
    # neat-python on the new genome computes what the perturbed module computes
    program = program_for(back, config.genome_config)
    eq = check_equivalence(module, make_network(back, config), random_vectors(program, 300, 11, ranges))
    assert eq.ok, eq.summary()
    # and the genome compiler sees exactly the trained numbers, link for link
    fresh = module_for(back, config.genome_config)
    assert fresh.link_keys == module.link_keys and fresh.parameter_lists() == module.parameter_lists()


def test_non_finite_parameters_are_refused():
    bundle = ChampionBundle.load(CHAMPION)
    module = module_for(bundle.genome, bundle.config().genome_config)
    with torch.no_grad():
        module.weight[0] = float("nan")
    with pytest.raises(ValueError, match="not finite"):
        write_back(module, bundle.genome)
