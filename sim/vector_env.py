"""``RoverVectorEnv``: a Gymnasium 1.x vector env of the toolkit's scenarios on the batched engine.

Why: RL baselines (docs/rl.md) step many envs per update; with ``SyncVectorEnv`` each sub-env
pays its whole Python step alone. This vector env steps all sub-envs through ``sim.batch``
(its lean mode: two native calls a step for all of them, each env's info from its kernel block
by the env's own ``_info``; ``step`` where lean mode does not run the envs) and returns exactly what
``gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(env_id, **kwargs)] * n)`` returns, bit
for bit -- observations, rewards, terminations, truncations, the info dict with its ``_key``
masks in the same key order, and the same autoreset (``NEXT_STEP`` by default, as Gymnasium
1.x; ``SAME_STEP`` with ``final_obs``/``final_info``; ``DISABLED`` with ``reset_mask``).
tests/sim/test_sim_batch.py compares the two.
"""

from __future__ import annotations

from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from sim.batch import BatchEngine, LeanStep

_SCALARS = (int, float, bool)


def batch_infos(num_envs: int, items: list[tuple[int, dict[str, Any]]]) -> dict[str, Any] | None:
    """``VectorEnv._add_info`` applied to ``items`` (env index, info) in order, in one pass.

    Why: ``_add_info`` is called per env and per key and allocates a mask per call; for the
    rover envs' 13 keys and two nested dicts it cost more than a third of a vector step. This
    builds the same dict (keys in the same order, each ``_key`` mask right after its key, the
    same dtypes and values). It returns None where it cannot promise that (a key that is a dict
    for one env and not for another), and the caller falls back to ``_add_info``.
    """
    if len(items) == num_envs and [i for i, _ in items] == list(range(num_envs)):
        same = _same_keys_infos(num_envs, [info for _, info in items])
        if same is not None:
            return same
    groups: dict[str, tuple[list[int], list[Any]]] = {}
    for i, info in items:
        for key, value in info.items():
            group = groups.get(key)
            if group is None:
                groups[key] = ([i], [value])
            else:
                group[0].append(i)
                group[1].append(value)
    out: dict[str, Any] = {}
    for key, (index, values) in groups.items():
        first = values[0]
        types = set(map(type, values))
        nested = [issubclass(t, dict) for t in types]
        if key == "final_obs":
            array: Any = np.full(num_envs, fill_value=None, dtype=object)
            for i, value in zip(index, values, strict=True):
                array[i] = value
        elif any(nested):
            if not all(nested):
                return None
            array = batch_infos(num_envs, list(zip(index, values, strict=True)))
            if array is None:
                return None
        else:
            kind = type(first)
            if kind in _SCALARS or issubclass(kind, np.number):
                array = np.zeros(num_envs, dtype=kind)
            elif isinstance(first, np.ndarray):
                array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
            else:
                array = np.full(num_envs, fill_value=None, dtype=object)
            if len(types) == 1 and kind in _SCALARS:
                array[index] = values  # (the same casts as one assignment each)
            else:
                for i, value in zip(index, values, strict=True):
                    array[i] = value
        mask = np.zeros(num_envs, dtype=np.bool_)
        mask[index] = True
        out[key], out[f"_{key}"] = array, mask
    return out


def _same_keys_infos(num_envs: int, infos: list[dict[str, Any]]) -> dict[str, Any] | None:
    """``batch_infos`` where env i's info is ``infos[i]`` and all have the same keys in the same
    order (a step without resets, or with resets only): the general path's arrays, column by
    column (its key order is then the first info's, every mask all True). None where the keys
    differ (at any depth): the general path then builds the dict."""
    keys = list(infos[0])
    if any(list(info) != keys for info in infos):
        return None
    out: dict[str, Any] = {}
    for key in keys:
        values = [info[key] for info in infos]
        types = set(map(type, values))
        nested = [issubclass(t, dict) for t in types]
        first = values[0]
        if key == "final_obs" or not any(nested):
            kind = type(first)
            if key == "final_obs":
                array: Any = np.full(num_envs, fill_value=None, dtype=object)
            elif kind in _SCALARS or issubclass(kind, np.number):
                array = np.zeros(num_envs, dtype=kind)
            elif isinstance(first, np.ndarray):
                array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
            else:
                array = np.full(num_envs, fill_value=None, dtype=object)
            if key != "final_obs" and len(types) == 1 and kind in _SCALARS:
                array[:] = values  # (the general path's one assignment, over every env)
            else:
                for i, value in enumerate(values):
                    array[i] = value
        else:
            if not all(nested):
                return None
            array = _same_keys_infos(num_envs, values)
            if array is None:
                return None
        out[key], out[f"_{key}"] = array, np.ones(num_envs, dtype=np.bool_)
    return out


