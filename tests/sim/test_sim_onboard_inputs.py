"""The on-board layout options (issue 23): dead-reckoned home vector, mission clock, targets left.

Why these tests: the options give a network what the heuristics read beside the observation
(their own odometry and memory). They must (1) leave every input the layout had before them, and
the whole episode, unchanged bit for bit; (2) compute exactly the documented model (the home
vector from the measured motion with the per-episode scale error and heading drift drawn from
the episode seed, never from the env's np_random); (3) be what the batched engine returns for
such a layout, in ``step`` and in ``step_lean``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from bit_equal import same_bits
from sim_worlds_fixtures import box_world

import sim  # noqa: F401  (registers the env ids)
from sim.batch import BatchEngine
from sim.layout import (
    CLOCK_NAME,
    HOME_NAMES,
    LEFT_NAME,
    ODOMETRY_DRIFT_SD_DEG_S,
    ODOMETRY_SCALE_SD,
    SensorLayout,
    make_layout,
    per_target_twin,
)
from sim.scenarios import SCENARIO_ENV_IDS
from sim.sensors import DeadReckoning, OnboardSensorSuite, SensorSuite, goal_vector, odometry_errors
from toolkit.errors import ToolkitError
from toolkit.validation import validate_layout

IDS = SCENARIO_ENV_IDS
ALL = {"home_vector": True, "mission_clock": True, "targets_left": True}




def _drive(k: int, rng: np.random.Generator, obs: np.ndarray, width: int) -> np.ndarray:
    """Closed loop on the ranges (weave, turn away when close), with some noise: varied motion."""
    if float(np.min(obs[:max(1, width // 8)])) < 0.08:
        return np.array([0.2, 0.9])
    return np.array([0.9, 0.5 * math.sin(0.05 * k) + rng.uniform(-0.2, 0.2)])


# ---- layout ------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_layout_options_append_after_hazard_and_round_trip(scenario):
    base = make_layout(scenario)
    full = make_layout(scenario, **ALL)
    assert full.names[:base.width] == base.names and full.inputs[:base.width] == base.inputs
    assert full.names[base.width:] == (*HOME_NAMES, CLOCK_NAME, LEFT_NAME)
    assert full.name == base.name + "-home-clock-left" and full.onboard_width == 4
    assert (full.home_vector, full.mission_clock, full.targets_left) == (True, True, True)
    assert (base.home_vector, base.mission_clock, base.targets_left, base.onboard_width) == (False, False, False, 0)
    # one option at a time: each its own inputs, in the fixed order
    assert make_layout(scenario, mission_clock=True).names[base.width:] == (CLOCK_NAME,)
    assert make_layout(scenario, targets_left=True).names[base.width:] == (LEFT_NAME,)
    assert make_layout(scenario, home_vector=True, targets_left=True).names[base.width:] == (*HOME_NAMES, LEFT_NAME)
    # the dict has no new keys (the options are derived from the names, as tilt is), and rebuilds itself
    assert set(full.to_dict()) == set(base.to_dict())
    assert SensorLayout.from_dict(full.to_dict()) == full
    assert validate_layout(full.to_dict(), "layout") == full
    assert per_target_twin(make_layout(scenario, pooled_beacons=True, **ALL)) == full
    home = full.inputs[base.width]
    assert f"sd {100 * ODOMETRY_SCALE_SD:g} %" in home.description and f"{ODOMETRY_DRIFT_SD_DEG_S:g} deg/s" in home.description


def test_default_layouts_are_unchanged():
    # the names and dicts every champion and bundle was saved with (no on-board input, no new key)
    for scenario in ("indoor", "rescue", "inspection"):
        d = make_layout(scenario).to_dict()
        assert d["inputs"][-1]["name"] == "hazard"
        assert not any(i["name"] in (*HOME_NAMES, CLOCK_NAME, LEFT_NAME) for i in d["inputs"])
        assert make_layout(scenario, home_vector=False, mission_clock=False, targets_left=False).to_dict() == d


def test_validation_refuses_on_board_inputs_not_as_the_toolkit_writes_them():
    d = make_layout("indoor", **ALL).to_dict()
    moved = dict(d, inputs=d["inputs"][:-5] + d["inputs"][-4:] + d["inputs"][-5:-4])  # hazard last again
    with pytest.raises(ToolkitError, match="inputs differ"):
        validate_layout(moved, "layout")
    renamed = dict(d, name="indoor-s16-beacons")
    with pytest.raises(ToolkitError, match="name"):
        validate_layout(renamed, "layout")
    edited = dict(d, inputs=[*d["inputs"][:-1], {**d["inputs"][-1], "description": "anything <script>"}])
    with pytest.raises(ToolkitError, match="description"):
        validate_layout(edited, "layout")


# ---- the env's values --------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_everything_else_in_the_episode_is_unchanged(scenario):
    """The old inputs, rewards, infos and the env's np_random: bit for bit with and without the options."""
    base, full = make_layout(scenario), make_layout(scenario, **ALL)
    a = gym.make(IDS[scenario], layout=base, max_time_s=25.0).unwrapped
    b = gym.make(IDS[scenario], layout=full, max_time_s=25.0).unwrapped
    oa, ia = a.reset(seed=2)
    ob, ib = b.reset(seed=2)
    assert same_bits(ob[:base.width], oa) and same_bits(ia, ib)
    assert a.np_random.bit_generator.state == b.np_random.bit_generator.state
    assert isinstance(b.sensors, OnboardSensorSuite) and type(a.sensors) is SensorSuite
    rng = np.random.default_rng(0)
    for k in range(400):
        act = _drive(k, rng, oa, base.lidar_width)
        oa, ra, ta, tra, ia = a.step(act)
        ob, rb, tb, trb, ib = b.step(act)
        assert same_bits(ob[:base.width], oa) and same_bits(ra, rb) and (ta, tra) == (tb, trb) and same_bits(ia, ib), k
        if ta or tra:
            break
    assert a.np_random.bit_generator.state == b.np_random.bit_generator.state


