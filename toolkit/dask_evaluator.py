"""Genome evaluation on a Dask distributed cluster: `toolkit evolve --dask ADDRESS` / `--dask-local N`.

Why Dask: evaluation is the only part of a generation that scales out (neat-python's reproduction
and speciation stay in the parent process), and Dask distributed is an existing, maintained engine
with a scheduler, worker nannies, retries and a dashboard, so we do not write our own.

Identical champion to the serial run, because nothing here changes *what* is computed:

* a genome's fitness is a pure function of (genome, config text, episode seeds) -- the contract of
  `toolkit.evaluators` -- so it does not matter which worker computes it;
* results are gathered in the order the genomes were submitted (`Client.gather` on the list of
  futures), and assigned back in genome order by the inherited `GenomeEvaluator.__call__`;
* the evolutionary RNG lives only in this process, and Dask never runs here: the Dask client (and,
  for `--dask-local`, the whole LocalCluster) lives in a separate *bridge* process, because Dask
  draws from the global `random` -- neat-python's stream -- from its own IO thread (see
  `_DaskClient`); live neat configs are shipped as detached copies (see `_detached_config`);
* each worker process evaluates one genome at a time (a process-wide lock), because episodes seed
  the *global* `random` / `numpy.random` (see `toolkit.seeds.seed_globals`) and two threads
  of one worker would race on them. Run workers with `--nthreads 1`; the lock makes more threads
  safe, merely useless.

Workers need this package and the same neat-python / pymunk / numpy versions (checked on connect,
because a different pymunk would give different episodes). The bridge is started with the `spawn`
method, so a script that builds an evaluator must guard its entry point with
`if __name__ == "__main__":` (the `toolkit` command does). Start a cluster with e.g.

    dask scheduler                                  # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1
    toolkit evolve --dask tcp://HOST:8786 ...
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import pickle
import sys
import threading
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict
from typing import Any

from toolkit.errors import ToolkitError
from toolkit.evaluators import EnvSpec, GenomeEvaluator, evaluate_genome

__all__ = [
    "DaskGenomeEvaluator",
    "DaskParallelEvaluator",
    "make_evaluator",
    "worker_versions",
]

# ---- worker side ---------------------------------------------------------------------------------
# Each worker process builds a config and an environment once per (config text, env spec) and keeps
# them, like the process pool's initializer does: genomes are small, configs and pymunk spaces not.
_WORKER_STATE: dict[tuple[str, str], tuple[Any, Any]] = {}
_WORKER_LOCK = threading.Lock()


def _state_key(config_text: str, spec: EnvSpec) -> tuple[str, str]:
    return hashlib.sha256(config_text.encode()).hexdigest(), json.dumps(asdict(spec), sort_keys=True)


def _worker_state(config_text: str, spec: EnvSpec) -> tuple[Any, Any]:
    key = _state_key(config_text, spec)
    state = _WORKER_STATE.get(key)
    if state is None:
        from toolkit.neat_config import config_from_text

        state = (config_from_text(config_text), spec.make())
        _WORKER_STATE[key] = state
    return state


def _dask_evaluate_genome(
    genome: Any, config_text: str, spec: EnvSpec, seeds: tuple[int, ...]
) -> tuple[float, int]:
    """(fitness, steps) of one genome: `toolkit.evaluators.evaluate_genome` in this worker's env."""
    with _WORKER_LOCK:
        config, env = _worker_state(config_text, spec)
        return evaluate_genome(genome, config, env, seeds)


def _dask_call_env(
    args: tuple[Any, ...], env_func: Callable[..., Any], config_text: str, spec: EnvSpec
) -> Any:
    """`env_func(env, *args)` in this worker's env (for `map_env`, used by `toolkit eval`)."""
    with _WORKER_LOCK:
        _, env = _worker_state(config_text, spec)
        return env_func(env, *args)


