"""Scenario B: outdoor search and rescue on 100 m x 100 m of broken ground.

What is on the ground: rolling hills and craters (a smooth height field: slopes slow the rover
and show on the tilt inputs, but never stop it), 30-45 rubble piles (clusters of solid blocks),
3-5 partly collapsed ruins (four walls with collapsed gaps and rubble inside), and two plumes of
smoke or gas drifting across the map with the wind. The rover starts at a base somewhere in the
middle half of the map; four survivors are far apart (greedy max-spread, 40 m apart when the
ground allows it) and at least 25 m from the base.

Solvable by construction: survivors are drawn only from cells a flood fill from the base reaches
(0.25 m grid, obstacles inflated by the rover's clearance plus a margin), and no survivor or the
base lies in a plume's band, so every survivor can be reached, with at worst a wait for a plume
to drift past.
"""

from __future__ import annotations

import math

import numpy as np

from sim.sensors import HEAT_FALLOFF_M
from sim.worlds.features import Plume, Terrain
from sim.worlds.grid import ROVER_CLEARANCE_M, world_grid
from sim.worlds.world import Rect, World

SIZE_M = 100.0
NUM_SURVIVORS = 4
SURVIVOR_HALF_M = 1.0  # a survivor is reached with the rover's centre within this box
SURVIVOR_SPREAD_M = (40.0, 35.0, 30.0, 25.0, 20.0, 15.0)  # tried in turn until four fit
SURVIVOR_MIN_FROM_BASE_M = 25.0
BASE_HALF_M = 2.0
BASE_CLEAR_M = 7.0  # no rubble or ruin this close to the base
PLACE_CLEARANCE_M = ROVER_CLEARANCE_M + 0.5  # survivors stand in open ground
CELL_M = 5.0


def _rubble(rng: np.random.Generator, base: tuple[float, float]) -> list[Rect]:
    piles: list[Rect] = []
    for _ in range(int(rng.integers(30, 46))):
        cx, cy = rng.uniform(3.0, SIZE_M - 3.0, size=2)
        if math.hypot(cx - base[0], cy - base[1]) < BASE_CLEAR_M + 3.0:
            continue
        for _ in range(int(rng.integers(1, 4))):
            w, h = rng.uniform(0.8, 3.5, size=2)
            ox, oy = rng.uniform(-1.5, 1.5, size=2)
            x0, y0 = cx + ox - w / 2, cy + oy - h / 2
            piles.append(Rect(float(x0), float(y0), float(x0 + w), float(y0 + h)))
    return piles


def _wall_with_gaps(x0: float, y0: float, x1: float, y1: float, gaps: list[tuple[float, float]]
                    ) -> list[list[float]]:
    """Segments of the straight wall (x0, y0)-(x1, y1) with fractional gaps cut out."""
    out = []
    cursor = 0.0
    for g0, g1 in sorted(gaps) + [(1.0, 1.0)]:
        if g0 > cursor:
            out.append([x0 + (x1 - x0) * cursor, y0 + (y1 - y0) * cursor,
                        x0 + (x1 - x0) * g0, y0 + (y1 - y0) * g0])
        cursor = max(cursor, g1)
    return out


