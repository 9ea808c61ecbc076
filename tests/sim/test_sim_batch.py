"""The batched engine (sim/batch.py) is the reference env, bit for bit, for every rover.

Why: evolution, evaluation and RL are to train and score on the engine while SITL, the shipped
champions and every recorded number come from ``gymnasium.make("Rover*-v0")``; a single
different bit anywhere (an observation, a reward term, the step an episode ends) would make a
controller trained fast behave differently when evaluated. So every test below runs the engine
and one reference env per rover in lockstep, with the same seeds and actions, and compares
every output exactly: observation bytes and dtype, the reward's bits, terminated, truncated,
and every ``info`` entry (floats through ``float.hex``, types included). Action streams are
random (out-of-range and NaN values included), scripted (ramming walls: collisions and severe
crashes; spinning on the spot: stagnation) and closed-loop (weaving on the LIDAR), with short
``max_time_s`` that differ per rover, so episodes end at different steps and by every cause;
ended rovers are masked, some are reset with new seeds, others stay finished.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from bit_equal import same_bits

import sim  # noqa: F401  (registers the env ids)
from sim.batch import BatchEngine, kernel
from sim.layout import make_layout
from sim.scenarios import SCENARIO_ENV_IDS
from sim.worlds.world import MovingObstacle

IDS = SCENARIO_ENV_IDS




def _driver(kind: str, rng: np.random.Generator, k: int, obs: np.ndarray, width: int) -> np.ndarray:
    if kind == "random":
        a = rng.uniform(-1.2, 1.2, 2)
        if rng.random() < 0.03:
            a[rng.integers(2)] = np.nan
        return a
    if kind == "ram":  # at full speed for the nearest thing the LIDAR sees: collisions, severe crashes
        ranges = obs[:width]
        i = int(np.argmin(ranges))
        if ranges[i] >= 1.0 or min(i, width - i) <= max(1, width // 32):
            return np.array([1.0, 0.0])
        return np.array([0.3, 1.0 if i < width // 2 else -1.0])
    if kind == "spin":  # turning on the spot: stagnation ends the episode after 5 s
        return np.array([0.0, 1.0])
    ahead = float(np.min(obs[:max(1, width // 16)]))  # "weave": closed loop on the ranges
    if ahead < 0.1:
        return np.array([0.2, 0.9])
    return np.array([0.9, 0.4 * math.sin(0.07 * k)])


DRIVERS = ("random", "ram", "weave", "spin")


def _env_state(env: gym.Env) -> list:
    """What a step leaves in an env object (and its physics, rover, sensors), for comparison."""
    e = env.unwrapped
    p = e.physics
    state = [e.steps, e.explored, e.collisions, e.success, list(e.in_hazard), list(e.trail), dict(e.fitness.totals),
             e.fitness.cells_rewarded, list(e.stagnation.history), e.stagnation.steps_since_goal, p.time,
             list(p.obstacle_clocks), p.rover.v, p.rover.omega, e.visited.copy(), e.cells.copy(),
             e.sensors.last_ranges, p.rover.pose, p.rover.monitor.touching]
    if hasattr(e, "returned"):
        state += [e.returned, e.traction, list(e.in_plume)]
    if e.goal_progress:  # (goal-progress shaping: the potential and the step's goal)
        state += [e._progress_d, e._progress_visited.copy()]
    od = getattr(e.sensors, "odometry", None)
    if od is not None:  # (the home vector's dead reckoning)
        state += [od.gain, od.drift, od.px, od.py, od.bias, od._x, od._y]
    return state


def lockstep(specs: list[tuple[str, dict]], seeds: list[int], steps: int, native: bool | None = None,
             reset_every_other: bool = True, lean: bool = False, lean_native: bool = True,
             drive: object = None) -> dict[str, int]:
    """Engine vs one ``gymnasium.make`` env per rover; asserts bit-identity; returns counts.
    ``drive``: (rover, step) -> action instead of the drivers.
    ``lean``: the engine steps with ``step_lean`` (no per-step infos: the final info of each
    episode and the env objects' state at its end are compared; ``lean_native``: and asserts that the
    lean kernel, not the fallback, ran them)."""
    engine = BatchEngine([gym.make(IDS[s], **kw) for s, kw in specs], native=native)
    refs = [gym.make(IDS[s], **kw) for s, kw in specs]
    rngs = [np.random.default_rng(1000 + b) for b in range(len(specs))]
    widths = [env.layout.lidar_width for env in engine.envs]
    obs = []
    for b, seed in enumerate(seeds):
        o, info = engine.reset(b, seed=seed)
        ro, rinfo = refs[b].reset(seed=seed)
        assert same_bits(o, ro) and same_bits(info, rinfo)
        obs.append(o)
    counts = {"steps": 0, "ends": 0, "resets": 0, "collisions": 0, "severe": 0, "stuck": 0, "truncated": 0,
              "visits": 0}
    ended_once = [False] * len(specs)
    for k in range(steps):
        actions = [_driver(DRIVERS[b % len(DRIVERS)], rngs[b], k, obs[b], widths[b]) if drive is None
                   else drive(b, k) for b in range(len(specs))]
        was_active = engine.active.copy()
        out = engine.step_lean(actions) if lean else engine.step(actions)
        if lean and lean_native and k == 0 and native is not False and kernel() is not None and kernel().lean:
            assert all(keep is not None and keep["ok"] for keep in engine._lean_keep)
        for b in range(len(specs)):
            if not was_active[b]:
                assert not out.stepped[b] and out.rewards[b] == 0.0
                assert (b not in out.infos) if lean else (out.infos[b] is None)
                continue
            assert out.stepped[b]
            ro, rr, rterm, rtrunc, rinfo = refs[b].step(actions[b])
            where = f"rover {b} ({specs[b][0]}) step {k}"
            assert same_bits(np.array(out.obs[b]), ro), where
            assert same_bits(float(out.rewards[b]), float(rr)), where
            assert bool(out.terminated[b]) == rterm and bool(out.truncated[b]) == rtrunc, where
            if not lean:
                assert same_bits(out.infos[b], rinfo), where
            elif rterm or rtrunc:
                assert same_bits(out.infos[b], rinfo), where
                assert same_bits(_env_state(engine.envs[b]), _env_state(refs[b])), where
            else:
                assert b not in out.infos, where
            obs[b] = ro
            counts["steps"] += 1
            counts["collisions"] += rinfo["reward_terms"]["collision"] < 0
            counts["visits"] += rinfo["reward_terms"]["goal"] >= 100.0  # (a target reached: +500 or more)
            if rterm or rtrunc:
                counts["ends"] += 1
                counts["severe"] += rinfo["severe_collision"]
                counts["stuck"] += rinfo["stuck"]
                counts["truncated"] += rtrunc
                assert not engine.active[b]
                # every other rover is reset (with a new map), the others stay finished (masked)
                if reset_every_other and (b % 2 == 0 or not ended_once[b]):
                    # (a few maps only: building one costs more than the steps of a test)
                    seed = (seeds[b] + 1 + k % 3) % (2 if specs[b][0] == "inspection" else 8)
                    o, info = engine.reset(b, seed=seed)
                    ro, rinfo = refs[b].reset(seed=seed)
                    assert same_bits(o, ro) and same_bits(info, rinfo), f"reset of rover {b}"
                    obs[b] = ro
                    counts["resets"] += 1
                ended_once[b] = True
    return counts


def _specs(scenario: str, n: int, base_time: float, layouts: tuple = (None,),
           long_scripts: bool = False, spread: float = 0.7) -> list[tuple[str, dict]]:
    """``n`` rovers, episode lengths differing by rover; ``long_scripts``: the rammers get 15 s
    (time to reach a wall) and the spinners 6 s (stagnation is declared after 5 s)."""
    out = []
    for b in range(n):
        kw: dict = {"max_time_s": base_time + spread * (b % 5)}
        if long_scripts and DRIVERS[b % len(DRIVERS)] in ("ram", "spin"):
            kw["max_time_s"] = 15.0 if DRIVERS[b % len(DRIVERS)] == "ram" else 6.0
        layout = layouts[b % len(layouts)]
        if layout is not None:
            kw["layout"] = layout
        out.append((scenario, kw))
    return out


def test_the_kernel_does_the_physics_lidar_and_observations(monkeypatch):
    # everything below also holds on the reference path, but the point is the native one: no
    # per-rover scan, no pymunk Space.step, no Python velocity callback during an engine step
    if kernel() is None:
        pytest.skip("batch kernel not available (no C compiler or ROVER_NATIVE=0)")
    import pymunk

    from sim.lidar import FastLidar
    from sim.physics import WorldPhysics
    from sim.rover import Rover

    layout = make_layout("indoor", lidar_sectors=None)
    engine = BatchEngine([gym.make("RoverIndoor-v0", layout=layout), gym.make("RoverInspection-v0"),
                          gym.make("RoverRescue-v0")])
    assert engine.native
    for b in range(3):
        engine.reset(b, seed=0)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("the engine fell back to a per-rover path")

    import sim.envs.field
    import sim.sensors

    for cls, name in ((FastLidar, "scan"), (pymunk.Space, "step"), (Rover, "_velocity_update"),
                      (WorldPhysics, "move_obstacles"), (WorldPhysics, "step"),
                      # the observations too (default layouts: beacons; the field envs' tilt inputs)
                      (sim.sensors, "beacons"), (sim.envs.field, "beacons"), (sim.envs.field, "tilt_inputs"),
                      (sim.envs.field, "ground_traction")):
        monkeypatch.setattr(cls, name, forbidden)
    calls = []  # (an exception inside a chipmunk callback would only be printed: count instead)
    for env in engine.envs:
        env.physics.rover.body._velocity_func = lambda *args: calls.append(args)
    for _ in range(3):
        assert engine.step([np.array([0.5, 0.2])] * 3).stepped.all()
    assert not calls


def test_batch_of_one_indoor_720_rays():
    counts = lockstep(_specs("indoor", 1, 6.0), [3], 90)
    assert counts["ends"] >= 1


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_batch_of_seven_every_end_cause(scenario):
    layouts = (None, make_layout(scenario, lidar_sectors=16, goal_mode="vector"))
    # (maps where the rammers, rovers 1 and 5, reach something within their 15 s)
    seeds = {"indoor": [0, 1, 2, 3, 4, 5, 6], "rescue": [1, 0, 2, 3, 5, 4, 6],
             "inspection": [0, 1, 1, 0, 0, 1, 1]}[scenario]
    counts = lockstep(_specs(scenario, 7, 2.0, layouts, long_scripts=True), seeds, 150)
    assert counts["ends"] >= 7 and counts["resets"] >= 4
    assert counts["collisions"] >= 1 and counts["truncated"] >= 1
    assert counts["stuck"] >= 1  # (the spinning rovers, after 5 s)


def test_mixed_batch_of_scenarios_and_layouts():
    specs = [("indoor", {"max_time_s": 3.0}),
             ("rescue", {"max_time_s": 2.5, "layout": make_layout("rescue", lidar_sectors=16, goal_mode="vector")}),
             ("inspection", {"max_time_s": 3.5}),
             ("indoor", {"max_time_s": 2.0, "layout": make_layout("indoor", lidar_sectors=8, goal_mode="vector")}),
             ("rescue", {"max_time_s": 4.0, "layout": make_layout("rescue", lidar_sectors=None, tilt=False)}),
             ("inspection", {"max_time_s": 2.0, "layout": make_layout("inspection", lidar_sectors=16)}),
             ("indoor", {"max_time_s": 2.5, "control_dt": 0.05}),  # other substeps in the same batch
             ("rescue", {"max_time_s": 3.0, "allow_reverse": True}),  # (random rovers: 8 is one)
             ("indoor", {"max_time_s": 3.0, "allow_reverse": True})]
    counts = lockstep(specs, [0, 1, 1, 2, 0, 0, 5, 1, 3], 60)
    assert counts["ends"] >= 9


def test_action_forms():
    # DriveLimits.scale reads any action as float64 reshaped to 2: float32 arrays, lists, (1, 2)
    forms = [lambda a: a.astype(np.float32), lambda a: a.tolist(), lambda a: a.reshape(1, 2), lambda a: a]
    engine = BatchEngine([gym.make("RoverIndoor-v0"), gym.make("RoverRescue-v0")])
    refs = [gym.make("RoverIndoor-v0"), gym.make("RoverRescue-v0")]
    for b in range(2):
        engine.reset(b, seed=2)
        refs[b].reset(seed=2)
    rng = np.random.default_rng(9)
    for k in range(24):
        raw = [rng.uniform(-1.5, 1.5, 2) for _ in range(2)]
        actions = [forms[(k + b) % len(forms)](raw[b]) for b in range(2)]
        out = engine.step(actions if k % 3 else np.array([np.asarray(a, dtype=np.float64).reshape(2) for a in actions]))
        for b in range(2):
            want = refs[b].step(np.asarray(actions[b], dtype=np.float64).reshape(2))
            assert same_bits(out.obs[b], want[0]) and same_bits(out.infos[b], want[4]), f"rover {b} step {k}"


def test_batch_of_hundred_short_run():
    # (mostly indoor: a field reset builds a pymunk space of thousands of segments, ~30 ms)
    specs = (_specs("indoor", 80, 0.3, spread=0.2) + _specs("rescue", 12, 0.3, spread=0.2)
             + _specs("inspection", 8, 0.3, spread=0.2))
    seeds = [b % 4 for b in range(80)] + [b % 2 for b in range(12)] + [b % 2 for b in range(8)]
    counts = lockstep(specs, seeds, 14)
    assert counts["ends"] >= 100


def test_reference_path_gives_the_same_bits():
    # native=False: every env steps itself (what a machine without a compiler runs)
    lockstep(_specs("indoor", 3, 1.5), [0, 1, 2], 25, native=False)


def test_env_steps_on_its_own_after_the_engine():
    # the engine swaps the rover's velocity update for the C one only during its own step:
    # afterwards env.step (pymunk's Space.step, the Python callback) continues bit for bit
    engine = BatchEngine([gym.make("RoverIndoor-v0"), gym.make("RoverRescue-v0")])
    refs = [gym.make("RoverIndoor-v0"), gym.make("RoverRescue-v0")]
    for b in range(2):
        engine.reset(b, seed=1)
        refs[b].reset(seed=1)
    actions = [np.array([0.8, 0.3]), np.array([0.6, -0.2])]
    for _ in range(10):
        engine.step(actions)
        for b in range(2):
            refs[b].step(actions[b])
    for _ in range(10):
        for b in range(2):
            assert same_bits(engine.envs[b].step(actions[b]), refs[b].step(actions[b]))


def test_step_rejects_a_wrong_number_of_actions():
    engine = BatchEngine([gym.make("RoverIndoor-v0")])
    with pytest.raises(ValueError):
        engine.step([np.zeros(2), np.zeros(2)])


# ---- the vector envs ------------------------------------------------------------------------


def _same_vec(a: object, b: object) -> bool:
    """``_same`` for vector infos: numpy arrays of objects compared element by element."""
    if isinstance(a, dict) and isinstance(b, dict):
        return list(a) == list(b) and all(_same_vec(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)) and type(a) is type(b):
        return len(a) == len(b) and all(_same_vec(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == object:
        return b.dtype == object and a.shape == b.shape and all(_same_vec(x, y) for x, y in zip(a, b, strict=True))
    return same_bits(a, b)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_env_is_sync_vector_env_bit_for_bit(mode):
    from gymnasium.vector import SyncVectorEnv

    from sim.vector_env import RoverVectorEnv

    n, kw = 5, {"max_time_s": 1.2}
    ours = RoverVectorEnv("RoverIndoor-v0", n, autoreset_mode=mode, **kw)
    ref = SyncVectorEnv([lambda: gym.make("RoverIndoor-v0", **kw) for _ in range(n)], autoreset_mode=mode)
    assert ours.observation_space == ref.observation_space and ours.action_space == ref.action_space
    assert ours.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
    a, b = ours.reset(seed=7), ref.reset(seed=7)
    assert _same_vec(a[0], b[0]) and _same_vec(a[1], b[1])
    ours.action_space.seed(3)
    for _ in range(30):  # episodes of 12 steps: two autoresets per env
        actions = ours.action_space.sample()
        got, want = ours.step(actions), ref.step(actions)
        for x, y in zip(got, want, strict=True):
            assert _same_vec(x, y)
    ours.close()
    ref.close()


def test_vector_env_reset_mask_and_disabled_autoreset():
    from gymnasium.vector import SyncVectorEnv

    from sim.vector_env import RoverVectorEnv

    n, kw = 3, {"max_time_s": 0.5}
    ours = RoverVectorEnv("RoverRescue-v0", n, autoreset_mode="Disabled", **kw)
    ref = SyncVectorEnv([lambda: gym.make("RoverRescue-v0", **kw) for _ in range(n)], autoreset_mode="Disabled")
    assert _same_vec(ours.reset(seed=[0, 1, 0]), ref.reset(seed=[0, 1, 0]))
    actions = np.tile([0.8, 0.2], (n, 1))
    for _ in range(5):
        got, want = ours.step(actions), ref.step(actions)
        assert all(_same_vec(x, y) for x, y in zip(got, want, strict=True))
    assert got[3].all()  # truncated after 0.5 s
    mask = np.array([True, False, True])
    assert _same_vec(ours.reset(seed=[5, None, 6], options={"reset_mask": mask}),
                     ref.reset(seed=[5, None, 6], options={"reset_mask": mask}))


def test_sb3_adapter_is_dummy_vec_env_bit_for_bit():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sim.sb3_vec_env import RoverSB3VecEnv

    n, kw = 4, {"max_time_s": 0.8}
    ours = RoverSB3VecEnv("RoverIndoor-v0", n, **kw)
    ref = DummyVecEnv([lambda: gym.make("RoverIndoor-v0", **kw) for _ in range(n)])
    ours.seed(11)
    ref.seed(11)
    assert same_bits(ours.reset(), ref.reset())
    rng = np.random.default_rng(5)
    for _ in range(20):
        actions = rng.uniform(-1, 1, (n, 2))
        got, want = ours.step(actions), ref.step(actions)
        for x, y in zip(got, want, strict=True):
            assert _same_vec(x, y)
    assert ours.get_attr("scenario") == ["indoor"] * n


class _PythonBox(MovingObstacle):
    """Not exactly a MovingObstacle: the engine moves it in Python between native substeps."""


@pytest.mark.parametrize("box", [MovingObstacle, _PythonBox], ids=["kernel-moves-it", "python-moves-it"])
def test_obstacles_that_wait_for_the_rover(box):
    # a patrol box and a sliding gate across the rover's path in a hand-made room: the kernel's
    # copy of the schedules and of the "wait while the rover is in the way" rule (obstacle clocks
    # stop) must move them exactly as WorldPhysics.move_obstacles does
    from sim_worlds_fixtures import box_world

    from sim.worlds.features import ScheduledGate

    def world(seed: int):
        return box_world(obstacles=[box(0.3, 0.3, (4.0, 2.0), (4.0, 8.0), 0.5, phase_m=2.5 + 0.1 * seed),
                                    ScheduledGate(0.2, 1.0, (7.0, 5.0), (7.0, 7.5), 0.6, 1.0, 1.5, phase_s=0.3 * seed)],
                         seed=seed)

    layout = make_layout("indoor", lidar_sectors=16, goal_mode="vector", num_targets=1)
    specs = [("indoor", {"world_factory": world, "layout": layout, "max_time_s": 14.0}) for _ in range(4)]
    engine = BatchEngine([gym.make(IDS[s], **kw) for s, kw in specs])
    refs = [gym.make(IDS[s], **kw) for s, kw in specs]
    for b in range(4):
        assert same_bits(engine.reset(b, seed=b), refs[b].reset(seed=b))
    waited = False
    for k in range(140):
        actions = [np.array([0.35 + 0.1 * b, 0.15 * math.sin(0.05 * k + b)]) for b in range(4)]
        out = engine.step(actions)
        for b in range(4):
            if out.stepped[b]:
                assert same_bits((out.obs[b], float(out.rewards[b]), bool(out.terminated[b]), bool(out.truncated[b]),
                              out.infos[b]), refs[b].step(actions[b])), f"rover {b} step {k}"
                physics = engine.envs[b].physics
                assert physics.obstacle_clocks == refs[b].unwrapped.physics.obstacle_clocks
                waited = waited or min(physics.obstacle_clocks) < physics.time - 1e-9
    assert waited  # an obstacle stopped for a rover at least once


def test_batch_infos_is_add_info():
    from sim.vector_env import RoverVectorEnv, batch_infos

    vec = RoverVectorEnv("RoverIndoor-v0", 4)
    env = gym.make("RoverIndoor-v0")
    _, reset_info = env.reset(seed=0)
    obs, _, _, _, step_info = env.step(np.array([0.5, 0.1]))
    items = [(0, step_info), (1, reset_info), (1, {"final_obs": obs, "final_info": step_info}),
             (3, {**reset_info, "extra": np.arange(3), "count": 2}), (2, {**step_info, "count": 1.5})]
    want: dict = {}
    for i, info in items:
        want = vec._add_info(want, info, i)
    assert _same_vec(batch_infos(4, items), want)
    assert batch_infos(2, [(0, {"a": {"b": 1}}), (1, {"a": 2})]) is None  # (then _add_info is used)


@pytest.mark.parametrize("every", [45, 2])  # 16 rays (the kernel's dense mode), 360 rays (masked mode)
def test_pruned_lidar_rays_needed(every):
    # a pruned controller's env computes only the rays it reads (SensorSuite.rays_needed)
    layout = make_layout("indoor", lidar_sectors=None)
    engine = BatchEngine([gym.make("RoverIndoor-v0", layout=layout, max_time_s=2.0) for _ in range(3)])
    refs = [gym.make("RoverIndoor-v0", layout=layout, max_time_s=2.0) for _ in range(3)]
    mask = np.zeros(720, dtype=bool)
    mask[::every] = True
    for b in range(3):
        engine.reset(b, seed=b)
        refs[b].reset(seed=b)
        engine.envs[b].sensors.rays_needed = mask
        refs[b].unwrapped.sensors.rays_needed = mask
    for k in range(20):
        actions = [np.array([0.9, 0.5 * math.sin(0.2 * k + b)]) for b in range(3)]
        out = engine.step(actions)
        for b in range(3):
            assert same_bits((out.obs[b], out.infos[b]), (lambda r: (r[0], r[4]))(refs[b].step(actions[b])))


@pytest.mark.parametrize("pooled", [False, True])
def test_kernel_observation_with_lit_beacons_and_visits(pooled, monkeypatch):
    # the kernel assembles indoor beacon observations (rb_observe_batch): beacons lit left/right,
    # a target reached in the very step (its beacons go dark at once), heat near a fire zone
    from sim_worlds_fixtures import box_world

    import sim.sensors
    from sim.worlds.world import Rect

    def world(seed: int):
        return box_world(width=14.0, targets=[Rect(6.0, 4.0, 8.0, 6.0), Rect(10.0, 1.0, 12.0, 3.0)],
                         hazards=[Rect(3.0, 7.0, 5.0, 9.5)], start=(2.05, 4.2 + 0.4 * seed, 0.05 * seed), seed=seed)

    layout = make_layout("indoor", lidar_sectors=16, num_targets=1 if pooled else 2, pooled_beacons=pooled)
    kw = {"world_factory": world, "layout": layout, "max_time_s": 12.0}
    engine = BatchEngine([gym.make("RoverIndoor-v0", **kw) for _ in range(3)])
    refs = [gym.make("RoverIndoor-v0", **kw) for _ in range(3)]
    for b in range(3):
        assert same_bits(engine.reset(b, seed=b), refs[b].reset(seed=b))
    calls = []
    python_beacons = sim.sensors.beacons
    monkeypatch.setattr(sim.sensors, "beacons", lambda *a, **k: calls.append(1) or python_beacons(*a, **k))
    lit = visits = heat = 0
    k_beacon = layout.lidar_width + 2
    for k in range(110):
        actions = [np.array([0.7, 0.25 * math.sin(0.04 * k + b) - 0.1 * (k > 60)]) for b in range(3)]
        before = len(calls)
        out = engine.step(actions)
        if engine.native:
            assert len(calls) == before  # (the kernel's observation was used)
        for b in range(3):
            if out.stepped[b]:
                want = refs[b].step(actions[b])
                assert same_bits((out.obs[b], float(out.rewards[b]), bool(out.terminated[b]), bool(out.truncated[b]),
                              out.infos[b]), (want[0], float(want[1]), want[2], want[3], want[4])), f"rover {b} step {k}"
                lit += int(out.obs[b][k_beacon:-1].sum() > 0)
                visits += int(out.infos[b]["reward_terms"]["goal"] > 0)
                heat += int(out.obs[b][-1] > 0)
    assert lit and visits and heat


@pytest.mark.parametrize("scenario", ["indoor", "rescue"])
def test_planner_driven_rovers(scenario):
    # the planners read ``sensors.last_ranges`` (privileged users of the scan): through the engine
    # they must see, and so do, exactly what they see on the reference env
    from sim.baselines import make_baseline

    engine = BatchEngine([gym.make(IDS[scenario]) for _ in range(2)])
    refs = [gym.make(IDS[scenario]).unwrapped for _ in range(2)]
    mine = [make_baseline(env, kind="planner") for env in engine.envs]
    theirs = [make_baseline(env, kind="planner") for env in refs]
    obs = [engine.reset(b, seed=4)[0] for b in range(2)]
    ref_obs = [refs[b].reset(seed=4)[0] for b in range(2)]
    for planner in mine + theirs:
        planner.reset()
    for k in range(60):
        actions = [mine[b](obs[b]) for b in range(2)]
        for b in range(2):
            assert same_bits(np.asarray(actions[b]), np.asarray(theirs[b](ref_obs[b])))
        out = engine.step(actions)
        for b in range(2):
            if out.stepped[b]:
                want = refs[b].step(actions[b])
                assert same_bits((out.obs[b], out.infos[b]), (want[0], want[4])), f"rover {b} step {k}"
                obs[b], ref_obs[b] = out.obs[b], want[0]


# ---- lean mode (BatchEngine.step_lean) ----------------------------------------------------------


def test_lean_mode_runs_in_the_kernel(monkeypatch):
    # the point of lean mode: no per-rover Python in a step -- no env bookkeeping, no scan or
    # observation call, no Python velocity callback, no info dict
    if kernel() is None or not kernel().lean:
        pytest.skip("batch kernel (lean mode) not available")
    import pymunk

    import sim.envs.episode_state
    import sim.envs.field
    import sim.envs.indoor
    from sim.lidar import FastLidar
    from sim.physics import WorldPhysics
    from sim.rover import Rover

    engine = BatchEngine([gym.make("RoverIndoor-v0"), gym.make("RoverRescue-v0"), gym.make("RoverIndoor-v0")])
    for b in range(3):  # (default layouts: one observation width, 29)
        engine.reset(b, seed=0)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("lean mode fell back to a per-rover path")

    for cls, name in ((FastLidar, "scan"), (pymunk.Space, "step"), (Rover, "_velocity_update"),
                      (WorldPhysics, "move_obstacles"), (WorldPhysics, "step"), (BatchEngine, "step"),
                      (sim.envs.indoor.RoverIndoorEnv, "_after_physics"), (sim.envs.field.FieldEnv, "_after_physics"),
                      (sim.envs.episode_state.EpisodeStateMixin, "_info"), (sim.envs.field.FieldEnv, "_info"),
                      (sim.envs.field.FieldEnv, "_observe"), (sim.envs.indoor.RoverIndoorEnv, "_observe")):
        monkeypatch.setattr(cls, name, forbidden)
    calls = []
    for env in engine.envs:
        env.physics.rover.body._velocity_func = lambda *args: calls.append(args)
    for _ in range(3):
        out = engine.step_lean(np.array([[0.5, 0.2]] * 3))
        assert out.stepped.all() and not out.infos
    assert not calls and all(keep["ok"] for keep in engine._lean_keep)


def test_lean_batch_of_one_indoor():
    assert lockstep(_specs("indoor", 1, 6.0), [3], 90, lean=True)["ends"] >= 1


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_lean_batch_of_seven_every_end_cause(scenario):
    seeds = {"indoor": [0, 1, 2, 3, 4, 5, 6], "rescue": [1, 0, 2, 3, 5, 4, 6],
             "inspection": [0, 1, 1, 0, 0, 1, 1]}[scenario]
    counts = lockstep(_specs(scenario, 7, 2.0, long_scripts=True), seeds, 150, lean=True)
    assert counts["ends"] >= 7 and counts["resets"] >= 4
    assert counts["collisions"] >= 1 and counts["truncated"] >= 1
    assert counts["severe"] + counts["stuck"] >= 1


def test_lean_mixed_scenarios_and_training_options():
    # one observation width (29: indoor and rescue default layouts), other substeps, reverse,
    # the training options (charged early ends, another collision cost, another exploration cap)
    specs = [("indoor", {"max_time_s": 3.0}), ("rescue", {"max_time_s": 2.5}),
             ("indoor", {"max_time_s": 2.5, "control_dt": 0.05}),
             ("rescue", {"max_time_s": 3.0, "allow_reverse": True}),
             ("indoor", {"max_time_s": 3.0, "allow_reverse": True, "charge_early_end": True}),
             ("rescue", {"max_time_s": 6.0, "charge_early_end": True, "collision_penalty": 20.0}),
             ("indoor", {"max_time_s": 6.0, "collision_penalty": 0.0, "exploration_cap": 1}),
             ("indoor", {"max_time_s": 15.0, "charge_early_end": True})]
    counts = lockstep(specs, [0, 1, 2, 1, 3, 0, 5, 1], 130, lean=True)
    assert counts["ends"] >= 8


def test_lean_batch_of_hundred_short_run():
    specs = _specs("indoor", 88, 0.3, spread=0.2) + _specs("rescue", 12, 0.3, spread=0.2)
    seeds = [b % 4 for b in range(88)] + [b % 2 for b in range(12)]
    assert lockstep(specs, seeds, 14, lean=True)["ends"] >= 100


def test_lean_fallback_for_rovers_it_does_not_run():
    # an obstacle the kernel cannot move (not exactly a MovingObstacle; and the reference path):
    # step_lean steps through step, same values
    from sim_worlds_fixtures import box_world

    def world(seed: int):
        return box_world(obstacles=[_PythonBox(0.3, 0.3, (4.0, 2.0), (4.0, 8.0), 0.5, phase_m=2.5)], seed=seed)

    specs = [("indoor", {"world_factory": world, "layout": make_layout("indoor", num_targets=1), "max_time_s": 1.5})
             for _ in range(3)]
    engine = BatchEngine([gym.make(IDS[s], **kw) for s, kw in specs[:1]])
    engine.reset(0, seed=0)
    engine.step_lean(np.array([[0.5, 0.1]]))
    assert not engine.lean_ran  # (the point of the case: it is a fallback)
    lockstep(specs, [0, 1, 2], 25, lean=True, lean_native=False)
    lockstep(_specs("indoor", 3, 1.5), [0, 1, 2], 25, native=False, lean=True)


@pytest.mark.parametrize("extra", [{}, {"goal_mode": "vector", "home_vector": True, "targets_left": True}],
                         ids=["beacons", "vector-onboard"])
def test_lean_indoor_tilt_layouts(extra):
    # an indoor tilt layout (for transfer to the field): the flat floor's two zero inputs before
    # hazard, then the on-board inputs; every end cause, goal progress on some rovers
    layout = make_layout("indoor", lidar_sectors=16, tilt=True, **extra)
    specs = [(s, {**kw, **({"goal_progress": 10.0} if b % 2 else {})})
             for b, (s, kw) in enumerate(_specs("indoor", 7, 2.0, (layout,), long_scripts=True))]
    counts = lockstep(specs, SEEDS7["indoor"], 150, lean=True)
    assert counts["ends"] >= 7 and counts["truncated"] >= 1 and counts["severe"] + counts["stuck"] >= 1


def test_lean_and_full_steps_mixed_in_one_episode():
    # step / step_lean alternate in runs within episodes: the lean blocks are written from the
    # envs mid-episode and the envs written back before a full step, every output the reference's
    specs = [("indoor", {"max_time_s": 20.0}), ("rescue", {"max_time_s": 20.0}), ("indoor", {"max_time_s": 4.0})]
    engine = BatchEngine([gym.make(IDS[s], **kw) for s, kw in specs])
    refs = [gym.make(IDS[s], **kw) for s, kw in specs]
    for b in range(3):
        assert same_bits(engine.reset(b, seed=b), refs[b].reset(seed=b))
    rng = np.random.default_rng(4)
    for k in range(120):
        actions = rng.uniform(-0.2, 1.0, (3, 2))
        lean = (k // 7) % 2 == 1
        out = engine.step_lean(actions) if lean else engine.step(actions)
        for b in range(3):
            if not out.stepped[b]:
                continue
            ro, rr, rterm, rtrunc, rinfo = refs[b].step(actions[b])
            assert same_bits(np.array(out.obs[b]), ro) and same_bits(float(out.rewards[b]), float(rr)), f"{b} {k}"
            assert (bool(out.terminated[b]), bool(out.truncated[b])) == (rterm, rtrunc)
            if not lean or rterm or rtrunc:
                assert same_bits(out.infos[b], rinfo), f"{b} {k}"
        if k % 10 == 9:  # sync on request: the env objects are the reference's at any step
            for b in range(3):
                engine.sync(b)
                assert same_bits(_env_state(engine.envs[b]), _env_state(refs[b])), f"{b} {k}"


def test_lean_obstacles_that_wait_for_the_rover():
    from sim_worlds_fixtures import box_world

    from sim.worlds.features import ScheduledGate

    def world(seed: int):
        return box_world(obstacles=[MovingObstacle(0.3, 0.3, (4.0, 2.0), (4.0, 8.0), 0.5, phase_m=2.5 + 0.1 * seed),
                                    ScheduledGate(0.2, 1.0, (7.0, 5.0), (7.0, 7.5), 0.6, 1.0, 1.5, phase_s=0.3 * seed)],
                         seed=seed)

    layout = make_layout("indoor", lidar_sectors=16, num_targets=1)
    specs = [("indoor", {"world_factory": world, "layout": layout, "max_time_s": 14.0}) for _ in range(4)]
    lockstep(specs, [0, 1, 2, 3], 150, lean=True)


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_pruned_scan_is_rl_scan(scenario):
    # lean mode's scan (rb_scan_pruned: nearest segments first, tests that cannot win skipped) is
    # rl_scan bit for bit: random poses over the whole map and beyond it (the grid's cells and its
    # everything block), moving obstacles' boxes, every ray and a masked half
    if kernel() is None:
        pytest.skip("batch kernel not available")
    from sim.batch import _ARGS, _ARGS_SIZE, _ray_selection

    env = gym.make(IDS[scenario], layout=make_layout(scenario, lidar_sectors=None)).unwrapped
    env.reset(seed=0)
    lidar, world = env.sensors.lidar, env.world
    boxes = np.ascontiguousarray(env.physics.obstacle_boxes() if env.physics.obstacle_bodies else np.zeros((0, 4)))
    n = 600
    for needed in (None, np.arange(lidar.rays) % 2 == 0):
        mode, mask_addr, idx_addr, nidx = _ray_selection(lidar, needed)
        args = np.zeros(n * _ARGS_SIZE, dtype=np.uint8)
        outs = [np.zeros((n, lidar.rays)), np.zeros((n, lidar.rays))]
        rng = np.random.default_rng(3)
        poses = np.column_stack([rng.uniform(-2, world.width + 2, n), rng.uniform(-2, world.height + 2, n),
                                 rng.uniform(-4, 4, n)])
        for out, cast in zip(outs, (kernel().scan_batch, kernel().scan_batch_pruned), strict=True):
            for i, (x, y, theta) in enumerate(poses.tolist()):
                addr, ncols, every = lidar._grid.native_block(x, y)
                _ARGS.pack_into(args, i * _ARGS_SIZE, x, y, math.cos(theta), math.sin(theta), addr, ncols, 0, 0,
                                boxes.ctypes.data, len(boxes), int(every) | (mode << 1), mask_addr, idx_addr, nidx,
                                lidar._kernel._cos.ctypes.data, lidar._kernel._sin.ctypes.data, lidar.rays,
                                out[i].ctypes.data, lidar.range_m, lidar.range_m2, lidar.inv_step)
            status = np.zeros(n, dtype=np.int32)
            cast(args.ctypes.data, n, _ARGS_SIZE, status.ctypes.data)
            assert not status.any()
        assert outs[0].tobytes() == outs[1].tobytes()


@pytest.mark.parametrize("scenario,encoding", [("indoor", "range"), ("rescue", "proximity"), ("inspection", "range"),
                                               ("indoor", "proximity")])
def test_lean_per_ray_layouts(scenario, encoding):
    # 720 rays, one input per ray (no sector pooling): every range of every scan reaches the
    # observation, so the pruned scan and the encoding are compared ray by ray at every step
    layout = make_layout(scenario, lidar_sectors=None, lidar_encoding=encoding)
    counts = lockstep(_specs(scenario, 3, 3.0, (layout,)), [0, 1, 0], 45, lean=True)
    assert counts["ends"] >= 3


@pytest.mark.parametrize("onboard", [{"home_vector": True}, {"mission_clock": True}, {"targets_left": True},
                                     {"home_vector": True, "mission_clock": True, "targets_left": True}],
                         ids=["home", "clock", "left", "all"])
def test_lean_on_board_inputs(onboard):
    # on-board inputs (dead reckoning, clock, progress) one by one and together, in the lean
    # kernel: the odometer advanced per step as OnboardSensorSuite.advance, the home vector's
    # cap by math.hypot from Python, the suffix after hazard
    layout = make_layout("indoor", **onboard)
    counts = lockstep(_specs("indoor", 4, 2.0, (layout,), long_scripts=True), [0, 1, 2, 3], 80, lean=True)
    assert counts["ends"] >= 4


def test_batch_infos_fast_path_is_add_info():
    # every env once, in order, the same keys (a step without SAME_STEP finals): the column-wise
    # path must build what VectorEnv._add_info builds (nested dicts, object poses, masks)
    from sim.vector_env import RoverVectorEnv, _same_keys_infos, batch_infos

    vec = RoverVectorEnv("RoverRescue-v0", 3)
    env = gym.make("RoverRescue-v0")
    env.reset(seed=1)
    infos = [env.step(np.array([0.6, 0.2 * k]))[4] for k in range(3)]
    want: dict = {}
    for i, info in enumerate(infos):
        want = vec._add_info(want, info, i)
    assert _same_keys_infos(3, infos) is not None
    assert _same_vec(batch_infos(3, list(enumerate(infos))), want)
    assert _same_keys_infos(2, [infos[0], {"x": 1}]) is None  # (other keys: the general path)


@pytest.mark.parametrize("env_id,max_time", [("RoverRescue-v0", 0.9), ("RoverInspection-v0", 0.7)])
@pytest.mark.parametrize("mode", ["NextStep", "Disabled"])
def test_vector_env_field_scenarios_with_resets(env_id, max_time, mode):
    # the lean vector step with its info columns (BatchEngine.lean_info_columns merged with the
    # ended and reset envs' dicts) against SyncVectorEnv: field keys, autoresets, reset masks
    from gymnasium.vector import SyncVectorEnv

    from sim.vector_env import RoverVectorEnv

    n, kw = 5, {"max_time_s": max_time}
    ours = RoverVectorEnv(env_id, n, autoreset_mode=mode, **kw)
    ref = SyncVectorEnv([lambda: gym.make(env_id, **kw) for _ in range(n)], autoreset_mode=mode)
    assert _same_vec(ours.reset(seed=3), ref.reset(seed=3))
    ours.action_space.seed(1)
    for k in range(25):
        if mode == "Disabled" and ours._autoreset_envs.any():
            mask = ours._autoreset_envs.copy()
            seeds = [k + i for i in range(n)]
            assert _same_vec(ours.reset(seed=seeds, options={"reset_mask": mask}),
                             ref.reset(seed=seeds, options={"reset_mask": mask}))
        actions = ours.action_space.sample()
        for x, y in zip(ours.step(actions), ref.step(actions), strict=True):
            assert _same_vec(x, y), f"step {k}"
    if kernel() is not None and kernel().lean:
        assert ours._columns is True and ours._lean  # (the column path ran, lean throughout)


def test_merge_infos_is_batch_infos():
    # columns for some envs, dicts (an ended env's step info, a reset env's info) for the others
    from sim.batch import BatchEngine
    from sim.vector_env import batch_infos, merge_infos

    if kernel() is None or not kernel().lean:
        pytest.skip("lean mode not available")
    engine = BatchEngine([gym.make("RoverRescue-v0") for _ in range(4)])
    for b in range(4):
        engine.reset(b, seed=b)
    engine.step_lean(np.tile([0.7, 0.2], (4, 1)))
    dicts = {b: engine.lean_info(b) for b in range(4)}
    _, reset_info = gym.make("RoverRescue-v0").reset(seed=9)
    for cols in ([0, 2], [1, 3], [2], [0, 1, 2, 3]):
        items = [(b, dicts[b] if b != 1 else reset_info) for b in range(4) if b not in cols]
        merged = merge_infos(4, list(dicts[0]), cols, engine.lean_info_columns(cols), items)
        want = batch_infos(4, sorted([*items, *((b, dicts[b]) for b in cols)], key=lambda item: item[0]))
        assert _same_vec(merged, want), cols


# ---- lean mode: goal-progress shaping, goal-vector layouts, on-board inputs ------------------------

# the env settings of the shipped recipes (champions/rescue.toml, champions/inspection.toml) and of
# the next indoor recipe's on-board inputs, as toolkit evolve builds the envs
RECIPES = {
    "rescue": ("rescue", {"goal_progress": 10.0, "collision_penalty": 50.0, "charge_early_end": True,
                          "exploration_cap": 400,
                          "layout": make_layout("rescue", lidar_sectors=16, lidar_range_m=3.0,
                                                lidar_encoding="proximity", pooled_beacons=True)}),
    "inspection": ("inspection", {"goal_progress": 10.0, "collision_penalty": 50.0,
                                  "layout": make_layout("inspection", lidar_sectors=4, lidar_range_m=1.5,
                                                        lidar_encoding="proximity", goal_mode="vector")}),
    "indoor-onboard": ("indoor", {"goal_progress": 10.0,
                                  "layout": make_layout("indoor", home_vector=True, mission_clock=True,
                                                        targets_left=True)}),
}
SEEDS7 = {"indoor": [0, 1, 2, 3, 4, 5, 6], "rescue": [1, 0, 2, 3, 5, 4, 6], "inspection": [0, 1, 1, 0, 0, 1, 1]}


def _recipe_specs(name: str, n: int, base_time: float, **extra: object) -> list[tuple[str, dict]]:
    scenario, kw = RECIPES[name]
    return [(s, {**kw, **spec, **extra}) for s, spec in _specs(scenario, n, base_time, long_scripts=True)]


@pytest.mark.parametrize("name", list(RECIPES))
def test_lean_recipes_batch_of_one(name):
    scenario = RECIPES[name][0]
    counts = lockstep(_recipe_specs(name, 1, 6.0), [SEEDS7[scenario][0]], 90, lean=True)
    assert counts["ends"] >= 1


@pytest.mark.parametrize("name", list(RECIPES))
def test_lean_recipes_batch_of_seven_every_end_cause(name):
    scenario = RECIPES[name][0]
    counts = lockstep(_recipe_specs(name, 7, 2.0), SEEDS7[scenario], 150, lean=True)
    assert counts["ends"] >= 7 and counts["resets"] >= 4
    assert counts["truncated"] >= 1 and counts["severe"] + counts["stuck"] >= 1


def _kind_layout(kind: str, scenario: str) -> dict:
    """A rover's env keywords for one newly lean kind (in any scenario)."""
    if kind == "goal_progress":
        return {"goal_progress": 10.0}
    if kind == "vector":
        return {"layout": make_layout(scenario, lidar_sectors=16, goal_mode="vector")}
    return {"layout": make_layout(scenario, lidar_sectors=16, goal_mode="vector", home_vector=True,
                                  mission_clock=True, targets_left=True), "goal_progress": 3.5}