def _dask_call_fitness(genome: Any, eval_function: Callable[[Any, Any], float], config: Any) -> float:
    """`eval_function(genome, config)` for `DaskParallelEvaluator`."""
    with _WORKER_LOCK:
        return eval_function(genome, config)


def worker_versions() -> dict[str, str]:
    """Versions that decide an episode's numbers; must match between this process and every worker."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": ".".join(str(v) for v in sys.version_info[:3])}
    for dist in ("neat-python", "pymunk", "numpy", "gymnasium", "rover-toolkit"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "missing"
    return out


# ---- client side ---------------------------------------------------------------------------------


class _DaskSession:
    """A `distributed.Client` (on a scheduler address, or on a LocalCluster it owns). Lives in the
    bridge process only; see `_DaskClient` for why."""

    def __init__(
        self, address: str | None, n_workers: int | None, check_versions: bool, timeout: str
    ) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ToolkitError('Dask is not installed: pip install "dask[distributed]==2026.8.0"') from exc
        self.cluster: Any = None
        if n_workers is not None:
            # processes=True: pymunk and the GIL; one thread each: episodes seed the global RNGs.
            self.cluster = LocalCluster(
                n_workers=n_workers,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
                silence_logs=logging.WARNING,
            )
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=timeout)
            except OSError as exc:
                raise ToolkitError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
        if check_versions:
            _check_versions(self.client)

    def map_ordered(self, func: Callable[..., Any], items: list[Any], kwargs: dict[str, Any]) -> list[Any]:
        batch = uuid.uuid4().hex
        # Explicit unique keys and pure=False: genomes are not hashed for deduplication, and two
        # equal-looking genomes are still two tasks.
        keys = [f"{getattr(func, '__name__', 'task')}-{batch}-{i}" for i in range(len(items))]
        futures = self.client.map(func, items, key=keys, pure=False, **kwargs)
        try:
            return self.client.gather(futures)  # in the order of `futures`, i.e. of `items`
        finally:
            for f in futures:
                f.release()

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _check_versions(client: Any) -> None:
    mine = worker_versions()
    theirs = client.run(worker_versions)
    bad = {w: v for w, v in theirs.items() if v != mine}
    if bad:
        w, v = next(iter(bad.items()))
        diff = ", ".join(f"{k} {v.get(k)} (here {mine[k]})" for k in mine if v.get(k) != mine[k])
        client.close()
        raise ToolkitError(
            f"Dask worker {w} differs from this process: {diff}; results would not be identical"
        )


# ---- bridge process: holds the Dask client so that this process never imports distributed -------
_BRIDGE: dict[str, Any] = {}


def _bridge_call(op: str, spec: tuple[Any, ...], payload: Any = None) -> Any:
    """Runs in the bridge process: connect on first use, then `map` / `address` / `close`."""
    session = _BRIDGE.get("session")
    if op == "close":
        if session is not None:
            session.close()
            _BRIDGE.clear()
        return None
    if session is None:
        session = _BRIDGE["session"] = _DaskSession(*spec)
    if op == "address":
        return session.client.scheduler.address
    if op == "map":
        func, items, kwargs = payload
        return session.map_ordered(func, items, kwargs)
    raise ValueError(op)


class _DaskClient:
    """Dask from this process's point of view: a separate *bridge* process owns the Dask client
    (and, for `--dask-local`, the LocalCluster and its scheduler).

    Why a bridge: Dask draws from the *global* `random` in whatever process runs its client and
    scheduler (gather's worker choice, `dask.sizeof` sampling of large objects, message
    compression sampling, connection back-off), from its IO-loop thread, at moments of its own
    choosing -- and the global `random` is neat-python's evolutionary stream. Saving/restoring
    the state around each generation is not enough (measured: the IO-loop thread still draws
    after `gather` returns, and runs diverged). With the client in another process, nothing
    Dask does can touch this process's RNG, so a seeded run is exactly the serial run.
    """

    def __init__(
        self,
        address: str | None = None,
        n_workers: int | None = None,
        check_versions: bool = True,
        timeout: str = "30s",
    ) -> None:
        if (address is None) == (n_workers is None):
            raise ValueError("give exactly one of address, n_workers")
        if n_workers is not None and n_workers < 1:
            raise ToolkitError(f"--dask-local needs at least 1 worker, got {n_workers}")
        self.address = address
        self.n_workers = n_workers
        self.spec = (address, n_workers, check_versions, timeout)
        self._executor: Any = None

    def _call(self, op: str, payload: Any = None) -> Any:
        if self._executor is None:
            import concurrent.futures
            import multiprocessing

            # spawn: a clean interpreter (no forked locks or threads of ours); not daemonic, so a
            # LocalCluster may start its worker processes from it.
            self._executor = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn")
            )
        return self._executor.submit(_bridge_call, op, self.spec, payload).result()

    def connect(self) -> None:
        """Connect now (start the LocalCluster) instead of at the first evaluation."""
        self._call("address")

    def scheduler_address(self) -> str:
        """The scheduler's address (for a LocalCluster: where other clients can connect)."""
        return str(self._call("address"))

    def map_ordered(self, func: Callable[..., Any], items: Sequence[Any], **kwargs: Any) -> list[Any]:
        """[func(item, **kwargs) for item in items] on the cluster, results in the order of `items`."""
        if not items:
            return []
        return list(self._call("map", (func, list(items), kwargs)))

    def close(self, terminate: bool = False) -> None:
        """Close the Dask client (and LocalCluster) in the bridge, then the bridge.

        `terminate` (after an error or Ctrl-C, as `GenomeEvaluator.close` has it): a map may still
        be running in the bridge, and a polite close would queue behind it, so the bridge process is
        terminated instead (SIGTERM, then SIGKILL if it is still alive 3 s later; each join waits at
        most 3 + 5 s); a LocalCluster's nannies notice their parent is gone and exit.
        """
        executor, self._executor = self._executor, None
        if executor is None:
            return
        if terminate:
            procs = list(getattr(executor, "_processes", {}).values())
            for proc in procs:
                proc.terminate()
            for proc in procs:
                # SIGTERM can be caught or deferred (a handler installed by a library, a long C
                # call); a bridge that outlives its parent would hold the cluster, so escalate.
                proc.join(timeout=3)
                if proc.is_alive():
                    proc.kill()
                    proc.join(timeout=5)
            executor.shutdown(wait=False, cancel_futures=True)
            return
        try:
            executor.submit(_bridge_call, "close", self.spec).result()
        finally:
            executor.shutdown(wait=True)


