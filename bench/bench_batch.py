"""Benchmark: rover-steps per second per core of the batched engine (sim/batch.py) against the
reference env, measured in the same run (issue 22's target: >= 10x, indoor, 720 rays, B = 100).

``python bench/bench_batch.py [--quick] [--breakdown] [--recipes | --only-recipes]``

* **engine vs reference**, per scenario (indoor, rescue, inspection), 720 rays, B = 100 rovers on
  one map (seed 0), episode resets included (to the same map, as evolution replays its maps);
  the engine twice: ``step`` (per-step infos, what the vector envs need) and ``step_lean`` (final
  infos only, what evolution and evaluation use).
  Every rover drives an open-loop wander (forward 0.7, a random turn in [-0.3, 0.3] each step),
  the same action streams for both, so both run the very same episodes (checked: the summed
  rewards must be equal bit for bit). The reference is B ``gymnasium.make`` envs (unwrapped)
  stepped one after another with those streams.
* **vector env**: ``RoverVectorEnv("RoverIndoor-v0", 16)`` (default layout, NextStep autoreset,
  floors drawn from five cached ones; the engine's lean step, each env's per-step info built by
  ``BatchEngine.lean_info``) against one reference env, env-steps per second.

Times are process CPU seconds, engine and reference interleaved in chunks so both see the same
machine load. ``--breakdown`` adds, per scenario, where the engine's time goes (wall clock of
each phase in a separate short run: the native calls, the Python around them, the env's own
per-rover bookkeeping, resets).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import sim  # noqa: F401
from sim.batch import BatchEngine
from sim.envs.indoor import indoor_world
from sim.layout import make_layout
from sim.scenarios import SCENARIO_ENV_IDS
from sim.vector_env import RoverVectorEnv

IDS = SCENARIO_ENV_IDS


def _actions(rng: np.random.Generator, steps: int, rovers: int) -> np.ndarray:
    a = np.empty((steps, rovers, 2))
    a[..., 0] = 0.7
    a[..., 1] = rng.uniform(-0.3, 0.3, (steps, rovers))
    return a


class _Reference:
    def __init__(self, env_id: str, rovers: int, layout: object, **kwargs: object) -> None:
        self.envs = [gym.make(env_id, layout=layout, **kwargs).unwrapped for _ in range(rovers)]
        for env in self.envs:
            env.reset(seed=0)
        self.cpu = 0.0
        self.steps = 0
        self.total = 0.0

    def run(self, actions: np.ndarray) -> None:
        t0 = time.process_time()
        total = 0.0
        for row in actions:
            for env, action in zip(self.envs, row, strict=True):
                _o, r, term, trunc, _i = env.step(action)
                total += r
                if term or trunc:
                    env.reset(seed=0)
        self.cpu += time.process_time() - t0
        self.steps += actions.shape[0] * actions.shape[1]
        self.total += total


class _Engine:
    def __init__(self, env_id: str, rovers: int, layout: object, lean: bool = False, **kwargs: object) -> None:
        self.engine = BatchEngine.make(env_id, rovers, layout=layout, **kwargs)
        self.engine.reset_all([0] * rovers)
        self.lean = lean
        self.cpu = 0.0
        self.steps = 0
        self.total = 0.0

    def run(self, actions: np.ndarray) -> None:
        engine = self.engine
        t0 = time.process_time()
        total = 0.0
        step = engine.step_lean if self.lean else engine.step
        for row in actions:
            out = step(row)
            rewards = out.rewards.tolist()  # (Python floats: the same additions, no numpy scalars)
            ends = (out.terminated | out.truncated).tolist()
            for b in range(engine.num):  # the same summation order as the reference loop
                total += rewards[b]
                if ends[b]:
                    engine.reset(b, seed=0)
        self.cpu += time.process_time() - t0
        self.steps += actions.shape[0] * actions.shape[1]
        self.total += total


# ``--recipes``: the env settings of the shipped recipes (champions/rescue.toml, champions/inspection.toml:
# goal-progress shaping, the inspection goal vector) and of the next indoor recipe's on-board inputs;
# each still casts 720 rays (pooled into sectors). Before lean mode ran them, step_lean was step.
RECIPES = {
    "rescue.toml": ("rescue", {"max_time_s": 600.0, "goal_progress": 10.0, "collision_penalty": 50.0,
                               "charge_early_end": True, "exploration_cap": 400},
                    {"lidar_sectors": 16, "lidar_range_m": 3.0, "lidar_encoding": "proximity",
                     "pooled_beacons": True}),
    "inspection.toml": ("inspection", {"max_time_s": 600.0, "goal_progress": 10.0, "collision_penalty": 50.0},
                        {"goal_mode": "vector", "lidar_sectors": 4, "lidar_range_m": 1.5,
                         "lidar_encoding": "proximity"}),
    "indoor-onboard": ("indoor", {"goal_progress": 10.0},
                       {"home_vector": True, "mission_clock": True, "targets_left": True}),
}


def bench_scenario(scenario: str, rovers: int, steps: int, chunks: int, layout: object = None,
                   **kwargs: object) -> tuple[float, float, float]:
    """Rover-steps per CPU second: reference, engine ``step``, engine ``step_lean`` (720 rays, one
    input per ray, unless ``layout``; ``kwargs``: further env keywords, the same for all three)."""
    layout = make_layout(scenario, lidar_sectors=None) if layout is None else layout
    ref = _Reference(IDS[scenario], rovers, layout, **kwargs)
    eng = _Engine(IDS[scenario], rovers, layout, **kwargs)
    lean = _Engine(IDS[scenario], rovers, layout, lean=True, **kwargs)
    rng = np.random.default_rng(7)
    warm = _actions(rng, 3, rovers)
    for runner in (ref, eng, lean):
        runner.run(warm)
        runner.cpu, runner.steps = 0.0, 0
    for _ in range(chunks):
        actions = _actions(rng, steps // chunks, rovers)
        for runner in (ref, eng, lean):
            runner.run(actions)
    for name, runner in (("engine", eng), ("lean engine", lean)):
        if float(ref.total).hex() != float(runner.total).hex():
            raise SystemExit(f"{scenario}: {name} and reference episodes differ ({ref.total!r} vs {runner.total!r})")
    return ref.steps / ref.cpu, eng.steps / eng.cpu, lean.steps / lean.cpu


def _five_floors(seed: int) -> object:
    """Autoresets draw a new floor number each time: five cached floors, as evolution replays its
    maps (otherwise a floor's generation, ~30 ms, is most of what a reset-heavy run measures)."""
    return indoor_world(seed % 5)


def bench_vector(num_envs: int, steps: int, chunks: int) -> tuple[float, float]:
    vec = RoverVectorEnv("RoverIndoor-v0", num_envs, world_factory=_five_floors)
    vec.reset(seed=0)
    one = gym.make("RoverIndoor-v0", world_factory=_five_floors).unwrapped
    one.reset(seed=0)
    rng = np.random.default_rng(3)
    cpu_v = cpu_1 = 0.0
    n_v = n_1 = 0
    for _ in range(chunks):
        actions = _actions(rng, steps // chunks, num_envs)
        t0 = time.process_time()
        for row in actions:
            vec.step(row)
        cpu_v += time.process_time() - t0
        n_v += actions.shape[0] * num_envs
        t0 = time.process_time()
        for row in actions.reshape(-1, 2)[: actions.shape[0] * num_envs]:
            _o, _r, term, trunc, _i = one.step(row)
            if term or trunc:
                one.reset()
        cpu_1 += time.process_time() - t0
        n_1 += actions.shape[0] * num_envs
    return n_1 / cpu_1, n_v / cpu_v


def breakdown(scenario: str, rovers: int, steps: int) -> dict[str, float]:
    """Wall microseconds per rover-step of each phase of ``BatchEngine.step`` (short run)."""
    eng = _Engine(IDS[scenario], rovers, make_layout(scenario, lidar_sectors=None))
    engine = eng.engine
    kern = engine._kernel
    names = ("physics kernel (substeps, obstacles, cpSpaceStep)", "set-points and glue (Python)",
             "LIDAR kernel", "LIDAR arguments (Python)", "observation kernel", "observation arguments (Python)",
             "env bookkeeping, info (Python)", "resets", "engine rest")
    times = dict.fromkeys(names, 0.0)

    def timed(name: str, fn: object) -> object:
        def wrapper(*args: object) -> object:
            t0 = time.perf_counter()
            out = fn(*args)  # type: ignore[operator]
            times[name] += time.perf_counter() - t0
            return out
        return wrapper

    native_physics, scan_batch, observe_batch = kern.physics, kern.scan_batch, kern.observe_batch
    kern.physics = timed(names[0], native_physics)
    kern.scan_batch = timed(names[2], scan_batch)
    kern.observe_batch = timed(names[4], observe_batch)
    engine._native_step = timed(names[1], engine._native_step)
    engine._scan_all = timed(names[3], engine._scan_all)
    engine._observe_all = timed(names[5], engine._observe_all)
    for env in engine.envs:
        env._after_physics = timed(names[6], env._after_physics)
    engine.reset = timed(names[7], engine.reset)
    rng = np.random.default_rng(11)
    try:
        eng.run(_actions(rng, 3, rovers))
        for key in times:
            times[key] = 0.0
        actions = _actions(rng, steps, rovers)
        t0 = time.perf_counter()
        eng.run(actions)
        wall = time.perf_counter() - t0
    finally:
        kern.physics, kern.scan_batch, kern.observe_batch = native_physics, scan_batch, observe_batch
    # nested phases: _native_step > (physics kernel, _scan_all > (LIDAR kernel, _observe_all > kernel))
    times[names[1]] -= times[names[0]] + times[names[3]]
    times[names[3]] -= times[names[2]] + times[names[5]]
    times[names[5]] -= times[names[4]]
    times["engine rest"] = wall - sum(times.values())
    n = steps * rovers
    out = {k: v / n * 1e6 for k, v in times.items()}
    out["total"] = wall / n * 1e6
    return out


def breakdown_lean(scenario: str, rovers: int, steps: int) -> dict[str, float]:
    """CPU microseconds per rover-step of each phase of ``BatchEngine.step_lean`` (short run; this
    thread's CPU time, in Python and in the kernel's optional phase timers, so the other
    processes on a shared machine do not count; the timers add ~0.1-0.3 us to the phases)."""
    eng = _Engine(IDS[scenario], rovers, make_layout(scenario, lidar_sectors=None), lean=True)
    engine = eng.engine
    kern = engine._kernel
    names = ("physics kernel (set-points, substeps, obstacles, cpSpaceStep)",
             "finish kernel (grid cell, LIDAR, observation, bookkeeping)", "episode ends (write-back, info)",
             "resets", "Python per step (actions, monitors, math.hypot, outputs)")
    inner = np.zeros(7)
    times = dict.fromkeys(names, 0.0)

    def timed(name: str, fn: object) -> object:
        def wrapper(*args: object) -> object:
            t0 = time.thread_time()
            out = fn(*args)  # type: ignore[operator]
            times[name] += time.thread_time() - t0
            return out
        return wrapper

    physics, finish = kern.lean_physics, kern.lean_finish
    kern.lean_physics, kern.lean_finish = timed(names[0], physics), timed(names[1], finish)
    engine._lean_end = timed(names[2], engine._lean_end)
    engine.reset = timed(names[3], engine.reset)
    rng = np.random.default_rng(11)
    try:
        eng.run(_actions(rng, 3, rovers))
        for key in times:
            times[key] = 0.0
        kern.lean_profile(1, None)
        t0 = time.thread_time()
        eng.run(_actions(rng, steps, rovers))
        wall = time.thread_time() - t0
    finally:
        kern.lean_profile(0, inner.ctypes.data)
        kern.lean_physics, kern.lean_finish = physics, finish
    times[names[4]] = wall - sum(times.values())
    n = steps * rovers
    out = {k: v / n * 1e6 for k, v in times.items()}
    for name, value in zip(("- of which LIDAR (rb_scan_pruned)", "- observation", "- bookkeeping"), inner, strict=False):
        out[name] = value / n * 1e6
    counts = inner[3:] / n
    out["scan counts"] = (f"{counts[0]:.0f} segments, {counts[1]:.0f} ray tests ({counts[2]:.0f} skipped), "
                          f"{counts[3]:.0f} divisions per scan")
    out["total"] = wall / n * 1e6
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps")
    parser.add_argument("--breakdown", action="store_true", help="also time the engine's phases")
    parser.add_argument("--rovers", type=int, default=100)
    parser.add_argument("--recipes", action="store_true",
                        help="also the recipes' env settings (goal progress, goal vector, on-board inputs)")
    parser.add_argument("--only-recipes", action="store_true", help="only the recipes' env settings")
    args = parser.parse_args(argv)
    steps = 40 if args.quick else 160  # control steps per rover (x rovers rover-steps)
    chunks = 4
    engine = BatchEngine.make("RoverIndoor-v0", 1)
    lean = engine.native and engine._kernel.lean
    print(f"batched engine: native kernel {'on' if engine.native else 'OFF (reference path)'}, lean mode "
          f"{'on' if lean else 'OFF (step)'}; B = {args.rovers}, 720 rays, one map, CPU seconds per core")
    print(f"{'scenario':<16} {'reference':>10} {'step':>12} {'ratio':>7} {'step_lean':>12} {'ratio':>7}")
    for scenario in () if args.only_recipes else IDS:
        ref, eng, fast = bench_scenario(scenario, args.rovers, steps, chunks)
        print(f"{scenario:<16} {ref:>8.0f}/s {eng:>10.0f}/s {eng / ref:>6.2f}x {fast:>10.0f}/s {fast / ref:>6.2f}x")
    for name, (scenario, kwargs, options) in RECIPES.items() if args.recipes or args.only_recipes else ():
        ref, eng, fast = bench_scenario(scenario, args.rovers, steps, chunks, make_layout(scenario, **options),
                                        **kwargs)
        print(f"{name:<16} {ref:>8.0f}/s {eng:>10.0f}/s {eng / ref:>6.2f}x {fast:>10.0f}/s {fast / ref:>6.2f}x")
    if args.only_recipes:
        return 0
    one, vec = bench_vector(16, 4 * steps, chunks)
    print(f"{'vector x16':<16} {one:>8.0f}/s {vec:>10.0f}/s {vec / one:>6.2f}x   "
          f"(RoverVectorEnv(16) vs one reference env, indoor default layout; step_lean + per-step infos)")
    if args.breakdown:
        for scenario in IDS:
            parts = breakdown(scenario, args.rovers, max(20, steps // 4))
            total = parts.pop("total")
            text = ", ".join(f"{k} {v:.1f}" for k, v in parts.items())
            print(f"{scenario} step: {total:.1f} us per rover-step (wall): {text}")
            parts = breakdown_lean(scenario, args.rovers, max(20, steps // 4))
            total = parts.pop("total")
            text = ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k}: {v}" for k, v in parts.items())
            print(f"{scenario} step_lean: {total:.1f} us per rover-step (CPU): {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