def _replayed_home(env, errors: tuple[float, float]) -> tuple[float, float]:
    """The documented model recomputed from the env's trail: p += (1 + e) R(w t_k) d_k, then -p in
    the frame of the believed heading theta + w t."""
    e, w = errors
    px = py = 0.0
    trail = env.trail
    b = 0.0
    for k in range(1, len(trail)):
        dx, dy = trail[k][0] - trail[k - 1][0], trail[k][1] - trail[k - 1][1]
        b = w * (k * env.control_dt)
        c, s = math.cos(b), math.sin(b)
        px += (1.0 + e) * (c * dx - s * dy)
        py += (1.0 + e) * (s * dx + c * dy)
    return goal_vector(px, py, env.physics.rover.pose[2] + b, (0.0, 0.0), 10.0)


@pytest.mark.parametrize("scenario", ["indoor", "rescue"])
def test_values_follow_the_documented_model(scenario):
    layout = make_layout(scenario, **ALL)
    env = gym.make(IDS[scenario], layout=layout, max_time_s=60.0).unwrapped
    obs, _ = env.reset(seed=5)
    h = layout.names.index("home_dx")
    assert obs[h:].tolist() == [0.0, 0.0, 0.0, 1.0]  # at the start: home here, no time, every target left
    errors = odometry_errors(5)
    assert (env.sensors.odometry.scale_error, env.sensors.odometry.drift) == errors
    rng = np.random.default_rng(1)
    for k in range(600):
        obs, _, term, trunc, info = env.step(_drive(k, rng, obs, layout.lidar_width))
        want = _replayed_home(env, errors)
        assert obs[h] == want[0] and obs[h + 1] == want[1], k
        assert math.hypot(obs[h], obs[h + 1]) <= 1.0 + 1e-12
        assert obs[h + 2] == min(env.sim_time / env.max_time_s, 1.0)
        needed = env.targets_for_return()
        assert obs[h + 3] == max(0, needed - info["targets_visited"]) / needed
        if term or trunc:
            break
    assert env.steps >= 30


