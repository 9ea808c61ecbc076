"""The compiled LIDAR kernel against the numpy caster, bit for bit, and its build/fallback machinery.

Bit for bit means the IEEE bit patterns (``view(np.int64)``), so even a -0.0 for 0.0 would fail.
Poses cover the three scenarios' worlds, on and off the floor, any heading, with moving boxes
(the patrolling obstacle, the plant's gates and vehicles) where pymunk has them, dynamic
segments, both at once, every ``rays_needed`` mode and ``scan_many``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from sim.envs.indoor import RoverIndoorEnv, indoor_world
from sim.envs.inspection import inspection_world
from sim.envs.rescue import rescue_world
from sim.lidar import FastLidar, box_segments, pymunk_scan
from sim.native import build
from sim.physics import WorldPhysics

REPO = Path(__file__).resolve().parents[2]
WORLDS = [(indoor_world, 0, 10.0), (indoor_world, 3, 10.0), (indoor_world, 7, 10.0),
          (rescue_world, 0, 20.0), (rescue_world, 2, 20.0), (inspection_world, 0, 20.0), (inspection_world, 1, 20.0)]
WORLD_IDS = [f"{make.__name__}-{seed}" for make, seed, _ in WORLDS]


@pytest.fixture(scope="module", autouse=True)
def _native_available():
    if not build.enabled():
        pytest.skip("ROVER_NATIVE=0")
    if build.load("lidar_kernel") is None:
        pytest.skip("no C compiler: the native kernel is not built here (the numpy path is used)")


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def assert_same_bits(native: np.ndarray, numpy_: np.ndarray) -> None:
    assert native.shape == numpy_.shape and native.dtype == numpy_.dtype
    assert np.array_equal(bits(native), bits(numpy_))


def casters(world, range_m):
    static = world.static_segments()
    fast = FastLidar(static, 720, range_m, native=True)
    slow = FastLidar(static, 720, range_m, native=False)
    assert fast.native and not slow.native
    return fast, slow


def moved_physics(world, rng):
    physics = WorldPhysics(world)
    for _ in range(int(rng.integers(1, 40))):  # move the patrolling boxes / gates / vehicles
        physics.step(np.array([0.0, 0.0]), 0.1)
    return physics


@pytest.mark.parametrize(("make_world", "seed", "range_m"), WORLDS, ids=WORLD_IDS)
def test_native_scan_is_bit_identical_to_numpy(make_world, seed, range_m):
    world = make_world(seed)
    rng = np.random.default_rng(100 + seed)
    physics = moved_physics(world, rng)
    boxes = physics.obstacle_boxes()
    dynamic = box_segments(boxes) if len(boxes) else None
    fast, slow = casters(world, range_m)
    count = 60
    # on the floor, a little off it, any heading (wrapped or not)
    poses = np.column_stack([rng.uniform(-2.0, world.width + 2.0, count), rng.uniform(-2.0, world.height + 2.0, count),
                             rng.uniform(-9.0, 9.0, count)])
    # and near the moving boxes, where they matter
    for bx, by, _, _ in boxes[:4]:
        near = np.column_stack([bx + rng.uniform(-3, 3, 6), by + rng.uniform(-3, 3, 6), rng.uniform(-4, 4, 6)])
        poses = np.concatenate((poses, near))
    few = np.flatnonzero(rng.random(720) < 0.04)  # dense path (<= 96 rays)
    many = rng.random(720) < 0.5  # windows filtered by the mask
    extra = np.array([[world.width * 0.5, 1.0, world.width * 0.5, world.height - 1.0]])  # a crossing segment
    for x, y, theta in poses:
        for kwargs in ({}, {"dynamic_boxes": boxes}, {"dynamic_segments": dynamic},
                       {"dynamic_segments": extra, "dynamic_boxes": boxes},
                       {"dynamic_boxes": boxes, "rays_needed": few}, {"dynamic_boxes": boxes, "rays_needed": many},
                       {"rays_needed": np.array([0, 1, 719, 360])}):
            assert_same_bits(fast.scan(x, y, theta, **kwargs), slow.scan(x, y, theta, **kwargs))


@pytest.mark.parametrize(("make_world", "seed", "range_m"), WORLDS[::2], ids=WORLD_IDS[::2])
def test_native_scan_many_is_bit_identical_to_numpy(make_world, seed, range_m):
    world = make_world(seed)
    rng = np.random.default_rng(200 + seed)
    physics = moved_physics(world, rng)
    boxes = physics.obstacle_boxes()
    fast, slow = casters(world, range_m)
    poses = np.column_stack([rng.uniform(0.0, world.width, 12), rng.uniform(0.0, world.height, 12),
                             rng.uniform(-7, 7, 12)])
    shared = box_segments(boxes) if len(boxes) else None
    per_pose = np.stack([box_segments(np.array([[x + 1.5, y, 0.3, 0.3]])) for x, y, _ in poses])
    for dyn in (None, shared, per_pose):
        assert_same_bits(fast.scan_many(poses, dyn), slow.scan_many(poses, dyn))
    assert fast.scan_many(np.empty((0, 3))).shape == (0, 720)


def test_native_rays_needed_follows_the_mask_and_its_changes():
    """The kernel's copy of the needed rays follows a new mask, an edited mask and index lists."""
    world = indoor_world(2)
    fast, slow = casters(world, 10.0)
    rng = np.random.default_rng(5)
    mask = np.zeros(720, dtype=bool)
    for step in range(40):
        if step % 5 == 0:
            mask[rng.integers(0, 720, 30 if step % 10 else 200)] = True  # edited in place: dense, then masked
        x, y, theta = rng.uniform(1, 39), rng.uniform(1, 29), rng.uniform(-3, 3)
        for needed in (mask, np.flatnonzero(mask), np.flatnonzero(mask) + 720, np.zeros(720, dtype=bool)):
            got = fast.scan(x, y, theta, rays_needed=needed)
            assert_same_bits(got, slow.scan(x, y, theta, rays_needed=needed))
    with pytest.raises(ValueError):
        fast.scan(1.0, 1.0, 0.0, rays_needed=np.zeros(10, dtype=bool))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("pose", [(float("nan"), 3.0, 0.1), (5.0, 5.0, float("nan")), (float("inf"), 3.0, 0.0),
                                  (1e300, 3.0, 0.0), (45.0, 15.0, 0.3), (-3.0, -3.0, 1.0), (41.0, 31.0, 2.0),
                                  (5.0, 5.0, 1e6), (-0.0, 0.0, -0.0)])
