"""Scenario A: a procedurally generated office floor on fire.

Layout: a 40 m x 30 m floor with one east-west hallway and four rooms on each side (8 rooms).
Every room opens onto the hallway; some neighbouring rooms share a side door, which is what
makes debris in the hallway or in a doorway survivable. Five rooms are targets (green zones),
one other room may burn, a corridor stretch may burn along one wall, debris blocks passages,
and a box patrols along the hallway. The rover starts at the exit at the west end.

Solvability is checked, not hoped for: a flood fill on a 0.25 m grid (walls and debris inflated
by the rover's clearance, fire blocked) must connect the start with every target zone. Fire is
checked first (a corridor fire that covers a needed door is dropped), then debris is added one
piece at a time; a piece that cuts a target off is moved elsewhere (three tries) or dropped. A
floor with no debris and no fire is always solvable: every room opens onto the hallway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.worlds.grid import ROVER_CLEARANCE_M, world_grid
from sim.worlds.world import MovingObstacle, Rect, Room, World

WIDTH_M = 40.0
HEIGHT_M = 30.0
ROOMS_PER_SIDE = 4
NUM_TARGETS = 5
ZONE_MARGIN_M = 1.0  # a target counts once the rover is this far inside the room
START_ZONE_LENGTH_M = 2.5
OBSTACLE_HALF_M = 0.3


def _wall_with_gaps(fixed: float, lo: float, hi: float, gaps: list[tuple[float, float]],
                    horizontal: bool) -> list[list[float]]:
    """Split the wall line [lo, hi] at ``fixed`` around door gaps."""
    segments = []
    cursor = lo
    for g0, g1 in sorted(gaps):
        if g0 > cursor:
            segments.append((cursor, g0))
        cursor = max(cursor, g1)
    if cursor < hi:
        segments.append((cursor, hi))
    if horizontal:
        return [[a, fixed, b, fixed] for a, b in segments]
    return [[fixed, a, fixed, b] for a, b in segments]


def _door(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float]:
    width = float(rng.uniform(1.4, 2.0))
    centre = float(rng.uniform(lo + 1.0 + width / 2, hi - 1.0 - width / 2))
    return (centre - width / 2, centre + width / 2)


@dataclass
class _Passages:
    """Where debris can go: side doors (y0, y1, wall x), hallway doors (x0, x1, wall y), the hallway."""

    side_doors: list[tuple[float, float, float]]
    hall_doors: list[tuple[float, float, float]]
    hallway: Rect

    def sample_debris(self, rng: np.random.Generator) -> Rect:
        kind = rng.random()
        if kind < 0.4 and self.side_doors:
            y0, y1, wx = self.side_doors[int(rng.integers(len(self.side_doors)))]
            return Rect(wx - 0.4, y0 - 0.1, wx + 0.4, y1 + 0.1)
        if kind < 0.75:
            x0, x1, wy = self.hall_doors[int(rng.integers(len(self.hall_doors)))]
            return Rect(x0 - 0.1, wy - 0.4, x1 + 0.1, wy + 0.4)
        dx = float(rng.uniform(6.0, WIDTH_M - 3.0))
        return Rect(dx, self.hallway.y0, dx + 0.8, self.hallway.y1)


def _sample(rng: np.random.Generator, seed: int) -> tuple[World, _Passages, bool, Rect | None]:
    hall_w = float(rng.uniform(2.6, 3.4))
    hall_c = float(rng.uniform(13.5, 16.5))
    hy0, hy1 = hall_c - hall_w / 2, hall_c + hall_w / 2
    hallway = Rect(0.0, hy0, WIDTH_M, hy1)

    walls: list[list[float]] = [
        [0.0, 0.0, WIDTH_M, 0.0], [WIDTH_M, 0.0, WIDTH_M, HEIGHT_M],
        [WIDTH_M, HEIGHT_M, 0.0, HEIGHT_M], [0.0, HEIGHT_M, 0.0, 0.0],
    ]
    rooms: list[Rect] = []
    hall_doors: list[tuple[float, float, float]] = []  # (x0, x1, wall y)
    side_doors: list[tuple[float, float, float]] = []  # (y0, y1, wall x)
    for ry0, ry1, wall_y in ((hy1, HEIGHT_M, hy1), (0.0, hy0, hy0)):
        base = np.array([10.0, 20.0, 30.0]) + rng.uniform(-2.0, 2.0, size=3)
        xs = [0.0, *base.tolist(), WIDTH_M]
        gaps = []
        for i in range(ROOMS_PER_SIDE):
            rooms.append(Rect(xs[i], ry0, xs[i + 1], ry1))
            g0, g1 = _door(rng, xs[i], xs[i + 1])
            gaps.append((g0, g1))
            hall_doors.append((g0, g1, wall_y))
        walls.extend(_wall_with_gaps(wall_y, 0.0, WIDTH_M, gaps, horizontal=True))
        for i in range(1, ROOMS_PER_SIDE):
            divider_gaps = []
            if rng.random() < 0.6:
                d0, d1 = _door(rng, ry0, ry1)
                divider_gaps.append((d0, d1))
                side_doors.append((d0, d1, xs[i]))
            walls.extend(_wall_with_gaps(xs[i], ry0, ry1, divider_gaps, horizontal=False))

    order = rng.permutation(len(rooms))
    target_ids = sorted(int(i) for i in order[:NUM_TARGETS])
    others = [int(i) for i in order[NUM_TARGETS:]]
    fire_room = others[0] if rng.random() < 0.75 else None

    hazards: list[Rect] = []
    room_records = []
    for i, rect in enumerate(rooms):
        on_fire = i == fire_room
        if on_fire:
            hazards.append(rect.shrunk(0.3))
        room_records.append(Room(f"room{i}", rect, rect.shrunk(ZONE_MARGIN_M), i in target_ids, on_fire))
    targets = [room_records[i].zone for i in target_ids]

    # the obstacle lane and any corridor fire hug the same hallway wall, leaving the other side free
    lane_top = bool(rng.random() < 0.5)
    corridor_fire = None
    if rng.random() < 0.5:
        length = float(rng.uniform(2.0, 3.5))
        fx = float(rng.uniform(8.0, WIDTH_M - 4.0 - length))
        depth = hall_w * float(rng.uniform(0.35, 0.45))
        if lane_top:
            corridor_fire = Rect(fx, hy1 - depth, fx + length, hy1)
        else:
            corridor_fire = Rect(fx, hy0, fx + length, hy0 + depth)
        hazards.append(corridor_fire)

    passages = _Passages(side_doors, hall_doors, hallway)
    debris = [passages.sample_debris(rng) for _ in range(int(rng.integers(1, 4)))]

    start = (1.5, hall_c, 0.0)
    start_zone = Rect(0.0, hy0, START_ZONE_LENGTH_M, hy1)
    world = World(
        seed=seed, width=WIDTH_M, height=HEIGHT_M, walls=np.array(walls, dtype=np.float64),
        debris=debris, rooms=room_records, targets=targets, hazards=hazards, start=start,
        start_zone=start_zone, obstacles=[], hallway=hallway,
    )
    return world, passages, lane_top, corridor_fire


def _patrol(world: World, rng: np.random.Generator, lane_top: bool) -> MovingObstacle:
    """A box patrolling the longest debris-free stretch of hallway east of the start area.

    Its turning points stay clear of debris and of the east end, so it never pins the rover
    against a dead end.
    """
    hall = world.hallway
    cuts = sorted((d.x0, d.x1) for d in world.debris if d.y0 <= hall.y0 + 1e-9 and d.y1 >= hall.y1 - 1e-9)
    lo = START_ZONE_LENGTH_M + 4.0
    stretches = []
    cursor = lo
    for c0, c1 in cuts:
        if c0 > cursor:
            stretches.append((cursor, c0))
        cursor = max(cursor, c1)
    stretches.append((cursor, WIDTH_M - 2.5))  # never trap the rover in the hallway's dead end
    a, b = max(stretches, key=lambda s: s[1] - s[0])
    a, b = a + 0.6, b - 0.6
    y = hall.y1 - 0.1 - OBSTACLE_HALF_M if lane_top else hall.y0 + 0.1 + OBSTACLE_HALF_M
    length = b - a
    speed = float(rng.uniform(0.3, 0.5))
    return MovingObstacle(OBSTACLE_HALF_M, OBSTACLE_HALF_M, (a, y), (b, y), speed,
                          phase_m=float(rng.uniform(0.0, 2.0 * length)))


def _solvable(world: World) -> bool:
    grid = world_grid(world, ROVER_CLEARANCE_M, block_fire=True)
    start = grid.nearest_free(*grid.cell(world.start[0], world.start[1]))
    reach = grid.flood(start)
    for zone in world.targets:
        rows, cols = grid.cells_in(zone)
        if not reach[rows, cols].any():
            return False
    rows, cols = grid.cells_in(world.start_zone)
    return bool(reach[rows, cols].any())


def _exploration_cells(world: World) -> np.ndarray:
    """5 m cells the rover can reach at all (fire allowed): the denominator of area explored."""
    grid = world_grid(world, ROVER_CLEARANCE_M, block_fire=False)
    reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
    rows, cols = world.grid_shape
    per = int(round(world.cell_size / grid.resolution))
    padded = np.zeros((rows * per, cols * per), dtype=bool)
    padded[: reach.shape[0], : reach.shape[1]] = reach
    return padded.reshape(rows, per, cols, per).any(axis=(1, 3))


def generate_indoor(seed: int) -> World:
    """The indoor floor for ``seed``: deterministic, and solvable without crossing fire."""
    rng = np.random.default_rng([seed, 0x1D00])
    world, passages, lane_top, corridor_fire = _sample(rng, seed)
    debris, world.debris = world.debris, []
    checks = 1
    # fire first: with no debris the hallway connects every door, unless the corridor fire
    # covers one
    if not _solvable(world) and corridor_fire is not None:
        world.hazards = [zone for zone in world.hazards if zone is not corridor_fire]
        checks += 1
    if not _solvable(world):
        world.hazards = []
        world.rooms = [Room(r.name, r.rect, r.zone, r.is_target, False) for r in world.rooms]
        checks += 1
        if not _solvable(world):
            raise RuntimeError(f"indoor world {seed} is not solvable even without debris and fire")
    # then debris, piece by piece: one that cuts a target off is moved (three tries) or dropped
    for piece in debris:
        for _ in range(4):
            world.debris.append(piece)
            checks += 1
            if _solvable(world):
                break
            world.debris.pop()
            piece = passages.sample_debris(rng)
    world.generation_attempts = checks
    world.obstacles = [_patrol(world, rng, lane_top)]
    world.reachable_cells = _exploration_cells(world)
    return world
