"""``RoverRescue-v0``: outdoor search and rescue (scenario B, ``sim.worlds.rescue``).

Find survivors (short-range beacons, 5 m) on 100 m x 100 m of broken ground with no GPS; the
episode succeeds once 3 of the 4 are reached within the time limit (1200 s), and coming back
to the base with at least 3 pays the return bonus and ends the episode (the mission is over).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sim.envs.field import FieldEnv
from sim.fitness import RESCUE_SURVIVORS_FOR_SUCCESS
from sim.scenarios import SCENARIOS
from sim.worlds.rescue import generate_rescue
from sim.worlds.world import World


@lru_cache(maxsize=64)
def rescue_world(seed: int) -> World:
    """Maps are cached: evolution replays the same few seeds for every genome (read-only)."""
    return generate_rescue(seed)


class RoverRescueEnv(FieldEnv):
    """Reach at least 3 of 4 survivors, then (for the bonus) return to the base."""

    scenario = "rescue"
    default_max_time_s = SCENARIOS["rescue"].max_time_s
    fitness_constants = SCENARIOS["rescue"].fitness
    render_scale = 5

    @staticmethod
    def default_world(seed: int) -> World:
        return rescue_world(seed)

    def targets_for_return(self) -> int:
        return min(RESCUE_SURVIVORS_FOR_SUCCESS, len(self.world.targets))

    def is_success(self) -> bool:
        return int(np.count_nonzero(self.visited)) >= min(RESCUE_SURVIVORS_FOR_SUCCESS, len(self.world.targets))

    def _info(self, terms: dict[str, float]) -> dict:
        info = super()._info(terms)
        info["survivors_found"] = info["targets_visited"]
        return info
