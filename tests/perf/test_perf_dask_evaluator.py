"""Dask evaluation must reproduce the serial run exactly: same fitnesses, same populations, same
champion, for a pure synthetic fitness and for a tiny real evolution in the simulator."""

from __future__ import annotations

import os
import pickle
from typing import Any

import neat
import pytest
from perf_synthetic import (
    config_text,
    load_config,
    reset_observation_sum,
    synthetic_fitness,
    synthetic_fitness_of,
    worker_pid,
)

from toolkit.errors import ToolkitError

distributed = pytest.importorskip("distributed")
pytestmark = pytest.mark.slow  # one LocalCluster start-up (~5 s on 2 cores)

from toolkit.dask_evaluator import (  # noqa: E402
    DaskGenomeEvaluator,
    DaskParallelEvaluator,
    _check_versions,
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
    assert ev.dask._executor is None  # bridge process (and its LocalCluster) gone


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
    # A second client (its own bridge process) on the module's LocalCluster, as `--dask ADDRESS` does.
    with DaskParallelEvaluator(synthetic_fitness_of, address=dask_evaluator.dask.scheduler_address()) as par:
        dask_states, dask_best = _run(text, par.evaluate, 4, seed=8)
    assert dask_states == serial_states
    assert pickle.dumps(dask_best) == pickle.dumps(serial_best)
    assert len(set(serial_states)) == len(serial_states)  # generations really differ


def test_work_runs_in_worker_processes(dask_evaluator: Any) -> None:
    pids = dask_evaluator.map_env(worker_pid, [(i,) for i in range(6)])
    assert len(pids) == 6 and os.getpid() not in pids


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
    assert isinstance(remote, DaskGenomeEvaluator) and remote.dask._executor is None  # lazy: no connect yet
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
        _check_versions(fake)
    assert fake.closed


def test_toolkit_evolve_dask_gives_the_serial_champion(dask_evaluator: Any, tmp_path: Any) -> None:
    """End to end through `toolkit.evolve.run_evolution`, wired the way `toolkit evolve --dask` wires it."""
    import functools

    from toolkit.evolve import EvolveOptions, run_evolution

    tiny = dict(generations=2, pop=6, episodes=1, max_time_s=4.0, seed=3, progress=False)
    serial = run_evolution(EvolveOptions(out=tmp_path / "serial", workers=1, **tiny))
    factory = functools.partial(make_evaluator, dask_address=dask_evaluator.dask.scheduler_address())
    dask = run_evolution(EvolveOptions(out=tmp_path / "dask", workers=1, **tiny), make_evaluator=factory)
    assert pickle.dumps(dask.champion.genome) == pickle.dumps(serial.champion.genome)
    assert dask.champion.fitness == serial.champion.fitness
    assert [r["best_fitness"] for r in dask.rows] == [r["best_fitness"] for r in serial.rows]
    assert [r["env_steps"] for r in dask.rows] == [r["env_steps"] for r in serial.rows]


def _os_state(pid: int) -> str:
    """The kernel's view of a process: "gone", or its /proc state letter ("Z": dead, not yet reaped).

    Asked of the kernel rather than of `Process.is_alive()`, which reports a child as running when
    another thread collected its exit status first (multiprocessing's poll treats ECHILD as "not
    yet"). CI saw `is_alive()` true 10 s after close() had sent SIGTERM and then SIGKILL, twice in
    full xdist runs and never alone or under a synthetic load: a lost exit status is the likely
    explanation; a process that really still runs (any state but Z) still fails this check.
    """
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return "gone"


def test_terminate_kills_the_bridge_only(dask_evaluator: Any) -> None:
    """close(terminate=True) (GenomeEvaluator.__exit__ after an error) must not hang or hurt the cluster."""
    text = config_text(num_inputs=4, pop=6)
    par = DaskParallelEvaluator(synthetic_fitness_of, address=dask_evaluator.dask.scheduler_address())
    par.evaluate(
        [(g.key, g) for g in neat.Population(load_config(text), seed=1).population.values()],
        load_config(text),
    )
    bridge = next(iter(par.dask._executor._processes.values()))
    par.dask.close(terminate=True)
    bridge.join(timeout=10)
    assert _os_state(bridge.pid) in ("gone", "Z"), (bridge, _os_state(bridge.pid))
    assert dask_evaluator.map_env(worker_pid, [(0,)])  # the module's cluster still works