def _ruins(rng: np.random.Generator, base: tuple[float, float]) -> tuple[list[list[float]], list[Rect], list[Rect]]:
    """Collapsed buildings: walls with gaps (every ruin has at least two), rubble inside."""
    walls: list[list[float]] = []
    inner: list[Rect] = []
    footprints: list[Rect] = []
    for _ in range(int(rng.integers(3, 6))):
        for _try in range(10):
            w, h = rng.uniform(8.0, 16.0, size=2)
            x0 = float(rng.uniform(4.0, SIZE_M - 4.0 - w))
            y0 = float(rng.uniform(4.0, SIZE_M - 4.0 - h))
            rect = Rect(x0, y0, x0 + float(w), y0 + float(h))
            if rect.distance(*base) < BASE_CLEAR_M + 5.0:
                continue
            if any(_overlap(rect, other, 4.0) for other in footprints):
                continue
            break
        else:
            continue
        footprints.append(rect)
        sides = [(rect.x0, rect.y0, rect.x1, rect.y0), (rect.x1, rect.y0, rect.x1, rect.y1),
                 (rect.x1, rect.y1, rect.x0, rect.y1), (rect.x0, rect.y1, rect.x0, rect.y0)]
        open_sides = set(rng.choice(4, size=2, replace=False).tolist())
        for k, (ax, ay, bx, by) in enumerate(sides):
            length = math.hypot(bx - ax, by - ay)
            gaps = []
            if k in open_sides or rng.random() < 0.4:
                gap = float(rng.uniform(2.8, 4.5)) / length
                g0 = float(rng.uniform(0.15, 0.85 - gap))
                gaps.append((g0, g0 + gap))
            walls.extend(_wall_with_gaps(ax, ay, bx, by, gaps))
        for _ in range(int(rng.integers(0, 3))):
            bw, bh = rng.uniform(0.8, 2.0, size=2)
            bx0 = float(rng.uniform(rect.x0 + 3.0, rect.x1 - 3.0 - bw))
            by0 = float(rng.uniform(rect.y0 + 3.0, rect.y1 - 3.0 - bh))
            inner.append(Rect(bx0, by0, bx0 + float(bw), by0 + float(bh)))
    return walls, inner, footprints


def _overlap(a: Rect, b: Rect, margin: float) -> bool:
    return a.x0 < b.x1 + margin and b.x0 < a.x1 + margin and a.y0 < b.y1 + margin and b.y0 < a.y1 + margin


def _terrain(rng: np.random.Generator) -> Terrain:
    hills = int(rng.integers(6, 11))
    craters = int(rng.integers(4, 9))
    n = hills + craters
    cx = rng.uniform(0.0, SIZE_M, size=n)
    cy = rng.uniform(0.0, SIZE_M, size=n)
    amp = np.concatenate([rng.uniform(1.5, 4.0, size=hills), -rng.uniform(1.0, 2.5, size=craters)])
    sigma = np.concatenate([rng.uniform(6.0, 14.0, size=hills), rng.uniform(2.5, 5.0, size=craters)])
    return Terrain(cx, cy, amp, sigma)


def _plumes(rng: np.random.Generator, base: tuple[float, float]) -> list[Plume]:
    """Two plumes on parallel lines down the same wind, neither line near the base."""
    angle = float(rng.uniform(0.0, 2.0 * math.pi))
    d = (math.cos(angle), math.sin(angle))
    n = (-d[1], d[0])
    centre = (SIZE_M / 2, SIZE_M / 2)
    speed = float(rng.uniform(0.15, 0.35))
    plumes: list[Plume] = []
    offsets: list[float] = []
    for _ in range(40):
        if len(plumes) == 2:
            break
        radius = float(rng.uniform(4.0, 6.0))
        offset = float(rng.uniform(-35.0, 35.0))
        if any(abs(offset - o) < 20.0 for o in offsets):
            continue
        half = SIZE_M * math.sqrt(0.5) + radius + HEAT_FALLOFF_M + 2.0
        origin = (centre[0] + n[0] * offset - d[0] * half, centre[1] + n[1] * offset - d[1] * half)
        plume = Plume(origin, d, speed, 2.0 * half, radius, phase_m=float(rng.uniform(0.0, 2.0 * half)))
        if plume.band_distance(*base) < radius + BASE_HALF_M * math.sqrt(2.0) + 4.0:
            continue
        plumes.append(plume)
        offsets.append(offset)
    return plumes


