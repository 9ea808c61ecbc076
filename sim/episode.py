"""Run one episode of a policy and keep everything needed to audit or replay it.

Observations and actions are recorded step by step so a firmware build can later be fed the
exact same inputs open-loop and compared bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np


@dataclass
class EpisodeResult:
    """Outcome of one episode; ``observations[i]`` produced ``actions[i]``."""

    fitness: float
    terms: dict[str, float]
    success: bool
    collisions: int
    time_s: float
    area_explored: float
    steps: int
    trajectory: np.ndarray  # (steps + 1, 3): x, y, theta, starting pose first
    observations: np.ndarray  # (steps, width)
    actions: np.ndarray  # (steps, 2), as returned by the policy (before the env clips)
    targets_visited: int = 0
    num_targets: int = 0
    seed: int | None = None
    info: dict[str, Any] = field(default_factory=dict)  # the last step's info


def run_episode(env: gym.Env, policy: Callable[[np.ndarray], Any], seed: int | None,
                max_steps: int | None = None) -> EpisodeResult:
    """Reset with ``seed``, call ``policy.reset()`` if it has one, step until the episode ends."""
    obs, info = env.reset(seed=seed)
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    observations: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    poses = [info["pose"]]
    steps = 0
    while True:
        action = np.asarray(policy(obs), dtype=np.float64).reshape(2)
        observations.append(np.asarray(obs, dtype=np.float64))
        actions.append(action)
        obs, _reward, terminated, truncated, info = env.step(action)
        steps += 1
        poses.append(info["pose"])
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            break
    width = env.observation_space.shape[0]
    return EpisodeResult(
        fitness=float(info["fitness"]),
        terms=dict(info["fitness_terms"]),
        success=bool(info["success"]),
        collisions=int(info["collisions"]),
        time_s=float(info["sim_time"]),
        area_explored=float(info["area_explored"]),
        steps=steps,
        trajectory=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        observations=np.asarray(observations, dtype=np.float64).reshape(-1, width),
        actions=np.asarray(actions, dtype=np.float64).reshape(-1, 2),
        targets_visited=int(info["targets_visited"]),
        num_targets=int(info["num_targets"]),
        seed=seed,
        info=info,
    )