class DaskGenomeEvaluator(GenomeEvaluator):
    """`toolkit.evaluators.GenomeEvaluator` whose work runs on a Dask cluster instead of a Pool.

    Same constructor arguments as `GenomeEvaluator` (minus `workers`) plus where the cluster is:
    `address` (a running scheduler) or `n_workers` (a LocalCluster of that many processes, created
    on first use and closed by `close()`). Same `evaluate`, `__call__`, `start`,
    `map_env`, `generation`, `last_steps`, `last_seeds`, context manager.
    """

    def __init__(
        self,
        config_text: str,
        spec: EnvSpec,
        seeds_for: Callable[[int], list[int]],
        address: str | None = None,
        n_workers: int | None = None,
        check_versions: bool = True,
        timeout: str = "30s",
    ) -> None:
        super().__init__(config_text, spec, seeds_for, workers=1)
        self.dask = _DaskClient(
            address=address, n_workers=n_workers, check_versions=check_versions, timeout=timeout
        )
        self.workers = n_workers or 0  # informational: the cluster decides how many really work

    def _ensure(self) -> None:
        self.dask.connect()  # `start()` (inherited) calls this: connect before the progress bar exists

    def evaluate(self, genomes: Sequence[Any], seeds: Sequence[int]) -> list[tuple[float, int]]:
        """(fitness, steps) for each genome, in order."""
        seeds = tuple(int(s) for s in seeds)
        results = self.dask.map_ordered(
            _dask_evaluate_genome, list(genomes), config_text=self.config_text, spec=self.spec, seeds=seeds
        )
        return [(float(f), int(s)) for f, s in results]

    def map_env(self, func: Callable[..., Any], arg_tuples: Iterable[tuple[Any, ...]]) -> list[Any]:
        """Run `func(env, *args)` for each args tuple on the cluster, results in order."""
        return self.dask.map_ordered(
            _dask_call_env,
            [tuple(a) for a in arg_tuples],
            env_func=func,  # not `func=`: that is Client.map's own first parameter
            config_text=self.config_text,
            spec=self.spec,
        )

    def close(self, terminate: bool = False) -> None:
        """Close the Dask client (and the LocalCluster we started), then the base class's resources."""
        self.dask.close(terminate=terminate)
        super().close(terminate=terminate)


