"""Scenario C: industrial inspection of a 200 m x 200 m plant.

Layout: a grid of concrete roads (three each way, 6 m wide, full traction) over gravel (slower),
sixteen blocks between them holding buildings, tank farms (octagonal tanks), pipe racks with
crossing gaps, or barrel yards. Two fences split the plant into quarters; every fence opening
is where a road crosses it, and two or three of those openings have sliding gates that close and
open on a fixed schedule. A forklift shuttles along one road and a patrol robot along another.
Five checkpoints stand next to equipment, far apart; the rover starts at the south end of the
middle road and must visit all five in any order, then come back.

Solvable by construction: checkpoints are drawn from cells a flood fill from the start reaches
with *every gate closed* (0.25 m grid, obstacles inflated by the rover's clearance), so gates
only ever force a detour or a wait; a gate that would cut the plant apart is left out.
"""

from __future__ import annotations

import math

import numpy as np

from sim.worlds.features import ScheduledGate, Surface, Terrain
from sim.worlds.grid import ROVER_CLEARANCE_M, OccupancyGrid, world_grid
from sim.worlds.world import MovingObstacle, Rect, World

SIZE_M = 200.0
ROAD_HALF_M = 3.0
BLOCK_MARGIN_M = 3.0  # open gravel between a road (or the border) and a block's equipment
CONCRETE_TRACTION = 1.0
GRAVEL_TRACTION = 0.7
NUM_CHECKPOINTS = 5
CHECKPOINT_HALF_M = 1.25
CHECKPOINT_SPREAD_M = (60.0, 50.0, 40.0, 30.0, 20.0, 10.0)
CHECKPOINT_MIN_FROM_START_M = 25.0
EQUIPMENT_REACH_M = 3.5  # a checkpoint is within this of some equipment: something to inspect
PLACE_CLEARANCE_M = ROVER_CLEARANCE_M + 0.5
GATE_HALF_THICK_M = 0.3
GATE_SPEED = 0.6
FENCE_OFFSET_M = 1.0  # fences run this far beyond the edge of a road
CELL_M = 5.0
START_HALF_M = 2.0


def _octagon(cx: float, cy: float, r: float) -> list[list[float]]:
    pts = [(cx + r * math.cos(math.pi / 8 + k * math.pi / 4), cy + r * math.sin(math.pi / 8 + k * math.pi / 4))
           for k in range(8)]
    return [[*pts[k], *pts[(k + 1) % 8]] for k in range(8)]


def _fence(fixed: float, horizontal: bool, openings: list[float]) -> list[list[float]]:
    """A fence line across the whole plant with a road-wide opening at each of ``openings``."""
    segs = []
    cursor = 0.0
    for c in sorted(openings):
        if c - ROAD_HALF_M > cursor:
            segs.append((cursor, c - ROAD_HALF_M))
        cursor = c + ROAD_HALF_M
    segs.append((cursor, SIZE_M))
    if horizontal:
        return [[a, fixed, b, fixed] for a, b in segs]
    return [[fixed, a, fixed, b] for a, b in segs]


