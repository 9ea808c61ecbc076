"""Benchmark 2: environment steps per second per core, indoor scenario (target >= 5000).

``python bench/bench_env_steps.py [--quick]``

One process, one core: ``RoverIndoorEnv`` stepped by an open-loop wandering policy (forward at
0.7, random turns), episode resets included (evolution pays them too), floors 0-4 built before
the timing (they are cached per process, as in evolution). Layouts: the full 720-ray LIDAR and
16 pooled sectors, beacons. Baseline in the same run: the same env with the LIDAR replaced by
``sim.lidar.pymunk_scan`` (one pymunk query per ray), i.e. what the env would cost without the
batched caster. Times are process CPU seconds; runs are interleaved in chunks so that both see
the same machine load. ``sensors`` is the share of the step spent in ``SensorSuite.observe``
(LIDAR included); the rest is pymunk stepping, rover control, fitness and bookkeeping.

``--proposed`` adds, after the table, both layouts as they are and with ``SensorLayout.tilt``
cached, interleaved (a change proposed for sim/layout.py or sim/envs/indoor.py, which this
benchmark does not own: the env evaluates ``layout.tilt`` every step, and that builds the tuple
of all input names).

The ``rays_needed`` line sets ``env.unwrapped.sensors.rays_needed`` after each reset, which is
what the env would do for a pruned genome that reads 16 of the 720 rays (the env does not take
``used_inputs`` yet).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from sim.envs.indoor import RoverIndoorEnv, indoor_world
from sim.layout import make_layout
from sim.lidar import pymunk_scan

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


def _rays16(env: RoverIndoorEnv) -> None:
    mask = np.zeros(env.layout.lidar_rays, dtype=bool)
    mask[::45] = True
    env.sensors.rays_needed = mask


def _cached_tilt_property() -> property:
    """Bench-only stand-in for the proposed change: ``tilt`` computed once per layout object."""
    from sim.layout import SensorLayout

    compute = SensorLayout.tilt.fget
    cache: dict[int, tuple[object, bool]] = {}

    def tilt(layout: SensorLayout) -> bool:
        hit = cache.get(id(layout))
        if hit is None or hit[0] is not layout:
            hit = cache[id(layout)] = (layout, bool(compute(layout)))
        return hit[1]

    return property(tilt)


def _proposed(fast_steps: int, chunks: int) -> None:
    """Each layout as is and with ``tilt`` cached, interleaved chunk by chunk (same load)."""
    from sim.layout import SensorLayout

    original = SensorLayout.__dict__["tilt"]
    cached = _cached_tilt_property()
    for label, sectors, seed in (("720 rays", None, 6), ("16 sectors", 16, 7)):
        pair = {"as is": _Runner(sectors, None, seed), "tilt cached": _Runner(sectors, None, seed)}
        for runner in pair.values():
            runner.run(50)
            runner.cpu, runner.steps = 0.0, 0
        try:
            for _ in range(chunks):
                for name, runner in pair.items():
                    SensorLayout.tilt = cached if name == "tilt cached" else original  # type: ignore[method-assign]
                    runner.run(fast_steps // chunks)
        finally:
            SensorLayout.tilt = original  # type: ignore[method-assign]
        base, new = pair["as is"].rate, pair["tilt cached"].rate
        print(f"proposed: {label:10s} as is {base:6.0f} steps/s, with layout.tilt cached {new:6.0f} steps/s "
              f"({new / base:.2f}x)   target >= {TARGET:.0f}: {'met' if new >= TARGET else 'NOT met'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (~20 s)")
    parser.add_argument("--proposed", action="store_true", help="also time the env with layout.tilt cached")
    args = parser.parse_args(argv)
    fast_steps = 2000 if args.quick else 8000
    slow_steps = 150 if args.quick else 500
    chunks = 4
    for seed in range(FLOORS):
        indoor_world(seed)
    runners = {
        "720 rays": _Runner(None, None, 1),
        "16 sectors": _Runner(16, None, 2),
        "720 rays, rays_needed 16": _Runner(None, _rays16, 3),
        "baseline 720 rays, pymunk per-ray LIDAR": _Runner(None, _use_pymunk, 4),
        "baseline 16 sectors, pymunk per-ray LIDAR": _Runner(16, _use_pymunk, 5),
    }
    for runner in runners.values():  # warm-up: first steps, caches, allocator
        runner.run(50)
        runner.cpu = 0.0
        runner.steps = 0
    for _ in range(chunks):
        for label, runner in runners.items():
            runner.run((slow_steps if label.startswith("baseline") else fast_steps) // chunks)
    for runner in runners.values():
        runner.run_sensor_split(100 if args.quick else 300)

    print("env steps/s per core (CPU time), indoor, beacons, wandering policy, resets included")
    base = {"720 rays": runners["baseline 720 rays, pymunk per-ray LIDAR"].rate,
            "16 sectors": runners["baseline 16 sectors, pymunk per-ray LIDAR"].rate}
    for label, runner in runners.items():
        line = f"{label:42s} {runner.rate:8.0f} steps/s   sensors {100 * runner.split:4.0f}% of a step"
        if not label.startswith("baseline"):
            ref = base["16 sectors" if "sectors" in label else "720 rays"]
            line += f"   {runner.rate / ref:5.1f}x baseline"
            line += f"   target >= {TARGET:.0f}: {'met' if runner.rate >= TARGET else 'NOT met'}"
        print(line)
    if args.proposed:
        _proposed(fast_steps, 2 * chunks)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
