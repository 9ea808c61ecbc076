"""Every fitness term on scripted episodes whose totals are computed by hand."""

import numpy as np
import pytest
from sim_worlds_fixtures import box_world

from sim.envs import RoverIndoorEnv
from sim.fitness import FITNESS, TERMS, FitnessAccumulator
from sim.layout import make_layout
from sim.worlds.world import Rect

FORWARD = np.array([1.0, 0.0])  # 1 m/s
TURN_LEFT = np.array([0.0, 1.0])  # 90 deg/s


def scripted_env(world, **kwargs):
    layout = make_layout(lidar_sectors=8, num_targets=len(world.targets))
    return RoverIndoorEnv(layout=layout, world_factory=lambda seed: world, **kwargs)


def run(env, actions):
    infos = []
    for action in actions:
        _obs, reward, terminated, truncated, info = env.step(action)
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        infos.append(info)
        if terminated or truncated:
            break
    return infos, terminated, truncated


def test_out_through_fire_to_the_target_and_back():
    # x = 2.05 + 0.1 k: cells start at x = 5 (k = 30) and x = 10 (k = 80); fire spans
    # x in [6.2, 7] (entered at k = 42); the target zone starts at x = 10.2 (k = 82).
    world = box_world(30.0, 10.0, targets=[Rect(10.2, 4.0, 12.0, 6.0)],
                      hazards=[Rect(6.2, 4.0, 7.0, 6.0)], start_zone=Rect(0.0, 3.0, 3.0, 7.0))
    env = scripted_env(world)
    _obs, info = env.reset(seed=0)
    assert info["fitness"] == 0.0
    # out 90 steps to x = 11.05, half a turn in 20 steps, back 81 steps to x = 2.95
    actions = [FORWARD] * 90 + [TURN_LEFT] * 20 + [FORWARD] * 81
    infos, terminated, truncated = run(env, actions)
    last = infos[-1]
    assert terminated and not truncated and last["success"]
    assert len(infos) == 191
    steps_with_goal = [i for i, inf in enumerate(infos) if inf["reward_terms"]["goal"]]
    assert steps_with_goal == [81]  # the 82nd step
    expected = {
        "goal": 1000.0,
        "return": 2000.0,
        "exploration": 20.0,  # two new cells; the way back only crosses known cells
        "time": -19.1,  # 191 steps of 0.1 s
        "distance": -0.5 * (9.0 + 8.1),
        "collision": 0.0,
        "hazard": -600.0,  # through the fire on the way out and again on the way back
        "stagnation": 0.0,
    }
    assert last["fitness_terms"] == pytest.approx(expected, abs=1e-9)
    assert last["fitness"] == pytest.approx(1000 + 2000 + 20 - 19.1 - 8.55 - 600, abs=1e-9)
    assert last["targets_visited"] == 1 and last["collisions"] == 0
    assert last["sim_time"] == pytest.approx(19.1)


def test_slow_crash_counts_once_then_stuck_ends_it():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(8.05, 5.0, 0.0))
    env = scripted_env(world)
    env.reset(seed=0)
    infos, terminated, _ = run(env, [np.array([0.3, 0.0])] * 400)
    last = infos[-1]
    assert terminated and last["stuck"] and not last["severe_collision"]
    assert last["collisions"] == 1
    # the nose touches at x = 9.75 (step 57); stuck once x(k) - x(k - 50) < 0.5 m, i.e. once
    # x(k - 50) = 8.05 + 0.03 (k - 50) > 9.25: k = 91
    steps = len(infos)
    assert steps == 91
    terms = last["fitness_terms"]
    assert terms["collision"] == -500.0 and terms["stagnation"] == -100.0
    assert terms["time"] == pytest.approx(-0.1 * steps)
    # pressed against the wall the contact solver jitters by micrometres
    assert terms["distance"] == pytest.approx(-0.5 * (last["pose"][0] - 8.05), abs=1e-3)
    assert terms["goal"] == terms["return"] == terms["hazard"] == 0.0


