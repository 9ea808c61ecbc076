"""The field planner: the indoor planner retuned for open ground, shared by rescue and inspection.

Both outdoor planners plan on the same kind of map (100-200 m of open ground with rubble, ruins,
equipment), so the tuning that open ground needs lives here once rather than in each of them.
"""

from __future__ import annotations

import math

import gymnasium as gym

from sim.planners.indoor import GreedyRoomHeuristic

FIELD_PLAN_RESOLUTION_M = 0.5


class FieldPlanner(GreedyRoomHeuristic):
    """The indoor planner tuned for open ground: the base of the rescue and inspection planners.

    Rubble beside a path must not slow a sweep to a crawl (narrow front cone), piles are kept well
    clear of, the planning grid is coarser on the much larger field maps, and a stall backs away.
    """

    front_cone_rad = math.radians(30.0)
    unstick_speed = 0.5
    plan_clearances = (0.7, 0.55, 0.42, 0.36)
    unstick_away = True
    stagnation_warning_s = 2.0

    def __init__(self, env: gym.Env, speed: float = 1.0) -> None:
        super().__init__(env, speed=speed, resolution=FIELD_PLAN_RESOLUTION_M, bounded_fields=True)
