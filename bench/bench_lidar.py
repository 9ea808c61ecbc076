"""Benchmark 1: LIDAR scans per second, fast caster vs one pymunk query per ray (target >= 50x).

``python bench/bench_lidar.py [--quick]``

Both casters scan the same poses on the same ``pymunk.Space`` (indoor floors, the patrolling box
where pymunk has it). The baseline is ``sim.lidar.pymunk_scan``: 720
``space.segment_query_first`` calls per scan, what a LIDAR costs without a batched caster.
Times are process CPU seconds (``time.process_time``): the machine is shared, and CPU time
moves less with other people's load than wall time. The two are measured in interleaved
chunks so both see the same load. Every pose is also checked: the largest difference to pymunk
over all rays is printed (the contract is 1 mm).

Printed lines: the single-scan ratio (what the one-rover env gets), then what the options give:
``scan_many`` (a batch of poses per call, for lock-step population evaluation) and
``rays_needed`` (a pruned controller that reads only some rays).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sim.envs.indoor import indoor_world
from sim.lidar import FastLidar, box_segments, pymunk_scan
from sim.physics import WorldPhysics

TARGET = 50.0


def _poses(rng: np.random.Generator, world_w: float, world_h: float, count: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0.5, world_w - 0.5, count), rng.uniform(0.5, world_h - 0.5, count),
                            rng.uniform(-math.pi, math.pi, count)])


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

    fast_s = slow_s = batch_s = need16_s = need64_s = 0.0
    fast_n = slow_n = 0
    worst = 0.0
    mask16 = np.zeros(720, dtype=bool)
    mask16[::45] = True  # 16 evenly spread rays, as a pruned genome might keep
    mask64 = np.zeros(720, dtype=bool)
    mask64[np.random.default_rng(1).choice(720, 64, replace=False)] = True
    for seed in range(floors):
        world = indoor_world(seed)
        physics = WorldPhysics(world)
        for _ in range(int(rng.integers(0, 40))):  # move the patrolling box somewhere
            physics.step(np.zeros(2), 0.1)
        boxes = physics.obstacle_boxes()
        dynamic = box_segments(boxes)
        lidar = FastLidar(world.static_segments(), 720, 10.0)
        poses = _poses(rng, world.width, world.height, fast_poses)
        ref_poses = poses[:slow_poses]
        for p in poses[:50]:  # warm the per-cell tables (built once per floor, then cached)
            lidar.scan(*p, dynamic_boxes=boxes)
        for c in range(chunks):
            part = poses[c::chunks]
            t0 = time.process_time()
            for x, y, theta in part:
                lidar.scan(x, y, theta, dynamic_boxes=boxes)
            fast_s += time.process_time() - t0
            fast_n += len(part)
            t0 = time.process_time()
            for k in range(0, len(part), 8):
                lidar.scan_many(part[k:k + 8], dynamic)
            batch_s += time.process_time() - t0
            t0 = time.process_time()
            for x, y, theta in part:
                lidar.scan(x, y, theta, dynamic_boxes=boxes, rays_needed=mask16)
            need16_s += time.process_time() - t0
            t0 = time.process_time()
            for x, y, theta in part:
                lidar.scan(x, y, theta, dynamic_boxes=boxes, rays_needed=mask64)
            need64_s += time.process_time() - t0
            ref = ref_poses[c::chunks]
            t0 = time.process_time()
            slow = [pymunk_scan(physics.space, x, y, theta, 720, 10.0) for x, y, theta in ref]
            slow_s += time.process_time() - t0
            slow_n += len(ref)
            for (x, y, theta), expect in zip(ref, slow, strict=True):
                worst = max(worst, float(np.max(np.abs(lidar.scan(x, y, theta, dynamic_boxes=boxes) - expect))))

    fast = fast_s / fast_n
    slow = slow_s / slow_n
    ratio = slow / fast
    print(f"floors {floors}, {fast_n} fast scans, {slow_n} pymunk scans (720 rays, 10 m, CPU time)")
    print(f"baseline  pymunk segment_query_first per ray: {slow * 1e6:8.0f} us/scan  {1 / slow:8.0f} scans/s")
    print(f"fast      FastLidar.scan (one pose):          {fast * 1e6:8.1f} us/scan  {1 / fast:8.0f} scans/s"
          f"  ratio {ratio:5.1f}x  (target >= {TARGET:.0f}x: {'met' if ratio >= TARGET else 'NOT met'})")
    for label, seconds in (("scan_many, 8 poses per call", batch_s), ("rays_needed, 16 of 720 rays", need16_s),
                           ("rays_needed, 64 of 720 rays", need64_s)):
        per = seconds / fast_n
        print(f"option    {label + ':':34s}  {per * 1e6:8.1f} us/scan  {1 / per:8.0f} scans/s  ratio {slow / per:5.1f}x")
    print(f"agreement with pymunk: max |fast - pymunk| over {slow_n} x 720 rays = {worst:.2e} m (contract 1e-3)")
    return 0 if worst < 1e-3 else 1


if __name__ == "__main__":
    raise SystemExit(main())
