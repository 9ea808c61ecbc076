"""Lockstep population evaluation (issue 6, in the spirit of TensorNEAT): many genomes, one C call a step.

`evaluate_genome` drives one rover at a time: per step one network call and one env step. Here all
genomes of a chunk (in `toolkit evolve`: all the genomes one worker gets) run the same episode seed
*together*: one env per genome (its own pymunk space; the same map, since every genome of a
generation gets the same episode seeds), stepped in lockstep. Each step gathers the observations
of the envs still running into one ``(n, inputs)`` array and evaluates all their networks with ONE
`toolkit.native_net.NativePopulation` C call; envs whose episode ended drop out of the call (their
networks are not run, so their state stays what the reference leaves). Recurrent networks keep
their own state and are reset at every episode start, as `NetworkPolicy.reset` does; feed-forward
networks keep neat's persistent values table across a genome's episodes, as the reference does.

Exactness (tests/perf/test_perf_lockstep.py): fitness and step counts are those of
`evaluate_genome` bit for bit -- same seeds, the same float mean over episodes in seed order, the
same step accounting -- and with ``record=True`` every episode's observations, actions and
trajectory too. This holds because each genome sees exactly the reference's inputs: the env is
reset with the same seed, the global RNGs are pinned to the episode seed before the resets (as
`run_policy_episode` does; the simulator does not draw from them while stepping), each network
row computes what ``NetworkPolicy.__call__`` computes (NativePopulation row g == NativeNetwork ==
neat-python, bit for bit), and the actions are clipped by the same ``np.clip``.

What it saves: per-step network overhead (one ctypes call and one clip for the chunk instead of one
per genome), and with ``batch=True`` (the default) the env stepping too: the chunk's envs are one
`sim.batch.BatchEngine`, stepped in its lean mode (`step_lean`: physics, LIDAR, observations and
the fitness bookkeeping of all rovers in two native calls a step, each episode's final info the
env's own) unless ``record`` asks for every step's pose (then `step`). docs/performance.md,
sections 3 and 5.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from toolkit import native_net
from toolkit.neat_config import make_network as neat_network
from toolkit.seeds import seed_globals

__all__ = ["LockstepNetworks", "evaluate_lockstep", "run_lockstep_episode"]

_ROW = native_net.HEADER_COLUMNS["row"]
_ACTIVE = native_net.HEADER_COLUMNS["active"]


class LockstepNetworks:
    """A `NativePopulation` whose C call evaluates only a selected subset of its genomes.

    `select(genomes)` names the genomes (indices into `nets`, in observation-row order) the next
    `activate(obs)` calls evaluate; the others are not touched (a terminated env's network keeps its
    state). The subset is a compact copy of the population's per-genome headers (absolute offsets
    into the shared node/link/value arrays, so nothing else is copied) with the observation row
    renumbered; recurrent buffer flips are written back to the population's headers when the
    selection changes or the networks are reset. Genomes the interpreter cannot run exactly use
    their neat-python network (as `NativePopulation` does).
    """

    def __init__(self, nets: Sequence[Any]) -> None:
        self.pop = native_net.NativePopulation(nets, strict=True)
        self.nets = self.pop.nets
        self.num_inputs, self.num_outputs = self.pop.num_inputs, self.pop.num_outputs
        self._headers = self.pop.headers
        self._pos = {int(g): p for p, g in enumerate(self.pop.native_genomes)}  # genome -> header row
        self._fallback = set(self.pop.fallback)
        self._selected: list[int] = []
        self._sub_pos = np.zeros(0, dtype=np.int64)
        self._hdr = np.zeros((1, len(native_net.HEADER_COLUMNS)), dtype=np.int64)
        self._fb: list[tuple[int, int]] = []
        self.select(range(len(self.nets)))

    @classmethod
    def from_genomes(cls, genomes: Sequence[Any], config: Any) -> LockstepNetworks:
        return cls([neat_network(g, config) for g in genomes])

    def _sync(self) -> None:
        # the subset's recurrent buffer flips back into the population's headers
        if self._headers is not None and self._sub_pos.size:
            self._headers[self._sub_pos, _ACTIVE] = self._hdr[: self._sub_pos.size, _ACTIVE]

    def select(self, genomes: Sequence[int] | range) -> None:
        """Evaluate these genomes (row r of `activate`'s obs is genome ``genomes[r]``) from now on."""
        self._sync()
        self._selected = [int(g) for g in genomes]
        native_rows = [(r, self._pos[g]) for r, g in enumerate(self._selected) if g in self._pos]
        self._fb = [(r, g) for r, g in enumerate(self._selected) if g in self._fallback]
        self._sub_pos = np.array([p for _r, p in native_rows], dtype=np.int64)
        if self._headers is not None and native_rows:
            hdr = np.ascontiguousarray(self._headers[self._sub_pos])
            hdr[:, _ROW] = [r for r, _p in native_rows]
            self._hdr = hdr

    def reset(self) -> None:
        """Fresh state for every network (a new episode for recurrent genomes); keeps the selection."""
        self._sync()
        self.pop.reset()
        self._sub_pos, selected = np.zeros(0, dtype=np.int64), self._selected
        self.select(selected)

    def activate(self, obs: np.ndarray) -> np.ndarray:
        """(len(selection), num_inputs) float64 C-contiguous -> (len(selection), num_outputs), one C call."""
        m = len(self._selected)
        if obs.shape != (m, self.num_inputs) or obs.dtype != np.float64 or not obs.flags.c_contiguous:
            raise ValueError(f"obs must be a C-contiguous float64 array of shape ({m}, {self.num_inputs})")
        out = np.empty((m, self.num_outputs), dtype=np.float64)
        n_native = int(self._sub_pos.size)
        if n_native:
            status = self.pop.run_headers(self._hdr[:n_native], obs, out)
            if status is not None:
                if np.any(status == native_net.STATUS_BAD):
                    raise RuntimeError("native network: invalid program (this is a bug)")
                bad = np.nonzero(status)[0].tolist()
                genomes = [self._selected[int(self._hdr[i, _ROW])] for i in bad]
                raise OverflowError(errno.ERANGE, f"{os.strerror(errno.ERANGE)} (genomes {genomes})")
        for r, g in self._fb:
            out[r] = self.nets[g].activate(obs[r].tolist())  # NetworkPolicy's neat path: obs.tolist()
        return out


def _episode_result(env: Any, info: dict[str, Any], steps: int, poses: list[Any], observations: list[np.ndarray],
                    actions: list[np.ndarray], seed: int) -> Any:
    """The `sim.episode.EpisodeResult` that `run_episode` builds from the same data."""
    from sim.episode import EpisodeResult  # lazy: sim registers the Gymnasium envs on import

    width = env.observation_space.shape[0]
    return EpisodeResult(
        fitness=float(info["fitness"]), terms=dict(info["fitness_terms"]), success=bool(info["success"]),
        collisions=int(info["collisions"]), time_s=float(info["sim_time"]),
        area_explored=float(info["area_explored"]), steps=steps,
        trajectory=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        observations=np.asarray(observations, dtype=np.float64).reshape(-1, width),
        actions=np.asarray(actions, dtype=np.float64).reshape(-1, 2),
        targets_visited=int(info["targets_visited"]), num_targets=int(info["num_targets"]), seed=seed, info=info)


_ENGINES: dict[tuple[int, ...], tuple[list[Any], Any]] = {}


def _engine_for(envs: Sequence[Any]) -> Any:
    """The `sim.batch.BatchEngine` over exactly these envs (kept per env list: its caches persist).

    The env objects are held with the engine, so an id in the key can never be reused by another env.
    """
    key = tuple(id(e) for e in envs)
    hit = _ENGINES.get(key)
    if hit is None:
        from sim.batch import BatchEngine  # lazy: sim registers the Gymnasium envs on import

        if len(_ENGINES) > 32:
            _ENGINES.clear()
        hit = _ENGINES[key] = (list(envs), BatchEngine(list(envs)))
    return hit[1]


def run_lockstep_episode(nets: LockstepNetworks, envs: Sequence[Any], seed: int, recurrent: bool,
                         record: bool = False, batch: bool = True) -> list[Any]:
    """One episode with seed `seed` for every genome of `nets` (env ``envs[g]`` for genome g), in lockstep.

    Returns per genome ``(fitness, steps)``, or with `record` the `EpisodeResult` that
    ``run_policy_episode(env, NetworkPolicy(genome, config), seed)`` returns (observations,
    actions, trajectory and info included). `batch` steps the envs through `sim.batch.BatchEngine`
    (physics, LIDAR and observations of all rovers in one native call each; the same bits as
    stepping each env, tests/sim/test_sim_batch.py); False steps them one by one.
    """
    n = len(nets.nets)
    if len(envs) < n:
        raise ValueError(f"{n} genomes need {n} envs, got {len(envs)}")
    engine = _engine_for(envs[:n]) if batch else None
    seed_globals(seed)  # as run_policy_episode; the resets and steps of the sim draw only from their own RNGs
    obs = np.empty((n, nets.num_inputs), dtype=np.float64)
    poses: list[list[Any]] = [[] for _ in range(n)]
    observations: list[list[np.ndarray]] = [[] for _ in range(n)]
    actions_of: list[list[np.ndarray]] = [[] for _ in range(n)]
    for g in range(n):
        first, info = engine.reset(g, seed=seed) if engine is not None else envs[g].reset(seed=seed)
        obs[g] = first
        if record:
            poses[g].append(info["pose"])
            observations[g].append(np.asarray(first, dtype=np.float64))
    if recurrent:
        nets.reset()  # NetworkPolicy.reset: recurrent state per episode; feed-forward tables persist
    running = list(range(n))
    nets.select(running)
    steps = [0] * n
    results: list[Any] = [None] * n
    while running:
        # NetworkPolicy.__call__ + run_episode: clip to the action box, then reshape(2) per row
        actions = np.clip(nets.activate(obs), -1.0, 1.0).reshape(len(running), 2)
        ended: list[int] = []
        if engine is not None and not record:
            # lean mode: no per-step infos; each episode's final info, the same dict, at its end
            full = np.zeros((n, 2), dtype=np.float64)
            full[running] = actions
            res = engine.step_lean(full)
            ends = res.terminated | res.truncated
            for r, g in enumerate(running):
                steps[g] += 1
                if ends[g]:
                    ended.append(r)
                    results[g] = (float(res.infos[g]["fitness"]), steps[g])
            if len(ended) < len(running):
                obs = res.obs[[g for g in running if not ends[g]]]  # (a copy, C-contiguous)
                if obs.shape[1] != nets.num_inputs:
                    raise ValueError(f"observations of width {obs.shape[1]} for networks of {nets.num_inputs} inputs")
            if ended:
                running = [g for g in running if not ends[g]]
                nets.select(running)
            continue
        if engine is not None:
            full = np.zeros((n, 2), dtype=np.float64)
            full[running] = actions
            res = engine.step(full)
        for r, g in enumerate(running):
            if engine is not None:
                o, terminated, truncated, info = res.obs[g], bool(res.terminated[g]), bool(res.truncated[g]), res.infos[g]
            else:
                o, _reward, terminated, truncated, info = envs[g].step(actions[r])
            steps[g] += 1
            if record:
                actions_of[g].append(actions[r])
                poses[g].append(info["pose"])
            if terminated or truncated:
                ended.append(r)
                results[g] = (_episode_result(envs[g], info, steps[g], poses[g], observations[g], actions_of[g], seed)
                              if record else (float(info["fitness"]), steps[g]))
            else:
                obs[r] = o
                if record:
                    observations[g].append(np.asarray(o, dtype=np.float64))
        if ended:
            keep = np.ones(len(running), dtype=bool)
            keep[ended] = False
            obs = np.ascontiguousarray(obs[keep])
            running = [g for g, k in zip(running, keep.tolist(), strict=True) if k]
            nets.select(running)
    return results


def evaluate_lockstep(genomes: Sequence[Any], config: Any, envs: Sequence[Any] | Callable[[int], Sequence[Any]],
                      seeds: Sequence[int]) -> list[tuple[float, int]]:
    """``[evaluate_genome(g, config, env, seeds) for g in genomes]``, bit for bit, in lockstep.

    `envs` is a list with at least one env per genome (separate envs: each rover needs its own
    pymunk space), or a callable ``n -> list`` that supplies them (a worker's growing cache).
    """
    if not genomes:
        return []
    if not seeds:
        raise ZeroDivisionError("no episode seeds")  # what evaluate_genome's mean raises
    env_list = envs(len(genomes)) if callable(envs) else envs
    nets = LockstepNetworks.from_genomes(genomes, config)  # fresh networks, as NetworkPolicy builds per call
    recurrent = not config.genome_config.feed_forward
    totals = [0.0] * len(genomes)
    steps = [0] * len(genomes)
    for seed in seeds:
        for g, (fitness, taken) in enumerate(run_lockstep_episode(nets, env_list, int(seed), recurrent)):
            totals[g] += float(fitness)
            steps[g] += int(taken)
    return [(total / len(seeds), taken) for total, taken in zip(totals, steps, strict=True)]
