"""Benchmark 2: environment steps per second per core, indoor scenario (target >= 5000).

``python bench/bench_env_steps.py [--quick]``

One process, one core: ``RoverIndoorEnv`` stepped by an open-loop wandering policy (forward at
0.7, random turns), episode resets included (evolution pays them too), floors 0-4 built before
the timing (they are cached per process, as in evolution). Layouts: the full 720-ray LIDAR and
16 pooled sectors, beacons. The target is for full sensors (720 rays) with the env as shipped,
i.e. the compiled LIDAR kernel when it can be built.

Measured in the same run, interleaved in chunks so that all see the same machine load:

* the env as shipped (native LIDAR kernel);
* the same env with the numpy caster (``FastLidar(native=False)``, what ``ROVER_NATIVE=0`` or a
  machine without a C compiler runs);
* the baseline: the LIDAR replaced by ``sim.lidar.pymunk_scan`` (one pymunk query per ray), i.e.
  what the env would cost without a batched caster.

Times are process CPU seconds. ``sensors`` is the share of the step spent in
``SensorSuite.observe`` (LIDAR included); the rest is pymunk stepping, rover control, fitness and
bookkeeping. The ``rays_needed`` line sets ``env.unwrapped.sensors.rays_needed`` after each
reset, which is what the env would do for a pruned genome that reads 16 of the 720 rays.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from sim.envs.indoor import RoverIndoorEnv, indoor_world
from sim.layout import make_layout
from sim.lidar import FastLidar, pymunk_scan

TARGET = 5000.0
FLOORS = 5


class _PymunkLidar:
    """Stands in for ``FastLidar`` in a ``SensorSuite``: every scan is per-ray pymunk queries."""

    def __init__(self, env: RoverIndoorEnv) -> None:
        self.env = env
        self.rays = env.layout.lidar_rays
        self.range_m = env.layout.lidar_range_m

    def scan(self, x: float, y: float, theta: float, dynamic_segments: object = None,
             rays_needed: object = None, dynamic_boxes: object = None) -> np.ndarray:
        return pymunk_scan(self.env.physics.space, x, y, theta, self.rays, self.range_m)


class _Runner:
    """Keeps one env (and its episode state) alive across timed chunks."""

    def __init__(self, sectors: int | None, after_reset: Callable[[RoverIndoorEnv], None] | None, seed: int) -> None:
        self.env = RoverIndoorEnv(layout=make_layout(lidar_sectors=sectors))
        self.after_reset = after_reset
        self.rng = np.random.default_rng(seed)
        self.episode = 0
        self.steps = 0
        self.cpu = 0.0
        self.sensor_cpu = 0.0
        self._reset()
        suite_observe = type(self.env.sensors).observe

        def timed_observe(suite: object, physics: object, visited: object) -> np.ndarray:
            t0 = time.process_time()
            out = suite_observe(suite, physics, visited)
            self.sensor_cpu += time.process_time() - t0
            return out

        self._timed_observe = timed_observe

    def _reset(self) -> None:
        self.env.reset(seed=self.episode % FLOORS)
        if self.after_reset is not None:
            self.after_reset(self.env)

    def run(self, steps: int) -> None:
        env = self.env
        actions = np.column_stack([np.full(steps, 0.7), self.rng.uniform(-0.3, 0.3, steps)])
        t0 = time.process_time()
        for action in actions:
            _obs, _r, terminated, truncated, _info = env.step(action)
            if terminated or truncated:
                self.episode += 1
                self._reset()
        self.cpu += time.process_time() - t0
        self.steps += steps

    def run_sensor_split(self, steps: int) -> None:
        """A short extra run with ``observe`` timed (not part of the steps/s figure)."""
        sensors = self.env.sensors
        cls = type(sensors)
        original = cls.observe
        cls.observe = self._timed_observe  # type: ignore[method-assign]
        try:
            cpu, n = self.cpu, self.steps
            self.run(steps)
            self.split = self.sensor_cpu / (self.cpu - cpu)
            self.cpu, self.steps = cpu, n
        finally:
            cls.observe = original  # type: ignore[method-assign]

    @property
    def rate(self) -> float:
        return self.steps / self.cpu


def _use_pymunk(env: RoverIndoorEnv) -> None:
    env.sensors.lidar = _PymunkLidar(env)


def _use_numpy(env: RoverIndoorEnv) -> None:
    lidar = env.sensors.lidar
    if lidar.native:  # (sensors are rebuilt only when the floor changes)
        env.sensors.lidar = FastLidar(env.world.static_segments(), lidar.rays, lidar.range_m, native=False)


def _rays16(env: RoverIndoorEnv) -> None:
    mask = np.zeros(env.layout.lidar_rays, dtype=bool)
    mask[::45] = True
    env.sensors.rays_needed = mask


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (~20 s)")
    args = parser.parse_args(argv)
    fast_steps = 3000 if args.quick else 12000
    slow_steps = 150 if args.quick else 500
    chunks = 4
    for seed in range(FLOORS):
        indoor_world(seed)
    runners = {
        "720 rays": _Runner(None, None, 1),
        "16 sectors": _Runner(16, None, 2),
        "720 rays, rays_needed 16": _Runner(None, _rays16, 3),
        "720 rays, numpy LIDAR": _Runner(None, _use_numpy, 1),
        "16 sectors, numpy LIDAR": _Runner(16, _use_numpy, 2),
        "baseline 720 rays, pymunk per-ray LIDAR": _Runner(None, _use_pymunk, 4),
        "baseline 16 sectors, pymunk per-ray LIDAR": _Runner(16, _use_pymunk, 5),
    }
    native = runners["720 rays"].env.sensors.lidar.native
    for runner in runners.values():  # warm-up: first steps, caches, allocator
        runner.run(50)
        runner.cpu = 0.0
        runner.steps = 0
    for _ in range(chunks):
        for label, runner in runners.items():
            runner.run((slow_steps if label.startswith("baseline") else fast_steps) // chunks)
    for runner in runners.values():
        runner.run_sensor_split(100 if args.quick else 300)

    print("env steps/s per core (CPU time), indoor, beacons, wandering policy, resets included; "
          f"LIDAR kernel: {'native' if native else 'NOT available (numpy)'}")
    base = {"720 rays": runners["baseline 720 rays, pymunk per-ray LIDAR"].rate,
            "16 sectors": runners["baseline 16 sectors, pymunk per-ray LIDAR"].rate}
    numpy_rate = {"720 rays": runners["720 rays, numpy LIDAR"].rate,
                  "16 sectors": runners["16 sectors, numpy LIDAR"].rate}
    for label, runner in runners.items():
        line = f"{label:42s} {runner.rate:8.0f} steps/s   sensors {100 * runner.split:4.0f}% of a step"
        if not label.startswith("baseline"):
            key = "16 sectors" if "sectors" in label else "720 rays"
            line += f"   {runner.rate / base[key]:5.1f}x pymunk baseline"
            if "numpy" not in label:
                line += f"   {runner.rate / numpy_rate[key]:4.2f}x numpy LIDAR"
        print(line)
    rate = runners["720 rays"].rate
    print(f"target: full sensors (720 rays) >= {TARGET:.0f} steps/s: {'PASS' if rate >= TARGET else 'FAIL'} "
          f"({rate:.0f} steps/s; numpy LIDAR {numpy_rate['720 rays']:.0f}, "
          f"pymunk per-ray LIDAR {base['720 rays']:.0f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