def test_native_off_floor_and_non_finite_poses(pose):
    world = indoor_world(0)
    fast, slow = casters(world, 10.0)
    boxes = np.array([[10.0, 10.0, 0.3, 0.3]])
    for kwargs in ({}, {"dynamic_boxes": boxes}, {"dynamic_segments": box_segments(boxes)},
                   {"dynamic_boxes": boxes, "rays_needed": np.arange(0, 720, 45)}):
        assert_same_bits(fast.scan(*pose, **kwargs), slow.scan(*pose, **kwargs))
    with pytest.raises(ValueError):  # math.cos(inf), as on the numpy path
        fast.scan(1.0, 1.0, float("inf"))


def _outcome(caster, *args, **kwargs):
    try:
        return caster.scan(*args, **kwargs)
    except ValueError:
        return "ValueError"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1e300])
def test_native_non_finite_dynamic_geometry_behaves_like_numpy(bad):
    """A NaN box on the windowed path raises ValueError in both (numpy: a NaN window count)."""
    fast, slow = casters(indoor_world(0), 10.0)
    boxes = np.array([[bad, 5.0, 0.3, 0.3], [6.0, 5.0, 0.3, 0.3]])
    segs = np.array([[bad, 4.0, 6.0, 6.0]])
    for kwargs in ({"dynamic_boxes": boxes}, {"dynamic_segments": segs},
                   {"dynamic_boxes": boxes, "rays_needed": np.arange(10)},
                   {"dynamic_boxes": boxes, "rays_needed": np.arange(300)}):
        for pose in ((5.0, 5.0, 0.3), (-5.0, 5.0, 0.3)):  # on the grid, and off it (culled)
            got, want = _outcome(fast, *pose, **kwargs), _outcome(slow, *pose, **kwargs)
            if isinstance(want, str):
                assert got == want
            else:
                assert_same_bits(got, want)