def test_severe_collision_ends_the_episode():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(8.05, 5.0, 0.0))
    env = scripted_env(world)
    env.reset(seed=0)
    infos, terminated, _ = run(env, [FORWARD] * 50)
    last = infos[-1]
    assert terminated and last["severe_collision"]
    assert len(infos) in (17, 18)  # the nose (x + 0.25) reaches the wall after 1.7 m, i.e. 17 steps
    assert last["fitness_terms"]["collision"] == -500.0


def test_standing_still_is_stuck_after_five_seconds():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(5.0, 5.0, 0.0))
    env = scripted_env(world)
    env.reset(seed=0)
    infos, terminated, _ = run(env, [np.zeros(2)] * 100)
    assert terminated and len(infos) == 50
    assert infos[-1]["fitness"] == pytest.approx(-5.0 - 100.0)


def test_time_limit_truncates():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(5.0, 5.0, 0.0))
    env = scripted_env(world, max_time_s=2.0)
    env.reset(seed=0)
    infos, terminated, truncated = run(env, [TURN_LEFT] * 100)
    assert truncated and not terminated and len(infos) == 20


def test_exploration_is_capped():
    acc = FitnessAccumulator()
    for _ in range(FITNESS.exploration_cap_cells + 10):
        acc.step(new_cells=1)
    assert acc.totals["exploration"] == FITNESS.exploration_per_cell * FITNESS.exploration_cap_cells
    assert set(acc.totals) == set(TERMS)


# ---- charge_early_end (the training option `toolkit evolve --charge-early-end`) -------------------
def test_charge_early_end_bills_the_unused_time_of_a_stuck_episode():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(5.0, 5.0, 0.0))
    env = scripted_env(world, max_time_s=60.0, charge_early_end=True)
    env.reset(seed=0)
    infos, terminated, _ = run(env, [np.zeros(2)] * 100)  # the reward still sums the step's terms
    assert terminated and infos[-1]["stuck"] and len(infos) == 50
    # 5 s driven + 55 s charged = the whole 60 s at -1/s, plus the stagnation penalty
    assert infos[-1]["fitness_terms"]["time"] == pytest.approx(-60.0)
    assert infos[-1]["fitness"] == pytest.approx(-60.0 - 100.0)
    assert infos[-1]["reward_terms"]["time"] == pytest.approx(-0.1 - 55.0)


def test_charge_early_end_bills_a_severe_crash_and_leaves_full_episodes_alone():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(8.05, 5.0, 0.0))
    plain, charged = scripted_env(world), scripted_env(world, charge_early_end=True)
    results = []
    for env in (plain, charged):
        env.reset(seed=0)
        infos, terminated, _ = run(env, [FORWARD] * 50)
        assert terminated and infos[-1]["severe_collision"]
        results.append(infos[-1])
    unused = 300.0 - results[1]["sim_time"]
    assert results[1]["fitness"] == pytest.approx(results[0]["fitness"] - unused)
    # an episode that runs to the time limit is charged nothing extra
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(5.0, 5.0, 0.0))
    totals = []
    for charge in (False, True):
        env = scripted_env(world, max_time_s=2.0, charge_early_end=charge)
        env.reset(seed=0)
        infos, _terminated, truncated = run(env, [TURN_LEFT] * 100)
        assert truncated
        totals.append(infos[-1]["fitness"])
    assert totals[0] == totals[1]


def test_collision_penalty_replaces_the_per_collision_cost_only():
    world = box_world(10.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(8.05, 5.0, 0.0))
    lasts = []
    for penalty in (None, 50.0, 0.0):
        env = scripted_env(world, collision_penalty=penalty)
        env.reset(seed=0)
        infos, terminated, _ = run(env, [FORWARD] * 50)
        assert terminated and infos[-1]["severe_collision"] and infos[-1]["collisions"] == 1
        lasts.append(infos[-1])
    assert [last["fitness_terms"]["collision"] for last in lasts] == [-500.0, -50.0, 0.0]
    for last in lasts[1:]:  # every other term, and the collision count eval reports, are unchanged
        assert {k: v for k, v in last["fitness_terms"].items() if k != "collision"} == \
               {k: v for k, v in lasts[0]["fitness_terms"].items() if k != "collision"}
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="collision_penalty"):
            scripted_env(world, collision_penalty=bad)


