"""LIDAR: analytic distances in a box, fast caster against pymunk, sector pooling, exactness of the options."""

import math
import time

import numpy as np
import pytest
from sim_worlds_fixtures import box_world

from sim.envs.indoor import RoverIndoorEnv, indoor_world
from sim.envs.inspection import inspection_world
from sim.envs.rescue import rescue_world
from sim.layout import make_layout
from sim.lidar import FastLidar, _StaticGrid, box_segments, pool_sectors, pymunk_scan
from sim.physics import WorldPhysics
from sim.sensors import SensorSuite, rays_for_inputs
from sim.worlds.world import MovingObstacle


def reference_scan(static, x, y, theta, dynamic=None, rays=720, range_m=10.0):
    """The first numpy caster, verbatim in its arithmetic: the fast one must return these bits.

    Every segment within range against the rays of the angle it subtends (plus one either side).
    """
    segs = static if dynamic is None or len(dynamic) == 0 else np.concatenate((static, dynamic), axis=0)
    step = 2.0 * math.pi / rays
    c, s = math.cos(theta), math.sin(theta)
    px, py, qx, qy = segs[:, 0] - x, segs[:, 1] - y, segs[:, 2] - x, segs[:, 3] - y
    ax, ay = c * px + s * py, c * py - s * px
    bx, by = c * qx + s * qy, c * qy - s * qx
    ex, ey = bx - ax, by - ay
    t = np.minimum(np.maximum(-(ax * ex + ay * ey) / (ex * ex + ey * ey), 0.0), 1.0)
    cx, cy = ax + t * ex, ay + t * ey
    near = np.flatnonzero(cx * cx + cy * cy < range_m * range_m)
    out = np.full(rays, range_m)
    if near.size == 0:
        return out
    ax, ay, ex, ey = ax[near], ay[near], ex[near], ey[near]
    ia = np.arctan2(ay, ax) * (1.0 / step)
    ib = np.arctan2(by[near], bx[near]) * (1.0 / step)
    diff = np.mod(ib - ia + 0.5 * rays, rays) - 0.5 * rays
    lo = np.where(diff >= 0.0, ia, ib)
    k0 = np.floor(lo).astype(np.int64)
    counts = np.ceil(lo + np.abs(diff)).astype(np.int64) - k0 + 1
    seg = np.repeat(np.arange(near.size), counts)
    ray = (np.repeat(k0 - (np.cumsum(counts) - counts), counts) + np.arange(int(counts.sum()))) % rays
    angles = np.arange(rays) * step
    dx, dy = np.cos(angles)[ray], np.sin(angles)[ray]
    den = dx * ey[seg] - dy * ex[seg]
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = (ax * ey - ay * ex)[seg] / den
        uu = (ax[seg] * dy - ay[seg] * dx) / den
    hit = (uu >= 0.0) & (uu <= 1.0) & (tt >= 0.0)
    np.minimum.at(out, ray[hit], tt[hit])
    return out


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
    """Every ray of every option within 1 mm of pymunk: full scans, box input, batches, subsets."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for seed in range(30):
        world = indoor_world(seed)
        physics = WorldPhysics(world)
        for _ in range(int(rng.integers(1, 30))):  # move the patrolling box somewhere
            physics.step(np.array([0.0, 0.0]), 0.1)
        lidar = FastLidar(world.static_segments(), 720, 10.0)
        boxes = physics.obstacle_boxes()
        dynamic = box_segments(boxes)
        # anywhere on (and a little off) the floor, any heading, wrapped or not
        poses = np.column_stack([rng.uniform(-1.0, 41.0, 10), rng.uniform(-1.0, 31.0, 10), rng.uniform(-7, 7, 10)])
        batch = lidar.scan_many(poses, dynamic)
        needed = rng.random(720) < 0.05
        for (x, y, theta), batched in zip(poses, batch, strict=True):
            slow = pymunk_scan(physics.space, x, y, theta, 720, 10.0)
            fast = lidar.scan(x, y, theta, dynamic)
            some = lidar.scan(x, y, theta, rays_needed=needed, dynamic_boxes=boxes)
            worst = max(worst, float(np.max(np.abs(fast - slow))), float(np.max(np.abs(batched - slow))),
                        float(np.max(np.abs(some[needed] - slow[needed]))))
    assert worst < 1e-3


@pytest.mark.parametrize("native", [False, None], ids=["numpy", "default"])
def test_fast_scan_is_bit_identical_to_the_reference_caster(native):
    """Culling, box input, ray subsets and batches change which pairs are tested, never a value.

    ``default`` is the compiled kernel where it can be built (tests/sim/test_sim_lidar_native.py)."""
    rng = np.random.default_rng(11)
    for seed in range(12):
        world = indoor_world(seed)
        physics = WorldPhysics(world)
        for _ in range(int(rng.integers(1, 40))):
            physics.step(np.array([0.0, 0.0]), 0.1)
        static = world.static_segments()
        lidar = FastLidar(static, 720, 10.0, native=native)
        boxes = physics.obstacle_boxes()
        dynamic = box_segments(boxes)
        poses = np.column_stack([rng.uniform(0.2, 39.8, 40), rng.uniform(0.2, 29.8, 40), rng.uniform(-7, 7, 40)])
        few = np.flatnonzero(rng.random(720) < 0.04)  # dense path
        many = rng.random(720) < 0.5  # windowed path, pairs filtered
        batch = lidar.scan_many(poses, dynamic)
        for (x, y, theta), batched in zip(poses, batch, strict=True):
            expect = reference_scan(static, x, y, theta, dynamic)
            assert np.array_equal(lidar.scan(x, y, theta, dynamic), expect)
            assert np.array_equal(lidar.scan(x, y, theta, dynamic_boxes=boxes), expect)
            assert np.array_equal(batched, expect)
            part = lidar.scan(x, y, theta, dynamic, rays_needed=few)
            assert np.array_equal(part[few], expect[few])
            assert np.all(np.delete(part, few) == 10.0)
            part = lidar.scan(x, y, theta, rays_needed=many, dynamic_boxes=boxes)
            assert np.array_equal(part[many], expect[many])


def test_scan_many_with_boxes_per_pose():
    world = indoor_world(4)
    lidar = FastLidar(world.static_segments(), 720, 10.0)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(1, 39, 6), rng.uniform(1, 29, 6), rng.uniform(-3, 3, 6)])
    boxes = np.column_stack([poses[:, 0] + 1.5, poses[:, 1], np.full(6, 0.3), np.full(6, 0.3)])
    per_pose = np.stack([box_segments(b[None]) for b in boxes])
    batch = lidar.scan_many(poses, per_pose)
    for pose, box, row in zip(poses, boxes, batch, strict=True):
        assert np.array_equal(row, lidar.scan(*pose, dynamic_boxes=box[None]))
    assert lidar.scan_many(np.empty((0, 3))).shape == (0, 720)


def test_rays_for_inputs_rays_and_sectors():
    rays = make_layout(lidar_sectors=None)
    mask = rays_for_inputs(rays, [0, 5, 719, 720, 725])  # 720+ are compass/goal/hazard: no rays
    assert np.flatnonzero(mask).tolist() == [0, 5, 719]
    sectors = make_layout(lidar_sectors=16)
    mask = rays_for_inputs(sectors, [0, 4, 16, 17])
    # sector 0 is centred on the heading (rays 698..719 and 0..22), sector 4 on 90 deg (158..202)
    expect = set(range(698, 720)) | set(range(0, 23)) | set(range(158, 203))
    assert set(np.flatnonzero(mask).tolist()) == expect
    ranges = np.ones(720)
    ranges[mask] = 0.5  # exactly the used sectors see the masked rays
    assert np.flatnonzero(pool_sectors(ranges, 16) < 1.0).tolist() == [0, 4]


@pytest.mark.parametrize("sectors", [None, 16])
def test_sensor_suite_used_inputs_gives_the_same_used_entries(sectors):
    env = RoverIndoorEnv(layout=make_layout(lidar_sectors=sectors))
    env.reset(seed=2)
    width = env.layout.lidar_width
    used = [1, 3, width - 1, width, width + 1, width + 2, env.layout.width - 1]
    pruned = SensorSuite(env.layout, env.world, used_inputs=used)
    rng = np.random.default_rng(0)
    for _ in range(60):
        env.step(np.array([0.8, rng.uniform(-0.5, 0.5)]))
        full = env.sensors.observe(env.physics, env.visited)
        part = pruned.observe(env.physics, env.visited)
        assert np.array_equal(full[used], part[used])
        unused_lidar = np.setdiff1d(np.arange(width), used)
        assert np.all(part[unused_lidar] == 1.0)


def test_cell_culling_keeps_every_segment_that_can_be_in_range():
    """A wall just within range of a pose near a cell corner is still seen (no over-culling)."""
    walls = np.array([[0.0, 0.0, 60.0, 0.0], [60.0, 0.0, 60.0, 60.0], [60.0, 60.0, 0.0, 60.0],
                      [0.0, 60.0, 0.0, 0.0], [30.0, 20.0, 30.0, 40.0]])
    lidar = FastLidar(walls, 720, 10.0)
    for x in (20.001, 20.5, 20.999):
        ranges = lidar.scan(x, 30.0, 0.0)
        assert ranges[0] == pytest.approx(30.0 - x, abs=1e-12)
        assert np.array_equal(ranges, reference_scan(walls, x, 30.0, 0.0))


@pytest.mark.parametrize(("make_world", "seed", "range_m"), [
    (indoor_world, 0, 10.0), (indoor_world, 5, 10.0), (rescue_world, 0, 20.0), (inspection_world, 0, 20.0)])
def test_lazily_built_cells_equal_eagerly_built_ones(make_world, seed, range_m):
    """Cells built one by one on first use (in any order) hold exactly the whole-table build's blocks."""
    static = np.ascontiguousarray(make_world(seed).static_segments(), dtype=np.float64).reshape(-1, 4)
    eager = _StaticGrid(static, range_m, 1.0, lazy=False)
    lazy = _StaticGrid(static, range_m, 1.0)
    assert all(cell is not None for cell in eager.cells)
    assert all(cell is None for cell in lazy.cells)  # nothing is built before a scan asks
    rng = np.random.default_rng(seed)
    # through ``blocks`` (what a scan calls) at random points, then cell by cell in random order
    xs = rng.uniform(lazy.x0, lazy.x0 + lazy.nx * lazy.cell_m, 300)
    ys = rng.uniform(lazy.y0, lazy.y0 + lazy.ny * lazy.cell_m, 300)
    for x, y in zip(xs, ys, strict=True):
        k = int((y - lazy.y0) / lazy.cell_m) * lazy.nx + int((x - lazy.x0) / lazy.cell_m)
        assert np.array_equal(lazy.blocks(x, y), eager.cells[k])
        assert lazy.cells[k] is not None  # kept for the next scan
    for k in rng.permutation(len(eager.cells))[:2000]:
        assert np.array_equal(lazy.cell(int(k)), eager.cells[k])
    lazy.build_all()  # the rest, batched
    assert len(lazy.cells) == len(eager.cells)
    for got, want in zip(lazy.cells, eager.cells, strict=True):
        assert got.flags.c_contiguous and np.array_equal(got, want)
    # cells with the same segment set share one block, as in the eager table
    assert len({id(cell) for cell in lazy.cells}) == len({id(cell) for cell in eager.cells})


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


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("native", [False, None], ids=["numpy", "default"])
@pytest.mark.parametrize("pose", [(float("nan"), 3.0, 0.1), (5.0, 5.0, float("nan")), (float("inf"), 3.0, 0.0),
                                  (1e300, 3.0, 0.0), (45.0, 15.0, 0.3), (-3.0, -3.0, 1.0), (41.0, 31.0, 2.0)])
def test_off_floor_and_non_finite_poses_read_as_before(pose, native):
    """Outside the per-cell table the original range cull applies: same bits as the reference."""
    world = indoor_world(0)
    static = world.static_segments()
    lidar = FastLidar(static, 720, 10.0, native=native)
    dynamic = box_segments(np.array([[10.0, 10.0, 0.3, 0.3]]))
    for dyn in (None, dynamic):
        assert np.array_equal(lidar.scan(*pose, dyn), reference_scan(static, *pose, dyn), equal_nan=True)