def test_native_without_static_segments_and_with_many_boxes():
    """No static geometry (every pose takes the culling path) and more boxes than the first buffer."""
    rng = np.random.default_rng(9)
    fast = FastLidar(np.empty((0, 4)), 720, 10.0, native=True)
    slow = FastLidar(np.empty((0, 4)), 720, 10.0, native=False)
    boxes = np.column_stack([rng.uniform(0, 20, 40), rng.uniform(0, 20, 40), rng.uniform(0.1, 1, 40),
                             rng.uniform(0.1, 1, 40)])
    segs = box_segments(boxes[:5])
    for x, y, theta in np.column_stack([rng.uniform(0, 20, 30), rng.uniform(0, 20, 30), rng.uniform(-4, 4, 30)]):
        assert_same_bits(fast.scan(x, y, theta), slow.scan(x, y, theta))
        assert_same_bits(fast.scan(x, y, theta, dynamic_boxes=boxes), slow.scan(x, y, theta, dynamic_boxes=boxes))
        assert_same_bits(fast.scan(x, y, theta, segs, dynamic_boxes=boxes[:3]),
                         slow.scan(x, y, theta, segs, dynamic_boxes=boxes[:3]))


def test_casters_pickle_and_copy_with_their_own_kernel():
    import copy
    import pickle

    world = indoor_world(1)
    fast, slow = casters(world, 10.0)
    fast.scan(5.0, 5.0, 0.0)  # cells looked up (addresses cached) before copying
    for clone in (pickle.loads(pickle.dumps(fast)), copy.deepcopy(fast)):
        assert clone.native and clone._kernel is not fast._kernel
        assert clone._grid._refs is not fast._grid._refs
        for x, y, theta in ((5.0, 5.0, 0.0), (20.0, 15.0, 1.0), (-5.0, 3.0, 2.0)):
            assert_same_bits(clone.scan(x, y, theta), slow.scan(x, y, theta))
    assert not pickle.loads(pickle.dumps(slow)).native


def test_native_scans_are_fresh_arrays():
    world = indoor_world(1)
    fast, _ = casters(world, 10.0)
    a = fast.scan(5.0, 5.0, 0.0)
    b = fast.scan(20.0, 15.0, 1.0)
    assert a is not b and not np.shares_memory(a, b) and not np.array_equal(a, b)
    assert np.array_equal(a, fast.scan(5.0, 5.0, 0.0))


@pytest.mark.parametrize(("make_world", "seed", "range_m"), WORLDS[1::2], ids=WORLD_IDS[1::2])
def test_native_agrees_with_pymunk_within_a_millimetre(make_world, seed, range_m):
    world = make_world(seed)
    rng = np.random.default_rng(300 + seed)
    physics = moved_physics(world, rng)
    boxes = physics.obstacle_boxes()
    fast, _ = casters(world, range_m)
    worst = 0.0
    for x, y, theta in np.column_stack([rng.uniform(0.5, world.width - 0.5, 8),
                                        rng.uniform(0.5, world.height - 0.5, 8), rng.uniform(-4, 4, 8)]):
        slow = pymunk_scan(physics.space, x, y, theta, 720, range_m)
        worst = max(worst, float(np.max(np.abs(fast.scan(x, y, theta, dynamic_boxes=boxes) - slow))))
    assert worst < 1e-3


def test_env_uses_the_kernel_unless_rover_native_is_0(monkeypatch):
    env = RoverIndoorEnv()
    env.reset(seed=0)
    assert env.sensors.lidar.native
    monkeypatch.setenv("ROVER_NATIVE", "0")
    env = RoverIndoorEnv()
    env.reset(seed=0)
    assert not env.sensors.lidar.native
    assert not FastLidar(np.empty((0, 4)), native=True).native  # the switch wins over a request