def _fill_block(rng: np.random.Generator, block: Rect, walls: list[list[float]], debris: list[Rect]) -> str:
    """Put one kind of equipment in a block; returns the kind."""
    kind = str(rng.choice(["building", "tanks", "pipes", "barrels", "yard"], p=[0.25, 0.25, 0.2, 0.2, 0.1]))
    w, h = block.x1 - block.x0, block.y1 - block.y0
    if w < 8.0 or h < 8.0:
        return "yard"
    if kind == "building":
        bw, bh = w * float(rng.uniform(0.45, 0.8)), h * float(rng.uniform(0.45, 0.8))
        x0 = block.x0 + float(rng.uniform(0.0, w - bw))
        y0 = block.y0 + float(rng.uniform(0.0, h - bh))
        debris.append(Rect(x0, y0, x0 + bw, y0 + bh))
    elif kind == "tanks":
        placed: list[tuple[float, float, float]] = []
        for _ in range(30):
            if len(placed) >= 4:
                break
            r = float(rng.uniform(3.0, 6.0))
            if w < 2 * r + 1 or h < 2 * r + 1:
                continue
            cx = float(rng.uniform(block.x0 + r, block.x1 - r))
            cy = float(rng.uniform(block.y0 + r, block.y1 - r))
            if all(math.hypot(cx - px, cy - py) > r + pr + 4.0 for px, py, pr in placed):
                placed.append((cx, cy, r))
                walls.extend(_octagon(cx, cy, r))
    elif kind == "pipes":
        horizontal = bool(rng.random() < 0.5)
        span = h if horizontal else w
        count = int(rng.integers(2, 5))
        for k in range(count):
            off = span * (k + 1) / (count + 1)
            length = w if horizontal else h
            gaps = sorted(float(g) for g in rng.uniform(4.0, length - 8.0, size=int(rng.integers(1, 3))))
            cursor = 0.0
            for g in [*gaps, length]:
                if g - cursor > 1.0:
                    if horizontal:
                        debris.append(Rect(block.x0 + cursor, block.y0 + off - 0.4, block.x0 + g, block.y0 + off + 0.4))
                    else:
                        debris.append(Rect(block.x0 + off - 0.4, block.y0 + cursor, block.x0 + off + 0.4, block.y0 + g))
                cursor = g + 4.0
    elif kind == "barrels":
        placed_b: list[tuple[float, float]] = []
        for _ in range(int(rng.integers(10, 26))):
            bx = float(rng.uniform(block.x0 + 0.5, block.x1 - 0.5))
            by = float(rng.uniform(block.y0 + 0.5, block.y1 - 0.5))
            if all(math.hypot(bx - px, by - py) > 2.0 for px, py in placed_b):
                placed_b.append((bx, by))
                debris.append(Rect(bx - 0.3, by - 0.3, bx + 0.3, by + 0.3))
    return kind


def _flood(world: World, gates: list[ScheduledGate]) -> tuple[OccupancyGrid, np.ndarray]:
    """Reachable free cells from the start with every gate closed."""
    grid = world_grid(world, ROVER_CLEARANCE_M)
    c = ROVER_CLEARANCE_M
    for gate in gates:
        r = gate.closed_rect
        grid.block_rect(r.x0 - c, r.y0 - c, r.x1 + c, r.y1 + c)
    reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
    return grid, reach


def _quarters_connected(world: World, gates: list[ScheduledGate], xs: list[float], ys: list[float]) -> bool:
    """With these gates closed, can the rover still reach all four quarters of the plant?"""
    grid, reach = _flood(world, gates)
    # the outer road crossings, one per quarter: roads never hold equipment
    return all(reach[grid.cell(x, y)] for x in (xs[0], xs[2]) for y in (ys[0], ys[2]))