@pytest.mark.parametrize("kind", ["goal_progress", "vector", "onboard"])
@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_lean_new_kinds_batch_of_seven(scenario, kind):
    # each newly lean kind in every scenario, seven rovers with every end cause; rovers 0, 3, 6 add
    # goal-progress shaping to the vector layouts (the same width: one batch)
    extra = _kind_layout(kind, scenario)
    specs = [(s, {**kw, **extra, **({"goal_progress": 10.0} if b % 3 == 0 else {})})
             for b, (s, kw) in enumerate(_specs(scenario, 7, 2.0, long_scripts=True))]
    counts = lockstep(specs, SEEDS7[scenario], 150, lean=True)
    assert counts["ends"] >= 7 and counts["truncated"] >= 1


def test_lean_new_kinds_batch_of_hundred_mixed():
    # 100 rovers, all three scenarios, one observation width (24): indoor goal vector with the clock
    # and the targets left, rescue goal vector with the home vector (no tilt), inspection goal vector;
    # goal-progress shaping on most, short episodes, all end, half are reset and end again
    layouts = {"indoor": make_layout("indoor", lidar_sectors=16, goal_mode="vector", mission_clock=True,
                                     targets_left=True),
               "rescue": make_layout("rescue", lidar_sectors=16, goal_mode="vector", tilt=False, home_vector=True),
               "inspection": make_layout("inspection", lidar_sectors=16, goal_mode="vector")}
    assert len({layout.width for layout in layouts.values()}) == 1
    specs = []
    for scenario, n in (("indoor", 80), ("rescue", 12), ("inspection", 8)):
        for b, (s, kw) in enumerate(_specs(scenario, n, 0.3, spread=0.2)):
            specs.append((s, {**kw, "layout": layouts[scenario], "goal_progress": 10.0 if b % 4 else 0.0}))
    seeds = [b % 4 for b in range(80)] + [b % 2 for b in range(12)] + [b % 2 for b in range(8)]
    assert lockstep(specs, seeds, 14, lean=True)["ends"] >= 100