def test_targets_left_and_clock_in_a_room():
    """One target 6 m ahead, two needed: targets_left 1 -> 0 when it is entered; the clock counts steps."""
    from sim.worlds.world import Rect

    world = box_world(targets=[Rect(8.0, 4.0, 10.0, 6.0), Rect(20.0, 1.0, 22.0, 3.0)])
    layout = make_layout("indoor", num_targets=2, mission_clock=True, targets_left=True)
    env = gym.make(IDS["indoor"], layout=layout, world_factory=lambda seed: world, max_time_s=20.0).unwrapped
    obs, _ = env.reset(seed=0)
    assert obs[-2:].tolist() == [0.0, 1.0]
    seen = []
    for k in range(1, 80):
        obs, _, term, trunc, info = env.step(np.array([1.0, 0.0]))
        assert obs[-2] == k * 0.1 / 20.0
        seen.append(float(obs[-1]))
        if info["targets_visited"]:
            break
    assert seen[-1] == 0.5 and set(seen[:-1]) == {1.0}


def test_exact_odometry_points_home():
    """With the errors switched off the home vector is the true start in the rover frame (to rounding)."""
    layout = make_layout("indoor", num_targets=1, home_vector=True)
    world = box_world()
    env = gym.make(IDS["indoor"], layout=layout, world_factory=lambda seed: world, max_time_s=40.0).unwrapped
    env.reset(seed=1)
    x0, y0, _ = env.physics.rover.pose
    env.sensors.odometry = DeadReckoning(1, x0, y0, errors=(0.0, 0.0))
    far = 0.0
    for k in range(300):
        obs, _, term, trunc, _ = env.step(np.array([1.0, 0.02 if k < 150 else -0.03]))
        x, y, theta = env.physics.rover.pose
        assert obs[-2:] == pytest.approx(goal_vector(x, y, theta, (x0, y0), 10.0), abs=1e-9)
        far = max(far, math.hypot(x - x0, y - y0))
        if term or trunc:
            break
    assert far > 12.0  # it drove beyond the 10 m where the vector saturates


def test_drift_model_per_seed():
    draws = [odometry_errors(s) for s in range(400)]
    assert draws == [odometry_errors(s) for s in range(400)]  # deterministic
    assert len(set(draws)) == 400  # and different per seed
    scale = np.array([d[0] for d in draws])
    drift = np.array([d[1] for d in draws])
    assert np.all(np.abs(scale) <= 3 * ODOMETRY_SCALE_SD) and np.all(np.abs(drift) <= 3 * math.radians(ODOMETRY_DRIFT_SD_DEG_S))
    assert 0.7 * ODOMETRY_SCALE_SD < scale.std() < 1.3 * ODOMETRY_SCALE_SD
    assert 0.7 < drift.std() / math.radians(ODOMETRY_DRIFT_SD_DEG_S) < 1.3
    assert abs(np.corrcoef(scale, drift)[0, 1]) < 0.2
    # a constant heading offset cancels: only the drift over the episode misleads
    odo = DeadReckoning(0, 0.0, 0.0, errors=(0.0, 0.0))
    odo.advance(3.0, 4.0, 0.1)
    assert odo.home_vector(0.0) == (-0.3, -0.4)


def test_same_seed_same_episode_other_seed_other_errors():
    layout = make_layout("rescue", **ALL)
    runs = []
    for seed in (4, 4, 6):
        env = gym.make(IDS["rescue"], layout=layout, max_time_s=15.0).unwrapped
        obs, _ = env.reset(seed=seed, options={"world_seed": 4})  # one map; the odometer follows the seed
        out = [obs]
        for k in range(150):
            obs, *_ = env.step(np.array([1.0, 0.3 * math.sin(0.1 * k)]))
            out.append(obs)
        runs.append(np.array(out))
    assert runs[0].tobytes() == runs[1].tobytes()
    w = layout.width
    assert np.array_equal(runs[0][:, :w - 4], runs[2][:, :w - 4])  # the map's inputs: the same
    assert not np.array_equal(runs[0][:, w - 4:w - 2], runs[2][:, w - 4:w - 2])  # the odometer's: not