def test_no_compiler_falls_back_to_numpy_with_one_warning(monkeypatch):
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setattr(build, "_WARNED", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = FastLidar(indoor_world(0).static_segments())
        second = FastLidar(indoor_world(1).static_segments())
    assert not first.native and not second.native
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == 1 and "no C compiler" in messages[0] and "numpy" in messages[0]
    with pytest.raises(RuntimeError):
        FastLidar(np.empty((0, 4)), native=True)
    assert np.array_equal(first.scan(5.0, 5.0, 0.3), FastLidar(indoor_world(0).static_segments(), native=False)
                          .scan(5.0, 5.0, 0.3))


def test_kernel_that_fails_its_self_test_is_not_used(monkeypatch):
    """Each process checks the kernel against numpy once; a kernel that differs is never used."""
    from sim import lidar as lidar_module

    assert lidar_module._self_test(build.load("lidar_kernel"))  # the real one passes
    monkeypatch.setattr(lidar_module, "_SELF_TESTED", {})
    monkeypatch.setattr(lidar_module, "_self_test", lambda lib: False)
    with pytest.warns(RuntimeWarning, match="does not reproduce"):
        assert not FastLidar(indoor_world(0).static_segments()).native
    assert not FastLidar(indoor_world(1).static_segments()).native  # decided once per process


def test_failed_build_falls_back(monkeypatch, tmp_path):
    """A compiler that fails (here: not a compiler at all) is one warning and the numpy path."""
    fake = tmp_path / "cc"
    fake.write_text("#!/bin/sh\necho 'cc: broken toolchain' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setattr(build, "_WARNED", set())
    with pytest.warns(RuntimeWarning, match="broken toolchain"):
        assert build.load("lidar_kernel") is None
    # nothing half-written left behind: no build folder, no library
    assert not [p for p in (tmp_path / "cache").rglob("*") if p.name.startswith(".build-") or p.suffix == ".so"]


_BUILD_ONE = """
import sys
from sim.native import build
lib = build.load("lidar_kernel")
sys.exit(0 if lib is not None and lib.rl_args_size() == 168 else 1)
"""


def test_concurrent_first_builds_share_one_cache(tmp_path):
    """Three processes building into an empty cache at once all load a complete library."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "ROVER_NATIVE": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD_ONE], cwd=REPO, env=env) for _ in range(3)]
    assert [p.wait(timeout=120) for p in procs] == [0, 0, 0]
    built = list((tmp_path / "rover-toolkit" / "native").iterdir())
    assert len(built) == 1 and built[0].name.startswith("lidar_kernel-") and built[0].suffix == ".so"
    # a second run finds it (no rebuild: the file is not replaced)
    stamp = built[0].stat().st_mtime_ns
    assert subprocess.run([sys.executable, "-c", _BUILD_ONE], cwd=REPO, env=env).returncode == 0
    assert built[0].stat().st_mtime_ns == stamp


def test_cache_key_follows_source_compiler_and_flags(monkeypatch, tmp_path):
    compiler = build.compiler_command()
    assert compiler is not None
    key = build.cache_key({"k.c": b"int f(void);"}, compiler, build.FLAGS)
    assert build.cache_key({"k.c": "int f(void);"}, compiler, build.FLAGS) == key  # text or bytes
    assert build.cache_key({"k.c": b"int g(void);"}, compiler, build.FLAGS) != key
    assert build.cache_key({"k.c": b"int f(void);", "k.h": b""}, compiler, build.FLAGS) != key
    assert build.cache_key({"k.c": b"int f(void);"}, compiler, (*build.FLAGS, "-O3")) != key
    assert build.cache_key({"k.c": b"int f(void);"}, [*compiler, "-m64"], build.FLAGS) != key
    assert build.cache_key({"k.c": b"int f(void);"}, compiler, build.FLAGS, ["abi 2"]) != key
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert build.cache_dir() == tmp_path / "rover-toolkit" / "native"