def test_lean_goal_progress_over_target_visits():
    # goal progress where targets are reached (the goal changes to the next one within the step) and
    # beacons and a goal vector where they are: a hand-made room with two targets close to the start
    from sim_worlds_fixtures import box_world

    from sim.worlds.world import Rect

    def world(seed: int):
        return box_world(width=14.0, targets=[Rect(5.0, 3.5, 6.5, 6.5), Rect(9.0, 3.0, 10.5, 7.0)],
                         hazards=[Rect(3.0, 7.0, 5.0, 9.5)], start=(2.05, 4.2 + 0.4 * seed, 0.05 * seed), seed=seed)

    layouts = [make_layout("indoor", lidar_sectors=16, goal_mode="vector", num_targets=2, home_vector=True,
                           targets_left=True),
               make_layout("indoor", lidar_sectors=16, num_targets=2, mission_clock=True, targets_left=True,
                           home_vector=True)]
    for layout in layouts:
        specs = [("indoor", {"world_factory": world, "layout": layout, "max_time_s": 14.0, "goal_progress": 10.0})
                 for _ in range(3)]
        counts = lockstep(specs, [0, 1, 2], 140, lean=True, reset_every_other=False,
                          drive=lambda b, k: np.array([0.8, 0.1 * math.sin(0.04 * k + b)]))
        assert counts["ends"] >= 3 and counts["visits"] >= 4, counts  # (a rover reaches both targets)


