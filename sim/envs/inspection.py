"""``RoverInspection-v0``: industrial inspection (scenario C, ``sim.worlds.inspection``).

Visit 5 checkpoints in any order on a 200 m plant, then return to the start, within 1500 s;
success is all five plus the return. Gates open and close on their schedule, a forklift and a
patrol robot drive their routes.
"""

from __future__ import annotations

from functools import lru_cache

from sim.envs.field import FieldEnv
from sim.scenarios import SCENARIOS
from sim.worlds.inspection import generate_inspection
from sim.worlds.world import World


@lru_cache(maxsize=64)
def inspection_world(seed: int) -> World:
    """Plants are cached: evolution replays the same few seeds for every genome (read-only)."""
    return generate_inspection(seed)


class RoverInspectionEnv(FieldEnv):
    """All five checkpoints in any order, then back to the start."""

    scenario = "inspection"
    default_max_time_s = SCENARIOS["inspection"].max_time_s
    fitness_constants = SCENARIOS["inspection"].fitness
    render_scale = 3

    @staticmethod
    def default_world(seed: int) -> World:
        return inspection_world(seed)

    def _info(self, terms: dict[str, float]) -> dict:
        info = super()._info(terms)
        info["checkpoints_visited"] = info["targets_visited"]
        return info
