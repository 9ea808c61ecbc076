"""The training environment RL sees: the scenario's own env and reward, on training-side seeds only.

Every episode gets the next seed of a stream fixed by the run seed, drawn below
`toolkit.evaluators.HELDOUT_SEED_BASE`, so `toolkit eval` (held-out seeds) never scores a map that
PPO or SAC trained on, exactly as for evolution. The reward is the env's per-step reward, which sums
to the episode's shaped fitness (what evolution maximised), multiplied by a constant `reward_scale`
(default 0.01: a target room is +10 instead of +1000, a step costs -0.001) so value targets stay of
order 1; the ranking of policies is unchanged by a constant factor. The wrapper records one row per
finished episode (seed, fitness, success, ...) for the CSV logs.

This module does not import torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from toolkit.evaluators import SEED_SPACE, EnvSpec

_RL_TAG = 0xF17E  # domain separator: RL episode seeds differ from evolution's generation seeds
DEFAULT_REWARD_SCALE = 0.01


def episode_seed(run_seed: int, episode: int) -> int:
    """Seed of training episode `episode` of an RL run (training side: below the held-out range)."""
    state = np.random.SeedSequence([_RL_TAG, int(run_seed), int(episode)]).generate_state(1, np.uint64)
    return int(state[0] % SEED_SPACE)


@dataclass
class EpisodeLog:
    """Finished training episodes, in order (the wrapper appends, the logging callback drains)."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    written: int = 0


class TrainingEnv(gym.Wrapper):
    """The scenario env with the seed stream, the scaled reward and per-episode records."""

    def __init__(self, spec: EnvSpec, run_seed: int, reward_scale: float = DEFAULT_REWARD_SCALE,
                 log: EpisodeLog | None = None) -> None:
        super().__init__(spec.make())
        self.run_seed = int(run_seed)
        self.reward_scale = float(reward_scale)
        self.log = log if log is not None else EpisodeLog()
        self.episodes = 0
        self._seed: int | None = None
        self._return = 0.0
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        # The stream decides the map; a seed passed by the RL library (first reset) is ignored.
        self._seed = episode_seed(self.run_seed, self.episodes)
        self.episodes += 1
        self._return = 0.0
        self._steps = 0
        return self.env.reset(seed=self._seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._steps += 1
        if terminated or truncated:
            self.log.rows.append({
                "episode": self.episodes - 1, "seed": self._seed, "steps": self._steps,
                "fitness": float(info.get("fitness", self._return)), "success": bool(info.get("success", False)),
                "collisions": int(info.get("collisions", 0)), "targets_visited": int(info.get("targets_visited", 0)),
                "area_explored": float(info.get("area_explored", 0.0)),
                "ended": "terminated" if terminated else "truncated",
            })
        return obs, float(reward) * self.reward_scale, terminated, truncated, info
