"""Fitness evaluation of genomes in the simulator: episode seeds, policies, serial and process-pool runs.

Reproducibility rests on one rule: **a genome's fitness is a pure function of (genome, config,
episode seeds)**. Nothing here reads or leaves behind global random state that neat-python's
reproduction could see, and results are assigned back in genome order. So a seeded run gives the
same champion for any `--workers`: the evolutionary RNG lives only in the parent process and the
workers only compute numbers that do not depend on which worker computed them.

The episode seeds themselves live in `toolkit.seeds` (re-exported here).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import random
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import ToolkitError
from toolkit.neat_config import config_from_text, make_network
from toolkit.seeds import (  # noqa: F401  (re-exported: the seeds' old home)
    HELDOUT_SEED_BASE,
    SEED_SPACE,
    heldout_seeds,
    seed_globals,
    training_seeds,
    validation_seeds,
)


@dataclass(frozen=True)
class EnvSpec:
    """Everything needed to build the environment (picklable, so it can be sent to workers)."""

    scenario: str
    layout: dict[str, Any]
    max_time_s: float = 300.0
    control_dt: float = 0.1
    charge_early_end: bool = False  # training option of the env (``FitnessAccumulator.charge_time``)
    collision_penalty: float | None = None  # training option: per-collision cost (None = the scenario's)
    goal_progress: float = 0.0  # training option: reward per metre closed on the next goal (0 = off)
    exploration_cap: int | None = None  # training option: new cells paid (None = the scenario's cap)

    def make(self, render_mode: str | None = None) -> Any:
        """A fresh environment for this spec (imports the simulator, which registers the env ids)."""
        import gymnasium  # lazy, as sim below: only a process that builds an env pays for them

        import sim  # noqa: F401  (registers the RoverXxx-v0 ids)
        from sim.scenarios import UnknownScenario, get_scenario

        try:
            env_id = get_scenario(self.scenario).env_id
        except UnknownScenario as exc:
            raise ToolkitError(str(exc)) from None
        kwargs: dict[str, Any] = {"layout": self.layout, "max_time_s": self.max_time_s, "control_dt": self.control_dt}
        if self.charge_early_end:
            kwargs["charge_early_end"] = True
        if self.collision_penalty is not None:
            kwargs["collision_penalty"] = float(self.collision_penalty)
        if self.goal_progress:
            kwargs["goal_progress"] = float(self.goal_progress)
        if self.exploration_cap is not None:
            kwargs["exploration_cap"] = int(self.exploration_cap)
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        return gymnasium.make(env_id, **kwargs)


class NetworkPolicy:
    """obs -> action through neat-python's network; `reset()` clears recurrent state per episode.

    Outputs are clipped to the action box [-1, 1]: tanh already lies there, relu/sigmoid outputs
    may not, and the env contract takes normalised (v, omega).

    `net` is neat-python's own network (the reference). By default it is evaluated through
    `toolkit.native_net` (`native`: the same bits, ~50x faster at 730 inputs); `native=False`, the
    environment variable ``ROVER_NATIVE=0``, a missing C compiler, or a genome the interpreter
    cannot run exactly (custom functions, ...) evaluate `net` itself (`native` is then None).
    """

    def __init__(self, genome: Any, config: Any, native: bool = True) -> None:
        self.genome = genome
        self.config = config
        self.recurrent = not config.genome_config.feed_forward
        self.net = self._build()
        self.native: Any = None
        if native:
            # lazy, as lockstep below: native_net loads sim.native, and importing sim registers the
            # Gymnasium envs (~0.5 s), which `import toolkit.evaluators` should not cost
            from toolkit.native_net import native_network

            fast = native_network(self.net)
            self.native = fast if fast is not self.net else None

    def _build(self) -> Any:
        return make_network(self.genome, self.config)

    def reset(self) -> None:
        if self.recurrent:
            self.net.reset()
            if self.native is not None:
                self.native.reset()

    def __call__(self, obs: Sequence[float]) -> np.ndarray:
        if self.native is not None:
            # the ndarray straight into C (no list round trip); lists go through struct's float packing
            out = self.native.activate_array(obs)
        else:
            # ndarray.tolist() gives the same Python floats as float(x) per item, ~5x cheaper at 730 inputs.
            out = self.net.activate(obs.tolist() if hasattr(obs, "tolist") else [float(x) for x in obs])
        return np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0)


def run_policy_episode(env: Any, policy: Callable[[Any], Any], seed: int) -> Any:
    """One `sim.episode.run_episode`, with the global RNGs pinned to the episode seed."""
    from sim.episode import run_episode  # lazy: importing sim registers the Gymnasium envs

    seed_globals(seed)
    return run_episode(env, policy, seed)


def evaluate_genome(genome: Any, config: Any, env: Any, seeds: Sequence[int]) -> tuple[float, int]:
    """(mean episode fitness over `seeds`, env steps taken). The fitness of one genome."""
    policy = NetworkPolicy(genome, config)
    total = 0.0
    steps = 0
    for seed in seeds:
        result = run_policy_episode(env, policy, seed)
        total += float(result.fitness)
        steps += int(result.steps)
    return total / len(seeds), steps


# ---- worker processes --------------------------------------------------------------------------
# Each worker builds the config and the environment once (pool initializer) and then only receives
# (genome, seeds) pairs: genomes are small, configs and pymunk spaces are not.
_WORKER: dict[str, Any] = {}


def _init_worker(config_text: str, spec: EnvSpec) -> None:
    _WORKER["config"] = config_from_text(config_text)
    _WORKER["spec"] = spec
    _WORKER["env"] = spec.make()


def _worker_evaluate(task: tuple[Any, tuple[int, ...]]) -> tuple[float, int]:
    genome, seeds = task
    return evaluate_genome(genome, _WORKER["config"], _WORKER["env"], seeds)


def _env_cache(envs: list[Any], spec: EnvSpec) -> Callable[[int], list[Any]]:
    """`n -> envs[:n]`, making envs for `spec` as needed (lockstep: one env, one pymunk space, per genome)."""

    def get(n: int) -> list[Any]:
        while len(envs) < n:
            envs.append(spec.make())
        return envs[:n]

    return get


def _worker_evaluate_chunk(task: tuple[list[Any], tuple[int, ...]]) -> list[tuple[float, int]]:
    from toolkit.lockstep import evaluate_lockstep  # lazy: see NetworkPolicy

    genomes, seeds = task
    envs = _WORKER.setdefault("envs", [_WORKER["env"]])
    return evaluate_lockstep(genomes, _WORKER["config"], _env_cache(envs, _WORKER["spec"]), seeds)


def _worker_call(task: tuple[Callable[..., Any], tuple[Any, ...]]) -> Any:
    func, args = task
    return func(_WORKER["env"], *args)


def _context() -> multiprocessing.context.BaseContext:
    # fork is cheap and inherits the imported sim; spawn is the portable fallback (macOS, Windows).
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(method)


class GenomeEvaluator:
    """neat-python fitness function: evaluates a generation serially (workers=1) or in a Pool.

    `seeds_for(generation)` gives the generation's episode seeds; `generation` is set by the caller
    before each `Population.run` step (it reads `population.generation`). Counts env steps so the
    run can report steps per second.

    `lockstep` (off by default): each worker (or the process itself, workers=1) gets a chunk of
    genomes and evaluates them together with `toolkit.lockstep.evaluate_lockstep` -- one env per
    genome of the chunk, all networks in one native call per step. The fitness and step counts are
    the same bits as the per-genome path; `lockstep_chunks` chunks per worker (default 2) balance
    episodes that end at different steps.
    """

    def __init__(
        self,
        config_text: str,
        spec: EnvSpec,
        seeds_for: Callable[[int], list[int]],
        workers: int = 1,
        lockstep: bool = False,
        lockstep_chunks: int = 2,
    ) -> None:
        if workers < 1:
            raise ValueError("workers must be >= 1")
        if lockstep_chunks < 1:
            raise ValueError("lockstep_chunks must be >= 1")
        self.lockstep = bool(lockstep)
        self.lockstep_chunks = int(lockstep_chunks)
        self.config_text = config_text
        self.spec = spec
        self.seeds_for = seeds_for
        self.workers = workers
        self.generation = 0
        self.last_steps = 0
        self.last_seeds: list[int] = []
        self._pool: Any = None
        self._env: Any = None
        self._config: Any = None
        self._envs: list[Any] = []  # lockstep, workers=1: one env per genome (the first is _env)

    # context manager: the pool must be closed even when evolution raises
    def __enter__(self) -> GenomeEvaluator:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(terminate=exc_type is not None)

    def close(self, terminate: bool = False) -> None:
        """Stop the workers; `terminate` (after an error or Ctrl-C) does not wait for running tasks."""
        if self._pool is not None:
            if terminate:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
        for env in self._envs[1:]:
            env.close()
        self._envs = []
        if self._env is not None:
            self._env.close()
            self._env = None

    def start(self) -> None:
        """Start the worker processes (or the in-process env) now rather than at the first evaluation.

        `toolkit evolve` calls this before it creates the progress bar: forking while tqdm's monitor
        thread may hold a lock is the classic way to deadlock a child process.
        """
        self._ensure()

    def _ensure(self) -> None:
        if self.workers > 1 and self._pool is None:
            self._pool = _context().Pool(self.workers, initializer=_init_worker, initargs=(self.config_text, self.spec))
        elif self.workers == 1 and self._env is None:
            self._config = config_from_text(self.config_text)
            self._env = self.spec.make()

    def evaluate(self, genomes: Sequence[Any], seeds: Sequence[int]) -> list[tuple[float, int]]:
        """(fitness, steps) for each genome, in order."""
        self._ensure()
        seeds = tuple(int(s) for s in seeds)
        if self.lockstep:
            return self._evaluate_lockstep(genomes, seeds)
        if self._pool is not None:
            chunk = max(1, math.ceil(len(genomes) / (self.workers * 4)))
            return self._pool.map(_worker_evaluate, [(g, seeds) for g in genomes], chunksize=chunk)
        # In-process: keep neat-python's `random` stream untouched by the episodes.
        py_state, np_state = random.getstate(), np.random.get_state()
        try:
            return [evaluate_genome(g, self._config, self._env, seeds) for g in genomes]
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)

    def _evaluate_lockstep(self, genomes: Sequence[Any], seeds: tuple[int, ...]) -> list[tuple[float, int]]:
        from toolkit.lockstep import evaluate_lockstep  # lazy: see NetworkPolicy

        if not genomes:
            return []
        if self._pool is not None:
            size = max(1, math.ceil(len(genomes) / (self.workers * self.lockstep_chunks)))
            chunks = [list(genomes[i:i + size]) for i in range(0, len(genomes), size)]
            parts = self._pool.map(_worker_evaluate_chunk, [(c, seeds) for c in chunks], chunksize=1)
            return [r for part in parts for r in part]
        if not self._envs:
            self._envs.append(self._env)
        py_state, np_state = random.getstate(), np.random.get_state()
        try:
            return evaluate_lockstep(genomes, self._config, _env_cache(self._envs, self.spec), seeds)
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)

    def __call__(self, genomes: list[tuple[int, Any]], config: Any) -> None:
        """The `Population.run` fitness function: assigns `genome.fitness` in genome order."""
        seeds = self.seeds_for(self.generation)
        results = self.evaluate([g for _, g in genomes], seeds)
        for (_, genome), (fitness, _steps) in zip(genomes, results, strict=True):
            genome.fitness = float(fitness)
        self.last_seeds = list(seeds)
        self.last_steps = sum(steps for _, steps in results)

    def map_env(self, func: Callable[..., Any], arg_tuples: Iterable[tuple[Any, ...]]) -> list[Any]:
        """Run `func(env, *args)` for each args tuple, in order, in this evaluator's processes.

        `func` must be a module-level function (picklable). Used by `toolkit eval` to spread trials.
        """
        self._ensure()
        tasks = [(func, tuple(a)) for a in arg_tuples]
        if self._pool is not None:
            return self._pool.map(_worker_call, tasks, chunksize=1)
        py_state, np_state = random.getstate(), np.random.get_state()
        try:
            return [func(self._env, *args) for _, args in tasks]
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)


def default_workers() -> int:
    """All cores this process may use (sched_getaffinity honours taskset/cgroups where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