def _exploration_cells(reach: np.ndarray, resolution: float, shape: tuple[int, int]) -> np.ndarray:
    rows, cols = shape
    per = int(round(CELL_M / resolution))
    padded = np.zeros((rows * per, cols * per), dtype=bool)
    padded[: reach.shape[0], : reach.shape[1]] = reach
    return padded.reshape(rows, per, cols, per).any(axis=(1, 3))


def _place_survivors(rng: np.random.Generator, world: World, reach: np.ndarray, grid_res: float
                     ) -> list[tuple[float, float]]:
    """Four reachable, open, plume-free points, spread as far apart as the ground allows."""
    place = world_grid(world, PLACE_CLEARANCE_M)
    ok = reach & place.free
    rows, cols = np.nonzero(ok[::4, ::4])  # 1 m candidate lattice
    xs = (cols * 4 + 0.5) * grid_res
    ys = (rows * 4 + 0.5) * grid_res
    keep = (xs > 3.0) & (xs < SIZE_M - 3.0) & (ys > 3.0) & (ys < SIZE_M - 3.0)
    bx, by = world.start[0], world.start[1]
    keep &= np.hypot(xs - bx, ys - by) >= SURVIVOR_MIN_FROM_BASE_M
    for plume in world.plumes:
        ox, oy = plume.origin
        band = np.abs(-plume.direction[1] * (xs - ox) + plume.direction[0] * (ys - oy))
        keep &= band > plume.radius + SURVIVOR_HALF_M * math.sqrt(2.0) + 1.0
    xs, ys = xs[keep], ys[keep]
    if xs.size < NUM_SURVIVORS:
        raise RuntimeError(f"rescue world {world.seed}: no room for survivors")
    order = rng.permutation(xs.size)
    xs, ys = xs[order], ys[order]
    for spread in SURVIVOR_SPREAD_M:
        chosen: list[tuple[float, float]] = []
        for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
            if all(math.hypot(x - px, y - py) >= spread for px, py in chosen):
                chosen.append((x, y))
                if len(chosen) == NUM_SURVIVORS:
                    return chosen
    raise RuntimeError(f"rescue world {world.seed}: survivors cannot be spread out")


def generate_rescue(seed: int) -> World:
    """The rescue map for ``seed``: deterministic, every survivor reachable from the base."""
    rng = np.random.default_rng([seed, 0xB5A5])
    base = (float(rng.uniform(30.0, 70.0)), float(rng.uniform(30.0, 70.0)))
    heading = float(rng.uniform(-math.pi, math.pi))
    border = [[0.0, 0.0, SIZE_M, 0.0], [SIZE_M, 0.0, SIZE_M, SIZE_M],
              [SIZE_M, SIZE_M, 0.0, SIZE_M], [0.0, SIZE_M, 0.0, 0.0]]
    ruin_walls, ruin_rubble, footprints = _ruins(rng, base)
    debris = _rubble(rng, base) + ruin_rubble
    start_zone = Rect(base[0] - BASE_HALF_M, base[1] - BASE_HALF_M, base[0] + BASE_HALF_M, base[1] + BASE_HALF_M)
    world = World(
        seed=seed, width=SIZE_M, height=SIZE_M, walls=np.array(border + ruin_walls, dtype=np.float64),
        debris=debris, rooms=[], targets=[], hazards=[], start=(base[0], base[1], heading),
        start_zone=start_zone, obstacles=[], hallway=Rect(0.0, 0.0, SIZE_M, SIZE_M), cell_size=CELL_M,
        scenario="rescue", terrain=_terrain(rng), plumes=_plumes(rng, base),
    )
    grid = world_grid(world, ROVER_CLEARANCE_M)
    reach = grid.flood(grid.nearest_free(*grid.cell(base[0], base[1])))
    h = SURVIVOR_HALF_M
    world.targets = [Rect(x - h, y - h, x + h, y + h) for x, y in _place_survivors(rng, world, reach, grid.resolution)]
    world.reachable_cells = _exploration_cells(reach, grid.resolution, world.grid_shape)
    world.generation_attempts = 1
    return world
