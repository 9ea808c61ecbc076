"""The indoor generator: the floor the issue asks for, deterministic, solvable for every seed."""

import numpy as np

from sim.worlds.grid import ROVER_CLEARANCE_M, world_grid
from sim.worlds.indoor import generate_indoor

SEEDS = range(200)


def reachable_without_fire(world):
    grid = world_grid(world, ROVER_CLEARANCE_M, block_fire=True)
    reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
    return grid, reach


def test_every_seed_is_solvable_avoiding_debris_and_fire():
    features = {"debris": 0, "fire": 0, "side_effects": 0}
    for seed in SEEDS:
        world = generate_indoor(seed)
        grid, reach = reachable_without_fire(world)
        for zone in world.targets:
            assert reach[grid.cells_in(zone)].any(), f"seed {seed}: target {zone} unreachable"
        assert reach[grid.cells_in(world.start_zone)].any(), f"seed {seed}: cannot get home"
        # blocked passages really block: every debris rect is solid (no free cell inside)
        for rect in world.debris:
            assert not grid.free[grid.cells_in(rect)].any()
        features["debris"] += bool(world.debris)
        features["fire"] += bool(world.hazards)
    # the generator keeps its hazards most of the time rather than repairing them all away
    assert features["debris"] > 0.8 * len(SEEDS)
    assert features["fire"] > 0.7 * len(SEEDS)


def test_floor_plan_shape():
    for seed in range(20):
        world = generate_indoor(seed)
        assert len(world.rooms) == 8 and len(world.targets) == 5
        assert sum(room.is_target for room in world.rooms) == 5
        assert not any(room.is_target and room.on_fire for room in world.rooms)
        assert (world.width, world.height) == (40.0, 30.0)
        assert world.start_zone.contains(world.start[0], world.start[1])
        assert len(world.obstacles) >= 1
        for obstacle in world.obstacles:  # patrols inside the hallway, away from the start
            for t in np.linspace(0.0, 200.0, 41):
                x, y = obstacle.position(t)
                assert world.hallway.contains(x, y) and x > world.start_zone.x1 + 2.0
        assert world.reachable_cells.sum() >= 30


def test_generation_is_deterministic_and_varies():
    a, b, c = generate_indoor(42), generate_indoor(42), generate_indoor(43)
    assert np.array_equal(a.static_segments(), b.static_segments())
    assert a.targets == b.targets and a.hazards == b.hazards and a.obstacles == b.obstacles
    assert not np.array_equal(a.walls, c.walls)


def test_moving_obstacle_schedule_is_a_triangle_wave():
    obstacle = generate_indoor(1).obstacles[0]
    length = obstacle.length
    period = 2.0 * length / obstacle.speed
    for t in (0.0, 3.3, 17.0):
        assert np.allclose(obstacle.position(t), obstacle.position(t + period))
        x0, _ = obstacle.position(t)
        x1, _ = obstacle.position(t + 0.01)
        assert abs((x1 - x0) / 0.01) <= obstacle.speed + 1e-9


def test_run_flood_equals_breadth_first_search():
    from collections import deque

    from sim.worlds.grid import OccupancyGrid

    rng = np.random.default_rng(3)
    for _ in range(30):
        grid = OccupancyGrid(6.0, 4.0, 0.25)
        grid.free = rng.random(grid.free.shape) < 0.62
        seed = tuple(int(v) for v in np.argwhere(grid.free)[0])
        expected = np.zeros_like(grid.free)
        expected[seed] = True
        queue = deque([seed])
        while queue:
            r, c = queue.popleft()
            for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nr < grid.rows and 0 <= nc < grid.cols and grid.free[nr, nc] and not expected[nr, nc]:
                    expected[nr, nc] = True
                    queue.append((nr, nc))
        assert np.array_equal(grid.flood(seed), expected)