@pytest.mark.parametrize("name", list(RECIPES))
def test_lean_and_full_steps_mixed_with_new_kinds(name):
    # step / step_lean alternate within episodes of the recipes' envs: the blocks are written from
    # the envs mid-episode (goal potential, odometer) and written back, env state compared
    scenario, kw = RECIPES[name]
    specs = [(scenario, {**kw, "max_time_s": 20.0}), (scenario, {**kw, "max_time_s": 4.0})]
    engine = BatchEngine([gym.make(IDS[s], **k) for s, k in specs])
    refs = [gym.make(IDS[s], **k) for s, k in specs]
    for b in range(2):
        assert same_bits(engine.reset(b, seed=b), refs[b].reset(seed=b))
    rng = np.random.default_rng(4)
    for k in range(100):
        actions = rng.uniform(-0.2, 1.0, (2, 2))
        lean = (k // 7) % 2 == 1
        out = engine.step_lean(actions) if lean else engine.step(actions)
        if lean and kernel() is not None and kernel().lean and out.stepped.any():
            assert engine.lean_ran
        for b in range(2):
            if not out.stepped[b]:
                continue
            ro, rr, rterm, rtrunc, rinfo = refs[b].step(actions[b])
            assert same_bits(np.array(out.obs[b]), ro) and same_bits(float(out.rewards[b]), float(rr)), f"{b} {k}"
            assert (bool(out.terminated[b]), bool(out.truncated[b])) == (rterm, rtrunc)
            if not lean or rterm or rtrunc:
                assert same_bits(out.infos[b], rinfo), f"{b} {k}"
        if k % 10 == 9:
            for b in range(2):
                engine.sync(b)
                assert same_bits(_env_state(engine.envs[b]), _env_state(refs[b])), f"{b} {k}"


def test_lean_new_kinds_run_in_the_kernel(monkeypatch):
    # the recipes' envs run lean: no env bookkeeping, observation, goal distance, odometer or info
    if kernel() is None or not kernel().lean:
        pytest.skip("batch kernel (lean mode) not available")
    import sim.envs.episode_state
    import sim.envs.field
    import sim.envs.indoor
    import sim.sensors

    engines = []
    for name in RECIPES:
        scenario, kw = RECIPES[name]
        engine = BatchEngine([gym.make(IDS[scenario], **kw) for _ in range(2)])
        for b in range(2):
            engine.reset(b, seed=0)
        engines.append(engine)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("lean mode fell back to a per-rover path")

    for cls, name in ((sim.envs.indoor.RoverIndoorEnv, "_after_physics"), (sim.envs.field.FieldEnv, "_after_physics"),
                      (sim.envs.episode_state.EpisodeStateMixin, "_add_goal_progress"),
                      (sim.envs.episode_state.EpisodeStateMixin, "_onboard_inputs"),
                      (sim.sensors.DeadReckoning, "advance"), (sim.sensors, "goal_vector"),
                      (sim.envs.field.FieldEnv, "_observe"), (sim.envs.indoor.RoverIndoorEnv, "_observe")):
        monkeypatch.setattr(cls, name, forbidden)
    for engine in engines:
        for _ in range(3):
            out = engine.step_lean(np.array([[0.5, 0.2]] * 2))
            assert out.stepped.all() and engine.lean_ran
        assert all(keep["ok"] for keep in engine._lean_keep)
