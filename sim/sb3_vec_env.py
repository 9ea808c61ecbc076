"""``RoverSB3VecEnv``: stable-baselines3's ``VecEnv`` on the batched engine (the ``[rl]`` extra).

Why a separate, thin adapter: SB3 has its own vector API (``step_async``/``step_wait``, reset on
the same step with ``terminal_observation`` in the info, float32 reward buffer) and does not take
Gymnasium vector envs. This class returns what ``DummyVecEnv([lambda: gymnasium.make(env_id,
**kwargs)] * n)`` returns, bit for bit (tests/sim/test_sim_batch.py), with every step of every
sub-env in one ``BatchEngine.step``. Importing it needs stable-baselines3.
"""

from __future__ import annotations

from collections.abc import Sequence
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sim.batch import BatchEngine


class RoverSB3VecEnv(VecEnv):
    """``num_envs`` copies of ``env_id`` (built with ``kwargs``) for SB3 algorithms."""

    def __init__(self, env_id: str, num_envs: int, native: bool | None = None, **kwargs: Any) -> None:
        self.engine = BatchEngine.make(env_id, num_envs, native=native, **kwargs)
        self.envs = self.engine.envs
        first = self.envs[0]
        super().__init__(num_envs, first.observation_space, first.action_space)
        self.buf_obs = np.zeros((num_envs, *first.observation_space.shape), dtype=first.observation_space.dtype)
        self.buf_dones = np.zeros((num_envs,), dtype=bool)
        self.buf_rews = np.zeros((num_envs,), dtype=np.float32)  # (as DummyVecEnv)
        self.buf_infos: list[dict[str, Any]] = [{} for _ in range(num_envs)]
        self.metadata = first.metadata
        self.actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        for i in range(self.num_envs):
            maybe_options = {"options": self._options[i]} if self._options[i] else {}
            self.buf_obs[i], self.reset_infos[i] = self.engine.reset(i, seed=self._seeds[i], **maybe_options)
        self._reset_seeds()
        self._reset_options()
        return deepcopy(self.buf_obs)

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        out = self.engine.step([self.actions[i] for i in range(self.num_envs)])
        for i in range(self.num_envs):
            obs, terminated, truncated = out.obs[i], bool(out.terminated[i]), bool(out.truncated[i])
            self.buf_rews[i] = out.rewards[i]
            info = out.infos[i]
            self.buf_dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.engine.reset(i)
            self.buf_infos[i] = info
            self.buf_obs[i] = obs
        return deepcopy(self.buf_obs), np.copy(self.buf_rews), np.copy(self.buf_dones), deepcopy(self.buf_infos)

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [env.render() for env in self.envs]

    def _targets(self, indices: VecEnvIndices) -> list[gym.Env]:
        return [self.envs[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._targets(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._targets(indices)]  # the engine holds unwrapped envs