def merge_infos(num_envs: int, order: list[str], col_index: list[int], columns: dict[str, Any],
                items: list[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
    """``batch_infos`` of env infos given partly as columns (``columns[key][r]`` is env
    ``col_index[r]``'s value, as ``BatchEngine.lean_info_columns`` builds them; these envs have
    every key of ``order``) and partly as dicts (``items``: the other envs, each once; their keys
    a subsequence of ``order``), keys in ``order``: the same arrays, dtypes (from the first env
    that has the key, in env order, as there) and masks. Why: in a lean vector step only the envs
    that ended or were reset have a dict."""
    if not items and len(col_index) == num_envs and col_index == list(range(num_envs)):
        # every env a column, in order: the columns are the arrays (fresh ones, as there)
        direct: dict[str, Any] = {}
        for key in order:
            column = columns[key]
            direct[key] = (merge_infos(num_envs, list(column), col_index, column, []) if isinstance(column, dict)
                           else column)
            direct[f"_{key}"] = np.ones(num_envs, dtype=np.bool_)
        return direct
    first_col = col_index[0] if col_index else num_envs
    out: dict[str, Any] = {}
    for key in order:
        has = [(i, info[key]) for i, info in items if key in info]
        if not has and not col_index:
            continue
        column = columns[key] if col_index else None
        if isinstance(column, dict) or (column is None and isinstance(has[0][1], dict)):
            sub = column if isinstance(column, dict) else {}
            out[key] = merge_infos(num_envs, list(sub) if sub else list(has[0][1]), col_index if sub else [], sub, has)
        else:
            lead = min(has, key=lambda iv: iv[0]) if has else None
            if lead is not None and lead[0] < first_col:
                value = lead[1]
                kind = type(value)
                if kind in _SCALARS or issubclass(kind, np.number):
                    array: Any = np.zeros(num_envs, dtype=kind)
                elif isinstance(value, np.ndarray):
                    array = np.zeros((num_envs, *value.shape), dtype=value.dtype)
                else:
                    array = np.full(num_envs, fill_value=None, dtype=object)
            elif column.dtype == object:
                array = np.full(num_envs, fill_value=None, dtype=object)
            else:
                array = np.zeros(num_envs, dtype=column.dtype)
            if col_index:
                if array.dtype == object:
                    for r, i in enumerate(col_index):
                        array[i] = column[r]
                else:
                    array[col_index] = column
            for i, value in has:
                array[i] = value
            out[key] = array
        out[f"_{key}"] = _mask(num_envs, [*col_index, *(i for i, _ in has)])
    return out


def _same_info(real: dict[str, Any], columns: dict[str, Any], r: int) -> bool:
    """Whether row r of ``columns`` holds ``real``'s values: the same keys in order and, per key,
    the same value and type once put in an array the way ``batch_infos`` does."""
    if list(real) != list(columns):
        return False
    for key, value in real.items():
        column = columns[key]
        if isinstance(value, dict):
            if not isinstance(column, dict) or not _same_info(value, column, r):
                return False
            continue
        if isinstance(column, dict):
            return False
        kind = type(value)
        if kind in _SCALARS:
            want = np.zeros(1, dtype=kind)
            want[0] = value
            if column.dtype != want.dtype or column[r:r + 1].tobytes() != want.tobytes():
                return False
        elif column.dtype != object or type(column[r]) is not kind or column[r] != value:
            return False
    return True


def _mask(num_envs: int, index: list[int]) -> np.ndarray:
    mask = np.zeros(num_envs, dtype=np.bool_)
    mask[index] = True
    return mask


class RoverVectorEnv(VectorEnv):
    """``num_envs`` copies of ``env_id`` (built with ``kwargs``) on one ``BatchEngine``."""

    def __init__(self, env_id: str, num_envs: int, autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 native: bool | None = None, **kwargs: Any) -> None:
        super().__init__()
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.env_id = env_id
        self.engine = BatchEngine.make(env_id, num_envs, native=native, **kwargs)
        self.envs = self.engine.envs
        self.num_envs = num_envs
        self.autoreset_mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        first = self.envs[0]
        self.metadata = dict(first.metadata)
        self.metadata["autoreset_mode"] = self.autoreset_mode
        self.render_mode = first.render_mode
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._env_obs: list[Any] = [None] * num_envs
        self._observations = create_empty_array(self.single_observation_space, n=num_envs, fn=np.zeros)
        self._rewards = np.zeros((num_envs,), dtype=np.float64)
        self._terminations = np.zeros((num_envs,), dtype=np.bool_)
        self._truncations = np.zeros((num_envs,), dtype=np.bool_)
        self._autoreset_envs = np.zeros((num_envs,), dtype=np.bool_)
        # step through the engine's lean mode (per-step infos built from its blocks) until a step
        # shows it does not run these envs (then through step, as before)
        self._lean = self.engine.native and bool(getattr(self.engine._kernel, "lean", False))
        self._columns: bool | None = None  # infos as columns from the blocks: None until checked once

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the sub-envs (``SyncVectorEnv``'s seeding: an int seeds env i with seed + i)."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} but got "
                             f"length={len(seeds)}.")
        mask = np.ones(n, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            options = dict(options)
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a True value")
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._autoreset_envs[mask] = False
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask).tolist():
            self._env_obs[i], info = self.engine.reset(i, seed=seeds[i], options=options)
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return deepcopy(self._observations), infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control step of every sub-env (or its autoreset), in one engine call."""
        n = self.num_envs
        actions = np.asarray(actions)
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._autoreset_envs.any():
            raise AssertionError(f"{self._autoreset_envs=}: reset the finished envs (reset_mask) first")
        resetting = self._autoreset_envs.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=np.bool_)
        if (~resetting & ~self.engine.active).any():
            raise RuntimeError("call reset() first")
        engine = self.engine
        lean = self._lean
        if lean:  # (the engine's lean step; each env's info from its block, see BatchEngine.lean_info)
            out = engine.step_lean(actions if actions.shape == (n, 2) else [actions[i] for i in range(n)])
            lean = engine.lean_ran  # (False: it fell back to step for these envs: use step from now on)
        else:
            out = engine.step([actions[i] for i in range(n)])
        rewards, terminated, truncated = out.rewards.tolist(), out.terminated.tolist(), out.truncated.tolist()
        if lean and isinstance(out, LeanStep) and mode != AutoresetMode.SAME_STEP and self._columns is not False:
            return self._step_columns(out, resetting, rewards, terminated, truncated)
        items: list[tuple[int, dict[str, Any]]] = []
        for i in range(n):
            if resetting[i]:
                info = self._reset_slot(i)
            else:
                obs = out.obs[i].copy() if isinstance(out, LeanStep) else out.obs[i]
                self._env_obs[i] = obs
                self._rewards[i] = rewards[i]
                self._terminations[i] = terminated[i]
                self._truncations[i] = truncated[i]
                ended = terminated[i] or truncated[i]
                if isinstance(out, LeanStep):
                    info = out.infos[i] if ended else engine.lean_info(i)
                else:
                    info = out.infos[i]
                if mode == AutoresetMode.SAME_STEP and ended:
                    items.append((i, {"final_obs": obs, "final_info": info}))
                    self._env_obs[i], info = engine.reset(i)
            items.append((i, info))
        self._lean = lean
        infos = batch_infos(n, items)
        if infos is None:  # (never for the rover envs' infos)
            infos = {}
            for i, info in items:
                infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return (deepcopy(self._observations), np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def _reset_slot(self, i: int) -> dict[str, Any]:
        """Env `i` autoreset by this step (NEXT_STEP): its first observation, zero reward, no end; its info."""
        self._env_obs[i], info = self.engine.reset(i)
        self._rewards[i] = 0.0
        self._terminations[i] = False
        self._truncations[i] = False
        return info

    def _step_columns(self, out: LeanStep, resetting: np.ndarray, rewards: list[float], terminated: list[bool],
                      truncated: list[bool]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The rest of a lean step (NEXT_STEP or DISABLED autoreset) with the running envs' infos
        as columns from the engine's blocks (``BatchEngine.lean_info_columns``) merged with the
        dicts of the envs that ended or were reset: what the per-env dicts give, without them."""
        n, engine = self.num_envs, self.engine
        col_index: list[int] = []
        items: list[tuple[int, dict[str, Any]]] = []
        for i in range(n):
            if resetting[i]:
                items.append((i, self._reset_slot(i)))
                continue
            self._env_obs[i] = out.obs[i].copy()
            self._rewards[i] = rewards[i]
            self._terminations[i] = terminated[i]
            self._truncations[i] = truncated[i]
            if terminated[i] or truncated[i]:
                items.append((i, out.infos[i]))
            else:
                col_index.append(i)
        columns = engine.lean_info_columns(col_index) if col_index else {}
        if col_index and self._columns is None:  # (once: the columns against a real info, key by key)
            real = engine.lean_info(col_index[0])
            self._columns = list(real) == list(columns) and _same_info(real, columns, 0)
            if not self._columns:
                items += [(i, engine.lean_info(i)) for i in col_index]
                col_index, columns = [], {}
        order = list(columns) if col_index else list(max((info for _, info in items), key=len))
        infos = merge_infos(n, order, col_index, columns, sorted(items, key=lambda item: item[0]))
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        self._lean = engine.lean_ran
        return (deepcopy(self._observations), np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def render(self) -> tuple[Any, ...]:
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


def make_vector_env(env_id: str, num_envs: int, **kwargs: Any) -> RoverVectorEnv:
    """``gymnasium.make_vec``'s shape for the rover ids (``vectorization_mode`` is the engine)."""
    if env_id not in gym.registry:
        raise gym.error.NameNotFound(env_id)
    return RoverVectorEnv(env_id, num_envs, **kwargs)
