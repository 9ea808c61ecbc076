"""LIDAR: analytic distances in a box, fast caster against pymunk, sector pooling."""

import math
import time

import numpy as np
import pytest
from conftest import box_world

from sim.envs.indoor import indoor_world
from sim.lidar import FastLidar, box_segments, pool_sectors, pymunk_scan
from sim.physics import WorldPhysics
from sim.worlds.world import MovingObstacle


def box_distance(x, y, angle, width, height):
    """Exit distance of a ray from inside the box [0, width] x [0, height]."""
    c, s = math.cos(angle), math.sin(angle)
    ts = []
    if c > 1e-15:
        ts.append((width - x) / c)
    if c < -1e-15:
        ts.append(-x / c)
    if s > 1e-15:
        ts.append((height - y) / s)
    if s < -1e-15:
        ts.append(-y / s)
    return min(ts)


@pytest.mark.parametrize("pose", [(2.0, 3.0, 0.0), (4.5, 1.2, 1.0), (0.7, 5.1, -2.5)])
def test_box_ranges_match_geometry(pose):
    width, height = 6.0, 8.0
    world = box_world(width, height)
    x, y, theta = pose
    physics = WorldPhysics(world, pose=pose)
    fast = FastLidar(world.static_segments(), 720, 10.0).scan(x, y, theta)
    slow = pymunk_scan(physics.space, x, y, theta, 720, 10.0)
    expected = np.array([min(10.0, box_distance(x, y, theta + k * math.pi / 360, width, height))
                         for k in range(720)])
    assert np.max(np.abs(fast - expected)) < 1e-9
    assert np.max(np.abs(slow - expected)) < 1e-9


def test_out_of_range_reads_full_range():
    world = box_world(60.0, 60.0)
    ranges = FastLidar(world.static_segments(), 720, 10.0).scan(30.0, 30.0, 0.4)
    assert np.all(ranges == 10.0)


def test_fast_matches_pymunk_on_random_maps_and_poses():
    rng = np.random.default_rng(7)
    worst = 0.0
    for seed in range(25):
        world = indoor_world(seed)
        physics = WorldPhysics(world)
        for _ in range(int(rng.integers(1, 30))):  # move the patrolling box somewhere
            physics.step(np.array([0.0, 0.0]), 0.1)
        lidar = FastLidar(world.static_segments(), 720, 10.0)
        dynamic = box_segments(physics.obstacle_boxes())
        for _ in range(8):
            x, y, theta = rng.uniform(0.3, 39.7), rng.uniform(0.3, 29.7), rng.uniform(-math.pi, math.pi)
            fast = lidar.scan(x, y, theta, dynamic)
            slow = pymunk_scan(physics.space, x, y, theta, 720, 10.0)
            worst = max(worst, float(np.max(np.abs(fast - slow))))
    assert worst < 1e-3


def test_moving_obstacle_is_seen_and_rover_is_not():
    box = MovingObstacle(0.3, 0.3, (6.0, 5.0), (6.0, 5.0 + 1e-9), 0.0)
    world = box_world(12.0, 10.0, obstacles=[box], start=(3.0, 5.0, 0.0))
    physics = WorldPhysics(world)
    physics.step(np.zeros(2), 0.1)
    lidar = FastLidar(world.static_segments(), 720, 10.0)
    fast = lidar.scan(3.0, 5.0, 0.0, box_segments(physics.obstacle_boxes()))
    slow = pymunk_scan(physics.space, *physics.rover.pose)
    assert fast[0] == pytest.approx(6.0 - 0.3 - 3.0, abs=1e-9)  # the box face, not the rover's nose
    assert np.max(np.abs(fast - slow)) < 1e-9
    assert fast[360] == pytest.approx(3.0, abs=1e-9)  # west wall behind


def test_fast_scan_is_much_faster_than_per_ray_pymunk():
    world = indoor_world(3)
    physics = WorldPhysics(world)
    lidar = FastLidar(world.static_segments(), 720, 10.0)
    dynamic = box_segments(physics.obstacle_boxes())
    t0 = time.perf_counter()
    for k in range(50):
        lidar.scan(10.0 + 0.01 * k, 15.0, 0.1 * k, dynamic)
    fast = (time.perf_counter() - t0) / 50
    t0 = time.perf_counter()
    for k in range(3):
        pymunk_scan(physics.space, 10.0 + 0.01 * k, 15.0, 0.1 * k)
    slow = (time.perf_counter() - t0) / 3
    assert fast * 5 < slow


def test_sector_pooling_takes_the_minimum_centred_on_the_heading():
    ranges = np.ones(720)
    ranges[0] = 0.5  # dead ahead -> sector 0
    ranges[719] = 0.4  # just right of ahead -> still sector 0
    ranges[23] = 0.3  # 11.5 deg left -> sector 1 of 16 (22.5 deg sectors, edges at +-11.25)
    ranges[180] = 0.2  # 90 deg left -> sector 4
    pooled = pool_sectors(ranges, 16)
    assert pooled.shape == (16,)
    assert pooled[0] == 0.4 and pooled[1] == 0.3 and pooled[4] == 0.2
    assert np.all(np.delete(pooled, [0, 1, 4]) == 1.0)
    assert np.all(pool_sectors(np.arange(720.0), 720) == np.arange(720.0))


def test_sectors_in_a_box_world():
    world = box_world(10.0, 6.0)
    x, y = 2.0, 3.0
    ranges = FastLidar(world.static_segments(), 720, 10.0).scan(x, y, 0.0) / 10.0
    pooled = pool_sectors(ranges, 4)  # ahead, left, behind, right: 90 deg each, from -45 deg
    sectors = [list(range(630, 720)) + list(range(0, 90)), range(90, 270), range(270, 450), range(450, 630)]
    for k, rays in enumerate(sectors):
        expected = min(box_distance(x, y, (r % 720) * math.pi / 360, 10.0, 6.0) for r in rays) / 10.0
        assert pooled[k] == pytest.approx(expected, abs=1e-12)
    assert pooled[2] == pytest.approx(0.2)  # straight behind, 2 m to the west wall