class DaskParallelEvaluator:
    """neat-python's `ParallelEvaluator` interface on Dask: `evaluate(genomes, config)` for any
    module-level `eval_function(genome, config) -> fitness` (used for tests and non-sim fitnesses).
    """

    def __init__(
        self,
        eval_function: Callable[[Any, Any], float],
        address: str | None = None,
        n_workers: int | None = None,
        check_versions: bool = False,
    ) -> None:
        self.eval_function = eval_function
        self.dask = _DaskClient(address=address, n_workers=n_workers, check_versions=check_versions)

    def __enter__(self) -> DaskParallelEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def evaluate(self, genomes: list[tuple[int, Any]], config: Any) -> None:
        """Assign `genome.fitness` for every (id, genome), in genome order."""
        frozen = _detached_config(config)
        fits = self.dask.map_ordered(
            _dask_call_fitness, [g for _, g in genomes], eval_function=self.eval_function, config=frozen
        )
        for (_, genome), fit in zip(genomes, fits, strict=True):
            genome.fitness = fit

    def close(self) -> None:
        self.dask.close()


def _detached_config(config: Any) -> Any:
    """A copy of a live `neat.Config` that is safe to ship to workers.

    neat-python 2.0.0's `DefaultGenomeConfig.__getstate__` *consumes* a node id from the live node
    indexer each time the config is pickled, so sending the live config (as neat's own
    ParallelEvaluator does) shifts every later hidden-node id and the run diverges from the serial
    one. We pickle once, then put the consumed id back on the live counter.
    """
    genome_config = config.genome_config
    copy = pickle.loads(pickle.dumps(config, protocol=pickle.HIGHEST_PROTOCOL))
    indexer = copy.genome_config.node_indexer
    if indexer is not None:
        consumed = next(indexer)
        genome_config.node_indexer = itertools.count(consumed)
        copy.genome_config.node_indexer = itertools.count(consumed)
    return copy


def make_evaluator(
    config_text: str,
    spec: EnvSpec,
    seeds_for: Callable[[int], list[int]],
    workers: int = 1,
    dask_address: str | None = None,
    dask_local: int | None = None,
) -> GenomeEvaluator:
    """The evaluator `toolkit evolve` should use: a process pool, or Dask when asked for.

    `dask_address` = `--dask SCHEDULER_ADDRESS`, `dask_local` = `--dask-local N`; at most one of them.
    """
    if dask_address is not None and dask_local is not None:
        raise ToolkitError("--dask and --dask-local are mutually exclusive")
    if dask_address is not None:
        return DaskGenomeEvaluator(config_text, spec, seeds_for, address=dask_address)
    if dask_local is not None:
        return DaskGenomeEvaluator(config_text, spec, seeds_for, n_workers=dask_local)
    return GenomeEvaluator(config_text, spec, seeds_for, workers=workers)
