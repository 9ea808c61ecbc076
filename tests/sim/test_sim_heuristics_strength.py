"""The strengthened sensor-only heuristics (issue 23): fast checks of the behaviours the
screening in docs/heuristics.md chose, each on a short episode or on the controller's own state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.baselines import make_baseline
from sim.envs import RoverIndoorEnv, RoverInspectionEnv, RoverRescueEnv
from sim.episode import run_episode
from sim.heuristics.inspection import ReactiveCheckpointSearch
from sim.heuristics.rescue import ReactiveSpiralSearch, square_rings
from sim.layout import make_layout

SHORT = [
    (RoverIndoorEnv, {"layout": make_layout("indoor")}, 5_000_000),
    (RoverRescueEnv, {}, 5_000_001),
    (RoverInspectionEnv, {"layout": make_layout("inspection", goal_mode="vector")}, 5_000_002),
]


@pytest.mark.parametrize(("env_cls", "kw", "seed"), SHORT)
def test_same_seed_same_episode(env_cls: type, kw: dict, seed: int) -> None:
    env = env_cls(**kw)
    a = run_episode(env, make_baseline(env), seed, max_steps=300)
    b = run_episode(env, make_baseline(env), seed, max_steps=300)
    assert np.array_equal(a.actions, b.actions)
    assert np.array_equal(a.trajectory, b.trajectory)
    assert a.trajectory[-1, :2].tolist() != a.trajectory[0, :2].tolist()  # it drove somewhere


def test_square_rings_start_at_the_first_ring_and_step_out_by_the_lane() -> None:
    pts = np.array(square_rings(24.0, 12.0, rings=3, step=12.0))
    cheb = np.max(np.abs(pts), axis=1)
    assert cheb.min() == pytest.approx(24.0)  # nothing swept inside the first ring
    assert sorted(set(np.round(cheb, 6))) == [24.0, 36.0, 48.0]
    gaps = np.hypot(*np.diff(pts, axis=0).T)
    assert gaps.max() <= 12.0 + 1e-9  # waypoints no farther apart than a lane


def test_rescue_keeps_searching_with_fewer_than_three_found() -> None:
    env = RoverRescueEnv()
    ctl = make_baseline(env)
    assert isinstance(ctl, ReactiveSpiralSearch)
    ctl.odo.x, ctl.odo.y = 40.0, 0.0
    ctl.t = ctl.max_time_s - 30.0  # far too little time to get home
    ctl.tracker.visited[:2] = True
    assert not ctl._should_home()  # two found: only more search can still make it a success
    ctl.tracker.visited[2] = True
    assert ctl._should_home()  # three: the mission is a success, home for the bonus


def test_inspection_measures_the_distance_it_closes_on_a_saturated_goal() -> None:
    """The controller's own progress integral (speed x cos(motion - bearing)) tracks how much
    nearer the checkpoint really came (read here from the world, which the controller never sees)."""
    env = RoverInspectionEnv(layout=make_layout("inspection", goal_mode="vector"))
    ctl = make_baseline(env)
    assert isinstance(ctl, ReactiveCheckpointSearch)
    obs, info = env.reset(seed=5_000_003)
    ctl.reset()
    world = env.unwrapped.world

    def nearest(x: float, y: float) -> float:
        return min(math.hypot((t.x0 + t.x1) / 2 - x, (t.y0 + t.y1) / 2 - y) for t in world.targets)

    x0, y0, _ = info["pose"]
    d0 = nearest(x0, y0)
    for _ in range(150):
        obs, _r, term, trunc, info = env.step(ctl(obs))
        assert not (term or trunc)
    x1, y1, _ = info["pose"]
    closed_true = d0 - nearest(x1, y1)
    assert closed_true > 3.0
    # the odometry's surface-scale calibration is an average: allow its error (gravel 0.7 vs 0.8)
    assert ctl._vclosed == pytest.approx(closed_true, rel=0.35, abs=1.0)


def test_indoor_homes_to_the_hallways_end_wall() -> None:
    """Once every room is (believed) done near the start, the rover drives the hallway back to its
    end wall, the landmark of the start zone, instead of circling a drifting odometry origin."""
    env = RoverIndoorEnv(layout=make_layout("indoor"))
    ctl = make_baseline(env)
    obs, info = env.reset(seed=5_000_004)
    ctl.reset()
    for _ in range(25):
        obs, _r, _term, _trunc, info = env.step(ctl(obs))
    x_out = info["pose"][0]
    real_update = ctl.tracker.update

    def all_done(*args: object) -> list[int]:  # as if all five rooms were done (a lit beacon would undo it)
        out = real_update(*args)
        ctl.tracker.visited[:] = True
        return out

    ctl.tracker.update = all_done
    states = set()
    for _ in range(100):
        obs, _r, term, trunc, info = env.step(ctl(obs))
        states.add(ctl.state)
        if term or trunc:
            break
    assert "home-wall" in states
    x_end = info["pose"][0]
    assert x_out > 2.5 > x_end  # it had left the start zone, and came back into it
