"""Policies built from genomes: pure evaluation, clipped actions, recurrent state reset per episode."""

from __future__ import annotations

import random
from pathlib import Path

import neat
import numpy as np

from toolkit.bundle import ChampionBundle
from toolkit.evaluators import EnvSpec, GenomeEvaluator, NetworkPolicy, evaluate_genome
from toolkit.evolve import EvolveOptions, run_evolution
from toolkit.neat_config import config_from_text


def _recurrent(text: str) -> str:
    return text.replace("feed_forward            = True", "feed_forward            = False")


def test_recurrent_policy_resets_between_episodes(indoor_text: str, default_layout: dict) -> None:
    config = config_from_text(_recurrent(indoor_text))
    assert not config.genome_config.feed_forward
    genome = next(iter(neat.Population(config, seed=2).population.values()))
    policy = NetworkPolicy(genome, config)
    assert isinstance(policy.net, neat.nn.RecurrentNetwork)
    obs = np.linspace(0, 1, 29)
    first = [policy(obs).tolist() for _ in range(3)]
    policy.reset()
    assert [policy(obs).tolist() for _ in range(3)] == first
    env = EnvSpec("indoor", default_layout, max_time_s=5.0).make()
    try:
        a = evaluate_genome(genome, config, env, [4, 5])
        b = evaluate_genome(genome, config, env, [4, 5])
    finally:
        env.close()
    assert a == b


def test_actions_are_clipped_to_the_action_box(indoor_text: str) -> None:
    config = config_from_text(indoor_text.replace("activation_default      = tanh", "activation_default      = relu"))
    genome = next(iter(neat.Population(config, seed=2).population.values()))
    for cg in genome.connections.values():
        cg.weight = 5.0
    action = NetworkPolicy(genome, config)(np.ones(29))
    assert action.shape == (2,) and np.all(action <= 1.0) and np.all(action >= -1.0)


def test_serial_evaluation_leaves_neat_random_stream_alone(indoor_text: str, default_layout: dict) -> None:
    config = config_from_text(indoor_text)
    genomes = list(neat.Population(config, seed=2).population.values())[:2]
    with GenomeEvaluator(indoor_text, EnvSpec("indoor", default_layout, max_time_s=3.0), lambda g: [1], 1) as ev:
        random.seed(123)
        expected = random.getstate()
        ev.evaluate(genomes, [1, 2])
        assert random.getstate() == expected


def test_full_720_ray_layout_evolves_and_loads(tmp_path: Path) -> None:
    out = tmp_path / "full"
    run_evolution(EvolveOptions(out=out, generations=1, pop=4, episodes=1, max_time_s=3.0, lidar_sectors=0,
                                goal_mode="vector", workers=1, progress=False))
    champ = ChampionBundle.load(out / "champion.pkl")
    assert len(champ.layout["inputs"]) == champ.config().genome_config.num_inputs == 725
    assert champ.layout["lidar_sectors"] is None and champ.layout["goal_mode"] == "vector"
    assert len(champ.genome.connections) == 725 * 2  # full_direct, no hidden nodes