def generate_inspection(seed: int) -> World:
    """The plant for ``seed``: deterministic, every checkpoint reachable with all gates shut."""
    rng = np.random.default_rng([seed, 0x1A5C])
    xs = [float(v) for v in np.array([40.0, 100.0, 160.0]) + rng.uniform(-8.0, 8.0, size=3)]
    ys = [float(v) for v in np.array([40.0, 100.0, 160.0]) + rng.uniform(-8.0, 8.0, size=3)]
    surfaces = [Surface(Rect(x - ROAD_HALF_M, 0.0, x + ROAD_HALF_M, SIZE_M), CONCRETE_TRACTION, "concrete")
                for x in xs]
    surfaces += [Surface(Rect(0.0, y - ROAD_HALF_M, SIZE_M, y + ROAD_HALF_M), CONCRETE_TRACTION, "concrete")
                 for y in ys]
    walls: list[list[float]] = [[0.0, 0.0, SIZE_M, 0.0], [SIZE_M, 0.0, SIZE_M, SIZE_M],
                                [SIZE_M, SIZE_M, 0.0, SIZE_M], [0.0, SIZE_M, 0.0, 0.0]]
    # fences just north of the middle east-west road and just east of the middle north-south one
    fy = ys[1] + ROAD_HALF_M + FENCE_OFFSET_M
    fx = xs[1] + ROAD_HALF_M + FENCE_OFFSET_M
    walls += _fence(fy, True, xs) + _fence(fx, False, ys)
    debris: list[Rect] = []
    edges_x = [0.0, *[v for x in xs for v in (x - ROAD_HALF_M, x + ROAD_HALF_M)], SIZE_M]
    edges_y = [0.0, *[v for y in ys for v in (y - ROAD_HALF_M, y + ROAD_HALF_M)], SIZE_M]
    kinds = []
    for i in range(4):
        for j in range(4):
            x0, x1 = edges_x[2 * i] + BLOCK_MARGIN_M, edges_x[2 * i + 1] - BLOCK_MARGIN_M
            y0, y1 = edges_y[2 * j] + BLOCK_MARGIN_M, edges_y[2 * j + 1] - BLOCK_MARGIN_M
            # keep the fences' gravel strip free: blocks along a fence lose that side's margin
            if j == 2:
                y0 = max(y0, fy + BLOCK_MARGIN_M)
            if i == 2:
                x0 = max(x0, fx + BLOCK_MARGIN_M)
            kinds.append(_fill_block(rng, Rect(x0, y0, x1, y1), walls, debris))
    n_hills = int(rng.integers(3, 7))
    terrain = Terrain(rng.uniform(0.0, SIZE_M, n_hills), rng.uniform(0.0, SIZE_M, n_hills),
                      rng.uniform(0.4, 1.5, n_hills), rng.uniform(8.0, 15.0, n_hills))
    start = (xs[1], 4.0, math.pi / 2)
    world = World(
        seed=seed, width=SIZE_M, height=SIZE_M, walls=np.array(walls, dtype=np.float64), debris=debris,
        rooms=[], targets=[], hazards=[], start=start,
        start_zone=Rect(start[0] - START_HALF_M, start[1] - START_HALF_M, start[0] + START_HALF_M,
                        start[1] + START_HALF_M),
        obstacles=[], hallway=Rect(0.0, 0.0, SIZE_M, SIZE_M), cell_size=CELL_M, scenario="inspection",
        terrain=terrain, surfaces=surfaces, base_traction=GRAVEL_TRACTION,
    )
    # gates: two or three of the six fence openings, fewer if the plant would be cut apart
    openings = [("y", x, fy, -1.0 if x < fx else 1.0) for x in xs] + [("x", y, fx, -1.0 if y < fy else 1.0) for y in ys]
    chosen = rng.permutation(len(openings))[: int(rng.integers(2, 4))]
    gates: list[ScheduledGate] = []
    checks = 0
    for k in sorted(int(v) for v in chosen):
        axis, c, f, sign = openings[k]
        slide = 2 * ROAD_HALF_M + 0.4
        half_long = ROAD_HALF_M + 0.1
        if axis == "y":  # the fence runs east-west at y = f; the gate slides along it
            gate = ScheduledGate(half_long, GATE_HALF_THICK_M, (c, f), (c + sign * slide, f), GATE_SPEED,
                                 closed_s=float(rng.uniform(20.0, 60.0)), open_s=float(rng.uniform(20.0, 60.0)),
                                 phase_s=float(rng.uniform(0.0, 200.0)))
        else:
            gate = ScheduledGate(GATE_HALF_THICK_M, half_long, (f, c), (f, c + sign * slide), GATE_SPEED,
                                 closed_s=float(rng.uniform(20.0, 60.0)), open_s=float(rng.uniform(20.0, 60.0)),
                                 phase_s=float(rng.uniform(0.0, 200.0)))
        checks += 1
        if _quarters_connected(world, [*gates, gate], xs, ys):
            gates.append(gate)
    grid, reach = _flood(world, gates)
    world.obstacles = [*gates, *_vehicles(rng, xs, ys, fx, fy)]
    world.targets = _checkpoints(rng, world, grid, reach)
    world.reachable_cells = _exploration_cells(world)
    world.generation_attempts = checks + 1
    return world


