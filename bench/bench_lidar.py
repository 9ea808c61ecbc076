"""Benchmark 1: LIDAR scans per second, fast caster vs one pymunk query per ray (target >= 50x).

``python bench/bench_lidar.py [--quick] [--floors N]``

All casters scan the same poses on the same ``pymunk.Space`` (indoor floors, the patrolling box
where pymunk has it). The baseline is ``sim.lidar.pymunk_scan``: 720
``space.segment_query_first`` calls per scan, what a LIDAR costs without a batched caster.
The target applies to ``FastLidar.scan`` for one pose (what the one-rover env calls every
step), which runs in the compiled kernel (``sim/native/lidar_kernel.c``) when it can be built;
the numpy caster (``ROVER_NATIVE=0``, and the fallback without a C compiler) is timed in the
same run for comparison.

Times are process CPU seconds (``time.process_time``): the machine is shared, and CPU time
moves less with other people's load than wall time. All casters are measured in interleaved
chunks so they see the same load. A floor's per-cell culling table is built lazily (~30 us a
cell, once per floor and process, as in evolution); every pose is scanned once before the
timing so that cost is not counted (random poses all over a floor would otherwise build a cell
almost every scan, which a driving rover does not). Checked on every pose: the native ranges
equal the numpy ranges bit for bit, and the largest difference to pymunk over all rays is
printed (the contract is 1 mm). Exit status 1 if either check fails; the target line says PASS
or FAIL.

Printed lines: the baseline, the native single scan and its ratio, the numpy single scan, then
what the options give (native): ``scan_many`` (a batch of poses per call, for lock-step
population evaluation) and ``rays_needed`` (a pruned controller that reads only some rays).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np

from sim.envs.indoor import indoor_world
from sim.lidar import FastLidar, box_segments, pymunk_scan
from sim.physics import WorldPhysics

TARGET = 50.0


def _poses(rng: np.random.Generator, world_w: float, world_h: float, count: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0.5, world_w - 0.5, count), rng.uniform(0.5, world_h - 0.5, count),
                            rng.uniform(-math.pi, math.pi, count)])


def _timed(fn: Callable[..., None], *args: object) -> float:
    t0 = time.process_time()
    fn(*args)
    return time.process_time() - t0


def _singles(caster: FastLidar, part: np.ndarray, boxes: np.ndarray, needed: np.ndarray | None = None) -> None:
    for x, y, theta in part:
        caster.scan(x, y, theta, dynamic_boxes=boxes, rays_needed=needed)


def _batches(caster: FastLidar, part: np.ndarray, dynamic: np.ndarray) -> None:
    for k in range(0, len(part), 8):
        caster.scan_many(part[k:k + 8], dynamic)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer floors and poses (~10 s)")
    parser.add_argument("--floors", type=int, default=None)
    args = parser.parse_args(argv)
    floors = args.floors or (2 if args.quick else 6)
    fast_poses = 300 if args.quick else 1500  # per floor
    slow_poses = 15 if args.quick else 60  # per floor
    chunks = 3 if args.quick else 5
    rng = np.random.default_rng(2026)

    t = dict.fromkeys(("native", "numpy", "batch", "need16", "need64", "pymunk"), 0.0)
    fast_n = slow_n = 0
    worst = 0.0
    identical = True
    mask16 = np.zeros(720, dtype=bool)
    mask16[::45] = True  # 16 evenly spread rays, as a pruned genome might keep
    mask64 = np.zeros(720, dtype=bool)
    mask64[np.random.default_rng(1).choice(720, 64, replace=False)] = True
    native_on = True
    for seed in range(floors):
        world = indoor_world(seed)
        physics = WorldPhysics(world)
        for _ in range(int(rng.integers(0, 40))):  # move the patrolling box somewhere
            physics.step(np.zeros(2), 0.1)
        boxes = physics.obstacle_boxes()
        dynamic = box_segments(boxes)
        lidar = FastLidar(world.static_segments(), 720, 10.0)
        numpy_lidar = FastLidar(world.static_segments(), 720, 10.0, native=False)
        native_on = native_on and lidar.native
        poses = _poses(rng, world.width, world.height, fast_poses)
        ref_poses = poses[:slow_poses]
        for x, y, theta in poses:  # build the floor's cells (once per floor and process) and check bits
            a = lidar.scan(x, y, theta, dynamic_boxes=boxes)
            b = numpy_lidar.scan(x, y, theta, dynamic_boxes=boxes)
            identical = identical and np.array_equal(a.view(np.int64), b.view(np.int64))
        identical = identical and np.array_equal(lidar.scan_many(poses[:64], dynamic).view(np.int64),
                                                 numpy_lidar.scan_many(poses[:64], dynamic).view(np.int64))

        for c in range(chunks):
            part = poses[c::chunks]
            t["native"] += _timed(_singles, lidar, part, boxes)
            t["numpy"] += _timed(_singles, numpy_lidar, part, boxes)
            t["batch"] += _timed(_batches, lidar, part, dynamic)
            t["need16"] += _timed(_singles, lidar, part, boxes, mask16)
            t["need64"] += _timed(_singles, lidar, part, boxes, mask64)
            fast_n += len(part)
            ref = ref_poses[c::chunks]
            t0 = time.process_time()
            slow = [pymunk_scan(physics.space, x, y, theta, 720, 10.0) for x, y, theta in ref]
            t["pymunk"] += time.process_time() - t0
            slow_n += len(ref)
            for (x, y, theta), expect in zip(ref, slow, strict=True):
                worst = max(worst, float(np.max(np.abs(lidar.scan(x, y, theta, dynamic_boxes=boxes) - expect))))

    slow = t["pymunk"] / slow_n
    fast = t["native"] / fast_n
    ratio = slow / fast
    kind = "native kernel" if native_on else "numpy (kernel NOT available)"
    print(f"floors {floors}, {fast_n} scans per caster, {slow_n} pymunk scans (720 rays, 10 m, CPU time)")
    print(f"baseline  pymunk segment_query_first per ray: {slow * 1e6:8.0f} us/scan  {1 / slow:8.0f} scans/s")
    print(f"fast      FastLidar.scan, one pose ({kind}): {fast * 1e6:6.1f} us/scan  {1 / fast:8.0f} scans/s"
          f"  ratio {ratio:6.1f}x")
    per = t["numpy"] / fast_n
    print(f"compare   FastLidar.scan, one pose, numpy caster: {per * 1e6:6.1f} us/scan  {1 / per:8.0f} scans/s"
          f"  ratio {slow / per:6.1f}x  (native {per / fast:.1f}x faster)")
    for label, key in (("scan_many, 8 poses per call", "batch"), ("rays_needed, 16 of 720 rays", "need16"),
                       ("rays_needed, 64 of 720 rays", "need64")):
        per = t[key] / fast_n
        print(f"option    {label + ':':34s}  {per * 1e6:8.1f} us/scan  {1 / per:8.0f} scans/s  ratio {slow / per:6.1f}x")
    print(f"agreement with pymunk: max |fast - pymunk| over {slow_n} x 720 rays = {worst:.2e} m (contract 1e-3)")
    print(f"native vs numpy ranges: {'bit-identical' if identical else 'DIFFERENT'} on every pose")
    print(f"target: single-pose scan >= {TARGET:.0f}x pymunk: {'PASS' if ratio >= TARGET else 'FAIL'} ({ratio:.1f}x)")
    return 0 if worst < 1e-3 and identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
