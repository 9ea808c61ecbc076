"""Lockstep population evaluation (`toolkit.lockstep`, issue 6) against the one-rover reference.

Every comparison is bit for bit (``float.hex`` of the fitness, step counts, and with ``record`` the
bytes of every observation, action and pose): per-genome `evaluate_genome` is the reference.
"""

from __future__ import annotations

import copy
import random
from typing import Any

import neat
import numpy as np
import pytest

from toolkit import native_net
from toolkit.evaluators import EnvSpec, GenomeEvaluator, NetworkPolicy, evaluate_genome, run_policy_episode
from toolkit.lockstep import LockstepNetworks, evaluate_lockstep, run_lockstep_episode
from toolkit.neat_config import config_from_text, render_config

SEEDS = [11, 12]
MAX_TIME_S = 6.0  # at most 60 steps: young genomes end anywhere from ~30 to 60


def _population(sectors: int | None, feed_forward: bool, n: int = 8) -> tuple[list[Any], Any, EnvSpec]:
    """`n` genomes of the indoor config: the initial population, half of it mutated (hidden nodes,
    recurrent links where allowed), so the networks differ in shape as well as in weights."""
    from sim.layout import make_layout

    layout = make_layout("indoor", lidar_sectors=sectors).to_dict()
    text = render_config("indoor", num_inputs=len(layout["inputs"]), pop_size=n)
    if not feed_forward:
        text = text.replace("feed_forward            = True", "feed_forward            = False")
    config = config_from_text(text)
    genomes = list(neat.Population(config, seed=3).population.values())
    state = random.getstate()
    random.seed(5)
    try:
        for g in genomes[::2]:
            for _ in range(6):
                g.mutate(config.genome_config)
    finally:
        random.setstate(state)
    return genomes, config, EnvSpec("indoor", layout, max_time_s=MAX_TIME_S)


def _reference(genomes: list[Any], config: Any, spec: EnvSpec) -> list[tuple[str, int]]:
    env = spec.make()
    try:
        return [(f.hex(), s) for f, s in (evaluate_genome(g, config, env, SEEDS) for g in genomes)]
    finally:
        env.close()


def _close(envs: list[Any]) -> None:
    for env in envs:
        env.close()


@pytest.mark.parametrize("feed_forward", [True, False], ids=["feed_forward", "recurrent"])
@pytest.mark.parametrize("sectors", [16, None], ids=["16_sectors", "720_rays"])
def test_lockstep_fitness_bit_identical_to_evaluate_genome(sectors: int | None, feed_forward: bool) -> None:
    genomes, config, spec = _population(sectors, feed_forward)
    expected = _reference(genomes, config, spec)
    envs = [spec.make() for _ in genomes]
    try:
        got = [(f.hex(), s) for f, s in evaluate_lockstep(genomes, config, envs, SEEDS)]
        # a second evaluation on the same (reused) envs: nothing carries over between calls
        again = [(f.hex(), s) for f, s in evaluate_lockstep(genomes, config, envs, SEEDS)]
    finally:
        _close(envs)
    assert got == expected
    assert again == expected
    assert len({s for _f, s in expected}) > 1  # envs ended at different steps: rows dropped out mid-episode
    nets = LockstepNetworks.from_genomes(genomes, config)
    assert nets.pop.native_count == len(genomes)  # the C path was tested, not neat's fallback


