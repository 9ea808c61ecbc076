"""The torch module of a pruned genome computes what neat-python's activate computes (float64 rounding)."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from conftest import CHAMPION, REFERENCE  # noqa: E402

from toolkit.bundle import ChampionBundle, make_network  # noqa: E402
from toolkit.rl.graph import (  # noqa: E402
    DEFAULT_RTOL,
    NeatGraphModule,
    UnsupportedGenome,
    check_equivalence,
    layout_ranges,
    module_for,
    program_for,
    random_vectors,
)


def _check(genome, config, vectors):
    module = module_for(genome, config.genome_config)
    eq = check_equivalence(module, make_network(genome, config), vectors)
    assert eq.ok, eq.summary()
    assert eq.max_error <= DEFAULT_RTOL
    return module, eq


@pytest.mark.parametrize("seed", range(12))
def test_zoo_feed_forward_genomes(seed):
    from codegen_zoo import make_genome

    genome, config = make_genome(seed, True)
    program = program_for(genome, config.genome_config)
    module, eq = _check(genome, config, random_vectors(program, 200, seed))
    assert eq.outputs == 200 * config.genome_config.num_outputs
    # a fixed sparse graph, not a dense layer: one weight per pruned link, bias and response per node
    assert module.weight.numel() == program.num_links and module.bias.numel() == len(program.nodes)


def test_every_activation_and_aggregation_is_covered():
    from codegen_zoo import ALL_ACTIVATIONS, ALL_AGGREGATIONS, make_genome

    acts, aggs = set(), set()
    for seed in range(12):
        genome, config = make_genome(seed, True)
        m = module_for(genome, config.genome_config)
        acts.update(m.activations)
        aggs.update(m.aggregations)
    assert acts == set(ALL_ACTIVATIONS) and aggs == set(ALL_AGGREGATIONS)


def test_bipedal_walker_reference_genome():
    from toolkit.sources import load_source

    src = load_source(REFERENCE / "bipedal-walker" / "winner-feedforward.pickle",
                      REFERENCE / "bipedal-walker" / "config-feedforward")
    program = program_for(src.genome, src.config.genome_config)
    _check(src.genome, src.config, random_vectors(program, 500, 1))


def test_xor_json_export():
    from toolkit.sources import load_source

    src = load_source(REFERENCE / "xor-json" / "xor_winner.json")
    _check(src.genome, src.config, [[a, b] for a in (0.0, 1.0) for b in (0.0, 1.0)]
           + random_vectors(program_for(src.genome, src.config.genome_config), 200, 2))


def test_evolved_champion_random_and_recorded_observations():
    from toolkit.evaluators import EnvSpec
    from toolkit.rl.ppo import recorded_observations

    bundle = ChampionBundle.load(CHAMPION)
    config = bundle.config()
    program = program_for(bundle.genome, config.genome_config)
    _, eq = _check(bundle.genome, config, random_vectors(program, 1000, 3, layout_ranges(bundle.layout)))
    spec = EnvSpec(bundle.scenario, bundle.layout, max_time_s=30.0)
    recorded = recorded_observations(bundle.genome, config, spec, seed=12345, steps=300)
    assert len(recorded) == 300
    _, eq_rec = _check(bundle.genome, config, recorded)
    assert eq_rec.bit_identical > 0.5 * eq_rec.outputs  # most outputs agree to the last bit


def test_batched_and_single_vectors_agree():
    bundle = ChampionBundle.load(CHAMPION)
    config = bundle.config()
    program = program_for(bundle.genome, config.genome_config)
    m = NeatGraphModule(program)
    xs = torch.tensor(random_vectors(program, 16, 4, layout_ranges(bundle.layout)), dtype=torch.float64)
    with torch.no_grad():
        batch = m(xs)
        single = torch.stack([m(x) for x in xs])
    assert torch.equal(batch, single) and batch.dtype == torch.float64


@pytest.mark.parametrize("seed", range(12))
def test_gradients_are_finite(seed):
    from codegen_zoo import make_genome

    genome, config = make_genome(seed, True)
    program = program_for(genome, config.genome_config)
    m = NeatGraphModule(program)
    xs = torch.tensor(random_vectors(program, 64, seed, [(-1.0, 1.0)] * program.num_inputs), dtype=torch.float64)
    out = m(xs)
    keep = torch.isfinite(out).all(dim=-1)
    if not keep.any():
        pytest.skip("no finite output on these inputs")
    out[keep].sum().backward()
    for p in m.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()


def test_recurrent_genomes_are_refused(tmp_path, capsys):
    from codegen_zoo import make_genome, zoo_config_text

    from toolkit.cli import main

    genome, config = make_genome(3, False)
    with pytest.raises(UnsupportedGenome, match="recurrent"):
        module_for(genome, config.genome_config)
    from sim.layout import make_layout

    layout = make_layout("indoor", lidar_sectors=2, num_targets=0).to_dict()  # the genome's 5 inputs
    path = ChampionBundle(genome=genome, config_text=zoo_config_text(False), layout=layout, scenario="indoor", seed=0,
                          fitness=0.0, feed_forward=False).save(tmp_path / "rec.pkl")
    assert main(["finetune", str(path), "--steps", "10", "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "recurrent genomes cannot be fine-tuned" in err and not (tmp_path / "out").exists()


def test_zero_and_nan_free_constants():
    # selu's lam * alpha is multiplied first, as in neat-python
    from neat.activations import selu_activation

    from toolkit.rl.graph import _activate

    for z in (-3.0, -0.5, -1e-3, 0.0, 0.7):
        got = _activate("selu", torch.tensor([z], dtype=torch.float64)).item()
        assert math.isclose(got, selu_activation(z), rel_tol=1e-15, abs_tol=1e-300)