def _vehicles(rng: np.random.Generator, xs: list[float], ys: list[float], fx: float, fy: float
              ) -> list[MovingObstacle]:
    """A forklift on an outer east-west road, a patrol robot on an outer north-south one.

    Both keep to one lane (the other is free for the rover) and stay clear of the fence
    openings, where a gate could close on them, and of the start.
    """
    out = []
    y = ys[int(rng.choice([0, 2]))]
    lane = float(rng.choice([-1.0, 1.0])) * 1.6
    lo, hi = (8.0, fx - 8.0) if rng.random() < 0.5 else (fx + 8.0, SIZE_M - 8.0)
    a = float(rng.uniform(lo, lo + 0.3 * (hi - lo)))
    b = float(rng.uniform(hi - 0.3 * (hi - lo), hi))
    out.append(MovingObstacle(0.6, 0.4, (a, y + lane), (b, y + lane), float(rng.uniform(0.7, 1.0)),
                              phase_m=float(rng.uniform(0.0, 2.0 * (b - a)))))
    x = xs[int(rng.choice([0, 2]))]
    lane = float(rng.choice([-1.0, 1.0])) * 1.6
    lo, hi = (10.0, fy - 8.0) if rng.random() < 0.5 else (fy + 8.0, SIZE_M - 8.0)
    a = float(rng.uniform(lo, lo + 0.3 * (hi - lo)))
    b = float(rng.uniform(hi - 0.3 * (hi - lo), hi))
    out.append(MovingObstacle(0.3, 0.3, (x + lane, a), (x + lane, b), float(rng.uniform(0.4, 0.6)),
                              phase_m=float(rng.uniform(0.0, 2.0 * (b - a)))))
    return out


def _checkpoints(rng: np.random.Generator, world: World, grid: OccupancyGrid, reach: np.ndarray) -> list[Rect]:
    place = world_grid(world, PLACE_CLEARANCE_M).free
    near = ~world_grid(world, EQUIPMENT_REACH_M).free  # within reach of something to inspect
    ok = reach & place & near
    step = 4  # 1 m candidate lattice
    rows, cols = np.nonzero(ok[::step, ::step])
    xs = (cols * step + 0.5) * grid.resolution
    ys = (rows * step + 0.5) * grid.resolution
    keep = (xs > 6.0) & (xs < SIZE_M - 6.0) & (ys > 6.0) & (ys < SIZE_M - 6.0)
    keep &= np.hypot(xs - world.start[0], ys - world.start[1]) >= CHECKPOINT_MIN_FROM_START_M
    # not on the roads (vehicles) or at the fence openings (gates)
    for surface in world.surfaces:
        r = surface.rect
        keep &= ~((xs >= r.x0 - 1.5) & (xs <= r.x1 + 1.5) & (ys >= r.y0 - 1.5) & (ys <= r.y1 + 1.5))
    xs, ys = xs[keep], ys[keep]
    if xs.size < NUM_CHECKPOINTS:
        raise RuntimeError(f"inspection world {world.seed}: no room for checkpoints")
    order = rng.permutation(xs.size)
    xs, ys = xs[order].tolist(), ys[order].tolist()
    h = CHECKPOINT_HALF_M
    for spread in CHECKPOINT_SPREAD_M:
        chosen: list[tuple[float, float]] = []
        for x, y in zip(xs, ys, strict=True):
            if all(math.hypot(x - px, y - py) >= spread for px, py in chosen):
                chosen.append((x, y))
                if len(chosen) == NUM_CHECKPOINTS:
                    return [Rect(cx - h, cy - h, cx + h, cy + h) for cx, cy in chosen]
    raise RuntimeError(f"inspection world {world.seed}: checkpoints cannot be spread out")


def _exploration_cells(world: World) -> np.ndarray:
    """5 m cells the rover can reach at all (gates open): the denominator of area explored."""
    grid = world_grid(world, ROVER_CLEARANCE_M)
    reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
    rows, cols = world.grid_shape
    per = int(round(world.cell_size / grid.resolution))
    padded = np.zeros((rows * per, cols * per), dtype=bool)
    padded[: reach.shape[0], : reach.shape[1]] = reach
    return padded.reshape(rows, per, cols, per).any(axis=(1, 3))