def test_exploration_cap_replaces_the_scenarios_cap_only():
    # along y = 5 from x = 2.05 to 27.05: five new 5 m cells (x = 5, 10, 15, 20, 25)
    world = box_world(30.0, 10.0, targets=[Rect(1.0, 8.0, 2.0, 9.0)], start=(2.05, 5.0, 0.0))
    lasts = []
    for cap in (None, 2, 0, 400):
        env = scripted_env(world, exploration_cap=cap)
        env.reset(seed=0)
        infos, terminated, truncated = run(env, [FORWARD] * 250)
        assert not (terminated or truncated)
        lasts.append(infos[-1])
    assert [last["fitness_terms"]["exploration"] for last in lasts] == [50.0, 20.0, 0.0, 50.0]
    for last in lasts[1:]:  # every other term is unchanged
        assert {k: v for k, v in last["fitness_terms"].items() if k != "exploration"} == \
               {k: v for k, v in lasts[0]["fitness_terms"].items() if k != "exploration"}
    for bad in (-1, 2.5, True, float("nan")):
        with pytest.raises(ValueError, match="exploration_cap"):
            scripted_env(world, exploration_cap=bad)


# ---- goal_progress (the training option `toolkit evolve --goal-progress`) -------------------------
def test_goal_progress_pays_the_metres_closed_on_each_leg_and_changes_nothing_else():
    # the fire-and-back run above: out along y = 5 to the target (centre x = 11.1), reached at
    # x = 10.25; from then on the goal is the start (x = 2.05): 0.8 m further out, half a turn on the
    # spot, back to x = 2.95. Leg 1 closes 11.1 - 2.05 - (11.1 - 10.25) = 8.2 m; the leg home
    # telescopes to (10.25 - 2.05) - (2.95 - 2.05) = 7.3 m, the 0.8 m out and back included.
    world = box_world(30.0, 10.0, targets=[Rect(10.2, 4.0, 12.0, 6.0)],
                      hazards=[Rect(6.2, 4.0, 7.0, 6.0)], start_zone=Rect(0.0, 3.0, 3.0, 7.0))
    actions = [FORWARD] * 90 + [TURN_LEFT] * 20 + [FORWARD] * 81
    lasts, poses = [], []
    for w in (0.0, 10.0):
        env = scripted_env(world, goal_progress=w)
        env.reset(seed=0)
        infos, terminated, _ = run(env, actions)
        assert terminated and infos[-1]["success"]
        lasts.append(infos[-1])
        poses.append([inf["pose"] for inf in infos])
    assert poses[0] == poses[1]  # shaping never touches the dynamics
    assert lasts[1]["fitness_terms"]["goal"] - lasts[0]["fitness_terms"]["goal"] == pytest.approx(10.0 * 15.5, abs=1e-6)
    assert {k: v for k, v in lasts[1]["fitness_terms"].items() if k != "goal"} == \
           {k: v for k, v in lasts[0]["fitness_terms"].items() if k != "goal"}
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="goal_progress"):
            scripted_env(world, goal_progress=bad)


def test_goal_progress_earns_nothing_for_circling():
    world = box_world(30.0, 10.0, targets=[Rect(20.0, 4.0, 22.0, 6.0)])
    env = scripted_env(world, goal_progress=10.0)
    env.reset(seed=0)
    # a 3 m square (east towards the target, north, west, south; quarter turns on the spot) ends
    # where it started, so the shaping sums to zero although the first side earned 3 m of it
    infos, terminated, truncated = run(env, ([FORWARD] * 30 + [TURN_LEFT] * 10) * 4)
    assert len(infos) == 160 and not (terminated or truncated)
    assert infos[-1]["pose"][:2] == pytest.approx((2.05, 5.0), abs=1e-9)
    assert max(inf["fitness_terms"]["goal"] for inf in infos) == pytest.approx(10.0 * 3.0, abs=1e-6)
    assert infos[-1]["fitness_terms"]["goal"] == pytest.approx(0.0, abs=1e-6)
