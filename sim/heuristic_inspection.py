"""Scenario C baseline: greedy nearest checkpoint, then home (the research's inspection heuristic).

The indoor planner already is "nearest unvisited target by path length, then the start": its
multi-source distance field descends to whichever target is closest along the ground. What the
plant needs on top: a coarser planning grid (200 m x 200 m at 0.5 m), fields that stop growing
once the rover's cell is settled, and privileged knowledge of the gates, planned around as if
always shut (the generator guarantees every checkpoint is reachable that way), so the baseline
never waits at a barrier. It still yields to the forklift and the patrol robot like indoors.
"""

from __future__ import annotations

import gymnasium as gym

from sim.heuristic import GreedyRoomHeuristic
from sim.worlds.features import ScheduledGate
from sim.worlds.world import Rect

PLAN_RESOLUTION_M = 0.5


class GreedyCheckpointHeuristic(GreedyRoomHeuristic):
    """``policy(obs) -> action`` for ``RoverInspection-v0``, planning on the env's plant."""

    def __init__(self, env: gym.Env, speed: float = 0.8) -> None:
        super().__init__(env, speed=speed, resolution=PLAN_RESOLUTION_M, bounded_fields=True)

    def _blocked_rects(self) -> list[Rect]:
        return [ob.closed_rect for ob in self.world.obstacles if isinstance(ob, ScheduledGate)]
