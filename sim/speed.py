"""Measure the simulator's speed: ``python -m sim.speed``.

Prints env steps per second for the full 720-ray layout and a 16-sector layout, and the time of
one 720-ray scan with the fast caster against pymunk's per-ray queries. CPU time is reported
(``time.process_time``) so other load on a shared machine disturbs the figures less.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim.envs.indoor import indoor_world
from sim.layout import make_layout
from sim.lidar import FastLidar, box_segments, pymunk_scan
from sim.physics import WorldPhysics
from sim.scenarios import get_scenario


def env_steps_per_second(lidar_sectors: int | None, goal_mode: str = "beacons", steps: int = 4000,
                         seeds: int = 5, scenario: str = "indoor") -> float:
    """Steps/s of a wandering policy, episode resets included (they are part of the cost).

    Map generation happens before the timing starts: evolution replays the same few maps, so it is
    paid once per process, not per episode. The LIDAR's culling cells are built lazily as the rover
    first reaches them (~30 µs each), inside the timing, which is well under 1% of it.
    """
    cls = get_scenario(scenario).env_class()
    env = cls(layout=make_layout(scenario, lidar_sectors=lidar_sectors, goal_mode=goal_mode))
    rng = np.random.default_rng(0)
    actions = np.column_stack([np.full(steps, 0.7), rng.uniform(-0.3, 0.3, steps)])
    for seed in range(seeds):  # build and cache the maps outside the timing
        if scenario == "indoor":
            indoor_world(seed)
        else:
            env.reset(seed=seed)
    env.reset(seed=0)
    episode = 0
    start = time.process_time()
    for action in actions:
        _obs, _r, terminated, truncated, _info = env.step(action)
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode % seeds)
    return steps / (time.process_time() - start)


def scan_times(poses: int = 300, reference_poses: int = 20, native: bool | None = None) -> tuple[float, float]:
    """(fast, pymunk) seconds per 720-ray scan over random poses on floor 1.

    ``native`` picks the caster as ``FastLidar`` does (None: the compiled kernel when it can be
    built, False: numpy). The floor's culling cells are built before the timing (once per floor
    and process)."""
    world = indoor_world(1)
    physics = WorldPhysics(world)
    lidar = FastLidar(world.static_segments(), 720, 10.0, native=native)
    dynamic = box_segments(physics.obstacle_boxes())
    rng = np.random.default_rng(1)
    sample = np.column_stack([rng.uniform(1, 39, poses), rng.uniform(1, 29, poses), rng.uniform(-3, 3, poses)])
    for x, y, theta in sample:  # build the cells
        lidar.scan(x, y, theta, dynamic)
    start = time.process_time()
    for x, y, theta in sample:
        lidar.scan(x, y, theta, dynamic)
    fast = (time.process_time() - start) / poses
    start = time.process_time()
    for x, y, theta in sample[:reference_poses]:
        pymunk_scan(physics.space, x, y, theta, 720, 10.0)
    slow = (time.process_time() - start) / reference_poses
    return fast, slow


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--field", action="store_true", help="also time RoverRescue-v0 and RoverInspection-v0")
    args = parser.parse_args(argv)
    fast, slow = scan_times()
    numpy_fast, _ = scan_times(native=False)
    print(f"lidar 720-ray scan: fast {fast * 1e6:.0f} us, numpy caster {numpy_fast * 1e6:.0f} us, "
          f"pymunk per-ray {slow * 1e6:.0f} us ({slow / fast:.0f}x)")
    for sectors, goal in ((None, "beacons"), (16, "beacons"), (16, "vector")):
        rate = env_steps_per_second(sectors, goal, args.steps)
        label = "720 rays" if sectors is None else f"{sectors} sectors"
        print(f"env steps/s ({label}, {goal}): {rate:.0f}")
    if args.field:
        for scenario in ("rescue", "inspection"):
            for sectors in (None, 16):
                rate = env_steps_per_second(sectors, "beacons", args.steps, seeds=2, scenario=scenario)
                label = "720 rays" if sectors is None else f"{sectors} sectors"
                print(f"{scenario} env steps/s ({label}, beacons, tilt): {rate:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
