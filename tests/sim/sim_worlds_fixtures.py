"""Hand-made worlds for sim tests: simple enough that every expected number can be computed by hand.

A uniquely named module, not conftest.py: every test directory has a conftest, so
`from conftest import ...` picks up whichever directory pytest collected first.
"""

from __future__ import annotations

import numpy as np

from sim.worlds.world import MovingObstacle, Rect, Room, World


def box_world(width: float = 30.0, height: float = 10.0, *, targets: list[Rect] | None = None,
              hazards: list[Rect] | None = None, start: tuple[float, float, float] = (2.05, 5.0, 0.0),
              start_zone: Rect | None = None, obstacles: list[MovingObstacle] | None = None,
              debris: list[Rect] | None = None, seed: int = 0) -> World:
    """An empty rectangular room, optionally with zones, debris and moving boxes."""
    walls = np.array([[0, 0, width, 0], [width, 0, width, height],
                      [width, height, 0, height], [0, height, 0, 0]], dtype=np.float64)
    targets = targets if targets is not None else [Rect(width - 4.0, 1.0, width - 1.0, height - 1.0)]
    world = World(
        seed=seed, width=width, height=height, walls=walls, debris=list(debris or []),
        rooms=[Room(f"t{i}", zone, zone, True) for i, zone in enumerate(targets)],
        targets=targets, hazards=list(hazards or []), start=start,
        start_zone=start_zone or Rect(0.0, 0.0, 3.0, height), obstacles=list(obstacles or []),
        hallway=Rect(0.0, 0.0, width, height),
    )
    rows, cols = world.grid_shape
    world.reachable_cells = np.ones((rows, cols), dtype=bool)
    return world