def test_reset_without_a_seed_uses_the_world_seed():
    layout = make_layout("indoor", home_vector=True)
    env = gym.make(IDS["indoor"], layout=layout).unwrapped
    env.reset(options={"world_seed": 3})
    assert (env.sensors.odometry.scale_error, env.sensors.odometry.drift) == odometry_errors(3)


def test_heuristics_run_on_a_layout_with_on_board_inputs():
    from sim.baselines import make_baseline

    for scenario in ("indoor", "rescue", "inspection"):
        layout = make_layout(scenario, **ALL)
        env = gym.make(IDS[scenario], layout=layout, max_time_s=8.0)
        policy = make_baseline(env)
        obs, _ = env.reset(seed=0)
        policy.reset()
        for _ in range(80):
            obs, _, term, trunc, _ = env.step(policy(obs))
            if term or trunc:
                break


# ---- the batched engine ------------------------------------------------------------------------


def _lockstep(scenarios: list[str], layouts: list, seeds: list[int], steps: int, lean: bool) -> int:
    engine = BatchEngine([gym.make(IDS[s], layout=lay, max_time_s=4.0 + b) for b, (s, lay)
                          in enumerate(zip(scenarios, layouts, strict=True))])
    refs = [gym.make(IDS[s], layout=lay, max_time_s=4.0 + b) for b, (s, lay)
            in enumerate(zip(scenarios, layouts, strict=True))]
    obs = []
    for b, seed in enumerate(seeds):
        o, info = engine.reset(b, seed=seed)
        ro, rinfo = refs[b].reset(seed=seed)
        assert same_bits(o, ro) and same_bits(info, rinfo)
        obs.append(ro)
    rngs = [np.random.default_rng(b) for b in range(len(seeds))]
    ends = 0
    for k in range(steps):
        actions = [_drive(k, rngs[b], obs[b], refs[b].unwrapped.layout.lidar_width) for b in range(len(seeds))]
        active = engine.active.copy()
        out = engine.step_lean(actions) if lean else engine.step(actions)
        for b in range(len(seeds)):
            if not active[b]:
                continue
            ro, rr, rterm, rtrunc, rinfo = refs[b].step(actions[b])
            where = f"rover {b} step {k}"
            assert same_bits(np.array(out.obs[b]), ro), where
            assert same_bits(float(out.rewards[b]), float(rr)), where
            assert (bool(out.terminated[b]), bool(out.truncated[b])) == (rterm, rtrunc), where
            if not lean:
                assert same_bits(out.infos[b], rinfo), where
            elif rterm or rtrunc:
                assert same_bits(out.infos[b], rinfo), where
            obs[b] = ro
            if rterm or rtrunc:
                ends += 1
                o, _ = engine.reset(b, seed=seeds[b] + 1)
                ro, _ = refs[b].reset(seed=seeds[b] + 1)
                assert same_bits(o, ro)
                obs[b] = ro
    return ends


@pytest.mark.parametrize("lean", [False, True], ids=["step", "step_lean"])
def test_batch_engine_matches_reference_envs(lean):
    """Indoor and field rovers with on-board layouts (beacons: the layouts the kernel observes),
    the engine against one reference env each, bit for bit."""
    layouts = [make_layout("indoor", **ALL), make_layout("indoor", **ALL),
               make_layout("rescue", **ALL),
               make_layout("inspection", home_vector=True)]
    scenarios = ["indoor", "indoor", "rescue", "inspection"]
    assert _lockstep(scenarios, layouts, [0, 1, 2, 0], 90, lean) >= 2
