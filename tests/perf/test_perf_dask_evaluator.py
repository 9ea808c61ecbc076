"""Dask evaluation must reproduce the serial run exactly: same fitnesses, same populations, same
champion, for a pure synthetic fitness and for a tiny real evolution in the simulator."""

from __future__ import annotations

import pickle
from typing import Any

import neat
import pytest
from conftest import config_text, load_config
from perf_synthetic import reset_observation_sum, synthetic_fitness, synthetic_fitness_of

from toolkit.errors import ToolkitError

distributed = pytest.importorskip("distributed")

from toolkit.dask_evaluator import (  # noqa: E402
    DaskGenomeEvaluator,
    DaskParallelEvaluator,
    _DaskClient,
    make_evaluator,
    worker_versions,
)
from toolkit.evaluators import EnvSpec, GenomeEvaluator, training_seeds  # noqa: E402


@pytest.fixture(scope="module")
def real_setup() -> tuple[str, EnvSpec]:
    from sim.layout import make_layout
    from toolkit.neat_config import render_config

    layout = make_layout("indoor")
    text = render_config("indoor", num_inputs=layout.width, pop_size=6)
    return text, EnvSpec("indoor", layout.to_dict(), max_time_s=4.0)


def _seeds_for(generation: int) -> list[int]:
    return training_seeds(3, generation, 1)


@pytest.fixture(scope="module")
def dask_evaluator(real_setup: tuple[str, EnvSpec]) -> Any:
    """ONE LocalCluster (2 processes, 1 thread each) for the whole module, owned by the evaluator
    exactly as `--dask-local 2` would own it; closing it is part of the test."""
    text, spec = real_setup
    ev = make_evaluator(text, spec, _seeds_for, dask_local=2)
    assert isinstance(ev, DaskGenomeEvaluator)
    with ev:
        yield ev
    assert ev.dask._cluster is None and ev.dask._client is None


def _run(text: str, fitness: Any, generations: int, seed: int) -> tuple[list[bytes], Any]:
    config = load_config(text)
    pop = neat.Population(config, seed=seed)
    states: list[bytes] = []

    class Snap(neat.reporting.BaseReporter):
        def post_evaluate(self, config: Any, population: Any, species: Any, best: Any) -> None:
            states.append(pickle.dumps(sorted((k, g.fitness) for k, g in population.items())))

        def end_generation(self, config: Any, population: Any, species_set: Any) -> None:
            states.append(pickle.dumps(sorted(population.items())))

    pop.add_reporter(Snap())
    best = pop.run(fitness, generations)
    return states, best


def test_synthetic_population_identical_on_dask(dask_evaluator: Any) -> None:
    text = config_text(num_inputs=12, pop=24, threshold=2.0)
    serial_states, serial_best = _run(text, synthetic_fitness, 4, seed=8)
    par = DaskParallelEvaluator(synthetic_fitness_of, client=dask_evaluator.dask.client)
    dask_states, dask_best = _run(text, par.evaluate, 4, seed=8)
    par.close()  # a borrowed client stays open
    assert dask_evaluator.dask.client.status == "running"
    assert dask_states == serial_states
    assert pickle.dumps(dask_best) == pickle.dumps(serial_best)
    assert len(set(serial_states)) == len(serial_states)  # generations really differ


def test_work_is_spread_over_the_workers(dask_evaluator: Any) -> None:
    client = dask_evaluator.dask.client
    assert len(client.scheduler_info()["workers"]) == 2
    assert set(client.run(worker_versions).values()) == {tuple(worker_versions().items())} or all(
        v == worker_versions() for v in client.run(worker_versions).values()
    )


class _GenerationSetter(neat.reporting.BaseReporter):
    """What `toolkit.evolve.RunReporter` does for the evaluator: tell it the generation."""

    def __init__(self, evaluator: Any) -> None:
        self.evaluator = evaluator

    def start_generation(self, generation: int) -> None:
        self.evaluator.generation = generation


def _real_run(text: str, evaluator: Any, generations: int) -> tuple[list[list[float]], bytes, list[int]]:
    from toolkit.neat_config import config_from_text

    pop = neat.Population(config_from_text(text), seed=5)
    pop.add_reporter(_GenerationSetter(evaluator))
    fits: list[list[float]] = []

    class Fits(neat.reporting.BaseReporter):
        def post_evaluate(self, config: Any, population: Any, species: Any, best: Any) -> None:
            fits.append([population[k].fitness for k in sorted(population)])

    pop.add_reporter(Fits())
    best = pop.run(evaluator, generations)
    return fits, pickle.dumps(best), list(evaluator.last_seeds)


def test_tiny_real_evolution_same_champion(real_setup: tuple[str, EnvSpec], dask_evaluator: Any) -> None:
    text, spec = real_setup
    with GenomeEvaluator(text, spec, _seeds_for, workers=1) as serial:
        ref = _real_run(text, serial, 2)
        ref_steps = serial.last_steps
    got = _real_run(text, dask_evaluator, 2)
    assert got == ref
    assert dask_evaluator.last_steps == ref_steps > 0
    assert len({f for gen in ref[0] for f in gen}) > 1  # fitness really varies between genomes


def test_map_env_matches_serial(real_setup: tuple[str, EnvSpec], dask_evaluator: Any) -> None:
    text, spec = real_setup
    args = [(s,) for s in (1, 2, 3, 1)]
    with GenomeEvaluator(text, spec, _seeds_for, workers=1) as serial:
        ref = serial.map_env(reset_observation_sum, args)
    assert dask_evaluator.map_env(reset_observation_sum, args) == ref
    assert dask_evaluator.evaluate([], [1]) == []


def test_make_evaluator_choices(real_setup: tuple[str, EnvSpec]) -> None:
    text, spec = real_setup
    plain = make_evaluator(text, spec, _seeds_for, workers=2)
    assert type(plain) is GenomeEvaluator and plain.workers == 2
    remote = make_evaluator(text, spec, _seeds_for, dask_address="tcp://127.0.0.1:1")
    assert isinstance(remote, DaskGenomeEvaluator) and remote.dask._client is None  # lazy: no connect yet
    with pytest.raises(ToolkitError, match="mutually exclusive"):
        make_evaluator(text, spec, _seeds_for, dask_address="tcp://x:1", dask_local=2)
    with pytest.raises(ToolkitError, match="at least 1 worker"):
        make_evaluator(text, spec, _seeds_for, dask_local=0)


def test_unreachable_scheduler_is_a_toolkit_error(real_setup: tuple[str, EnvSpec]) -> None:
    text, spec = real_setup
    ev = DaskGenomeEvaluator(text, spec, _seeds_for, address="tcp://127.0.0.1:9", timeout="1s")
    with pytest.raises(ToolkitError, match="cannot reach the scheduler"):
        ev.evaluate([object()], [1])
    ev.close()


def test_version_mismatch_is_refused() -> None:
    mine = worker_versions()

    class FakeClient:
        closed = False

        def run(self, fn: Any) -> dict[str, dict[str, str]]:
            return {"tcp://w1": dict(mine), "tcp://w2": {**mine, "pymunk": "0.0.1"}}

        def close(self) -> None:
            self.closed = True

    fake = FakeClient()
    with pytest.raises(ToolkitError, match=r"tcp://w2 differs.*pymunk 0.0.1"):
        _DaskClient(address="tcp://x:1")._check(fake)
    assert fake.closed