@pytest.mark.parametrize("feed_forward", [True, False], ids=["feed_forward", "recurrent"])
def test_recorded_episodes_identical_and_ending_at_different_steps(feed_forward: bool) -> None:
    """Every observation, action, pose and info of each genome's episode, not just the fitness."""
    genomes, config, spec = _population(16, feed_forward)
    env = spec.make()
    envs = [spec.make() for _ in genomes]
    try:
        nets = LockstepNetworks.from_genomes(genomes, config)
        policies = [NetworkPolicy(g, config) for g in genomes]
        lengths = []
        for seed in SEEDS:  # consecutive episodes: recurrent state reset, feed-forward tables kept
            got = run_lockstep_episode(nets, envs, seed, recurrent=not feed_forward, record=True)
            for g, policy in enumerate(policies):
                ref = run_policy_episode(env, policy, seed)
                mine = got[g]
                assert mine.fitness.hex() == ref.fitness.hex()
                assert mine.steps == ref.steps and mine.seed == ref.seed
                for name in ("observations", "actions", "trajectory"):
                    a, b = getattr(mine, name), getattr(ref, name)
                    assert a.shape == b.shape and a.tobytes() == b.tobytes(), (seed, g, name)
                assert {k: float(v).hex() for k, v in mine.terms.items()} == \
                       {k: float(v).hex() for k, v in ref.terms.items()}
                assert (mine.success, mine.collisions, mine.targets_visited) == \
                       (ref.success, ref.collisions, ref.targets_visited)
                lengths.append(ref.steps)
    finally:
        env.close()
        _close(envs)
    assert len(set(lengths)) > 2


def test_subset_activation_matches_single_networks() -> None:
    """Rows dropping out: only selected genomes advance (recurrent buffers included)."""
    genomes, config, _spec = _population(16, feed_forward=False)
    nets = LockstepNetworks.from_genomes(genomes, config)
    singles = [native_net.NativeNetwork.create(g, config) for g in genomes]
    rng = np.random.default_rng(0)
    selections = [list(range(8)), [0, 2, 3, 5, 7], [2, 7], list(range(8)), [1, 4, 6], [6]]
    for step in range(30):
        sel = selections[step % len(selections)] if step % 4 else list(range(8))
        nets.select(sel)
        obs = rng.uniform(-1.0, 1.5, size=(len(sel), nets.num_inputs))
        out = nets.activate(obs)
        for r, g in enumerate(sel):
            assert out[r].tobytes() == singles[g].activate_array(obs[r]).tobytes(), (step, g)
        if step == 17:
            nets.reset()
            for s in singles:
                s.reset()


def test_neat_fallback_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """ROVER_NATIVE_NET=0: every network is neat-python's own, lockstep still gives the same bits."""
    genomes, config, spec = _population(16, feed_forward=False, n=4)
    monkeypatch.setenv("ROVER_NATIVE_NET", "0")
    expected = _reference(genomes, config, spec)
    envs = [spec.make() for _ in genomes]
    try:
        nets = LockstepNetworks.from_genomes(genomes, config)
        assert nets.pop.native_count == 0
        got = [(f.hex(), s) for f, s in evaluate_lockstep(genomes, config, envs, SEEDS)]
    finally:
        _close(envs)
    assert got == expected


@pytest.mark.parametrize("workers", [1, 2])
def test_genome_evaluator_lockstep_option(workers: int) -> None:
    """`GenomeEvaluator(lockstep=True)`: same results and genome.fitness as the default, serial and pooled."""
    genomes, config, spec = _population(16, feed_forward=True, n=7)
    text = render_config("indoor", num_inputs=len(spec.layout["inputs"]), pop_size=7)
    expected = _reference(genomes, config, spec)
    py_state, np_state = random.getstate(), np.random.get_state()
    with GenomeEvaluator(text, spec, lambda _g: SEEDS, workers=workers, lockstep=True, lockstep_chunks=2) as ev:
        got = ev.evaluate(genomes, SEEDS)
        pairs = [(i, copy.deepcopy(g)) for i, g in enumerate(genomes)]
        ev(pairs, config)
        assert ev.last_steps == sum(s for _f, s in expected)
        assert ev.evaluate([], SEEDS) == []
    assert [(f.hex(), s) for f, s in got] == expected
    assert [g.fitness.hex() for _i, g in pairs] == [f for f, _s in expected]
    assert random.getstate() == py_state  # neat-python's stream untouched by the episodes
    assert np.random.get_state()[1].tobytes() == np_state[1].tobytes()
