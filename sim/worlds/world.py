"""Plain geometry of a world, shared by pymunk, the fast LIDAR, sensors, fitness and plots.

A world is data, not physics: wall segments, rectangles for zones and debris, and moving
obstacles whose position is a closed-form function of time. Keeping it plain lets the fast
LIDAR, the planner and the renderer read the same description pymunk is built from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1] in metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def distance(self, x: float, y: float) -> float:
        """Euclidean distance from a point to the rectangle (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return float(np.hypot(dx, dy))

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def shrunk(self, margin: float) -> Rect:
        return Rect(self.x0 + margin, self.y0 + margin, self.x1 - margin, self.y1 - margin)

    def edges(self) -> np.ndarray:
        """The four edges as segment rows (ax, ay, bx, by), counter-clockwise."""
        x0, y0, x1, y1 = self.x0, self.y0, self.x1, self.y1
        return np.array(
            [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]], dtype=np.float64
        )


@dataclass(frozen=True)
class MovingObstacle:
    """A box patrolling back and forth between ``a`` and ``b`` at constant speed.

    The position is a triangle wave of the obstacle's schedule clock, so any process (physics,
    planner, plot) can ask where it is at clock value t without simulating it. The physics
    stops the clock while the rover stands in the box's way (see ``sim.physics``).
    """

    half_w: float
    half_h: float
    a: tuple[float, float]
    b: tuple[float, float]
    speed: float
    phase_m: float = 0.0
    length: float = field(init=False, repr=False, compare=False)
    unit: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        length = float(np.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1]))
        # derived once: position() runs every physics substep
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "unit", ((self.b[0] - self.a[0]) / length, (self.b[1] - self.a[1]) / length))

    def state(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) at time t."""
        length = self.length
        s = (self.phase_m + self.speed * t) % (2.0 * length)
        ux, uy = self.unit
        if s < length:
            return (self.a[0] + ux * s, self.a[1] + uy * s, self.speed * ux, self.speed * uy)
        along = 2.0 * length - s
        return (self.a[0] + ux * along, self.a[1] + uy * along, -self.speed * ux, -self.speed * uy)

    def position(self, t: float) -> tuple[float, float]:
        x, y, _, _ = self.state(t)
        return (x, y)

    def velocity(self, t: float) -> tuple[float, float]:
        _, _, vx, vy = self.state(t)
        return (vx, vy)


@dataclass(frozen=True)
class Room:
    """A room of the floor plan; ``zone`` is where a visit counts (its interior, away from the door)."""

    name: str
    rect: Rect
    zone: Rect
    is_target: bool = False
    on_fire: bool = False


@dataclass
class World:
    """Everything a scenario needs to know about one generated map."""

    seed: int
    width: float
    height: float
    walls: np.ndarray  # (N, 4) static wall segments (ax, ay, bx, by)
    debris: list[Rect]
    rooms: list[Room]
    targets: list[Rect]  # green zones, in target index order
    hazards: list[Rect]  # zones on fire
    start: tuple[float, float, float]  # x, y, heading
    start_zone: Rect
    obstacles: list[MovingObstacle]
    hallway: Rect
    cell_size: float = 5.0
    reachable_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    generation_attempts: int = 1
    # outdoor / industrial extras (``sim.worlds.features``); the indoor floor leaves them empty
    scenario: str = "indoor"
    terrain: Any = None  # Terrain | None: slopes for traction and the tilt inputs
    plumes: list[Any] = field(default_factory=list)  # Plume: hazards drifting with the wind
    surfaces: list[Any] = field(default_factory=list)  # Surface: traction patches, last one wins
    base_traction: float = 1.0  # traction where no surface lies

    def static_segments(self) -> np.ndarray:
        """Walls plus debris outlines: everything that never moves, as (N, 4) segments."""
        parts = [self.walls] + [rect.edges() for rect in self.debris]
        return np.ascontiguousarray(np.concatenate(parts, axis=0), dtype=np.float64)

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Exploration grid (rows = y cells, cols = x cells) of ``cell_size`` squares."""
        return (int(np.ceil(self.height / self.cell_size)), int(np.ceil(self.width / self.cell_size)))

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        rows, cols = self.grid_shape
        row = min(max(int(y // self.cell_size), 0), rows - 1)
        col = min(max(int(x // self.cell_size), 0), cols - 1)
        return (row, col)
