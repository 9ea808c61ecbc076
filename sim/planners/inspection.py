"""The inspection planner: greedy nearest checkpoint, then home (the research's rule), privileged.

The indoor planner already is "nearest unvisited target by path length, then the start": its
multi-source distance field descends to whichever target is closest along the ground. What the
plant needs on top: a coarser planning grid (200 m x 200 m at 0.5 m), fields that stop growing
once the rover's cell is settled, and privileged knowledge of the gates, planned around as if
always shut (the generator guarantees every checkpoint is reachable that way), so the baseline
never waits at a barrier. Cells cost 1 / traction (the roads are faster). It still yields to the forklift and the patrol robot like indoors.
"""

from __future__ import annotations

import numpy as np

from sim.planners.field import FieldPlanner
from sim.worlds.features import ScheduledGate
from sim.worlds.world import Rect, World


class GreedyCheckpointHeuristic(FieldPlanner):
    """``policy(obs) -> action`` for ``RoverInspection-v0``, planning on the env's plant."""

    def _plan_world(self, world: World) -> None:
        """Plan in time, not metres: a cell costs 1 / traction, so the concrete roads win."""
        super()._plan_world(world)
        slowness = np.full(self.cost.shape, 1.0 / world.base_traction)
        for surface in world.surfaces:
            slowness[self.grid.cells_in(surface.rect)] = 1.0 / surface.traction
        self.cost = self.cost * slowness

    def _blocked_rects(self) -> list[Rect]:
        return [ob.closed_rect for ob in self.world.obstacles if isinstance(ob, ScheduledGate)]
