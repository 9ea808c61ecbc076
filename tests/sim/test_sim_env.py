"""The Gymnasium contract: registration, exact spaces, check_env, determinism, sensors, render."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from sim_worlds_fixtures import box_world

import sim
from sim.envs import RoverIndoorEnv
from sim.fitness import TERMS
from sim.layout import make_layout
from sim.worlds.world import Rect

INFO_KEYS = {"reward_terms", "fitness_terms", "fitness", "success", "collisions", "targets_visited",
             "num_targets", "area_explored", "sim_time", "pose"}


def test_registered_on_import_and_space_reachable():
    assert "RoverIndoor-v0" in sim.ENV_IDS
    env = gym.make("RoverIndoor-v0", layout=make_layout(lidar_sectors=12).to_dict(), control_dt=0.02)
    env.reset(seed=3)
    space = env.unwrapped.space
    assert space.shapes and env.unwrapped.control_dt == 0.02
    env.close()


@pytest.mark.parametrize("layout", [make_layout(lidar_sectors=16), make_layout(lidar_sectors=None),
                                    make_layout(lidar_sectors=6, goal_mode="vector")])
def test_spaces_are_exact(layout):
    env = RoverIndoorEnv(layout=layout)
    obs_space = env.observation_space
    assert obs_space.dtype == np.float64 and obs_space.shape == (layout.width,)
    assert np.array_equal(obs_space.low, [s.low for s in layout.inputs])
    assert np.array_equal(obs_space.high, [s.high for s in layout.inputs])
    assert env.action_space.dtype == np.float64 and env.action_space.shape == (2,)
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    obs, info = env.reset(seed=5)
    assert obs.dtype == np.float64 and obs in obs_space
    assert INFO_KEYS <= set(info) and set(info["reward_terms"]) == set(TERMS)


def test_check_env():
    check_env(gym.make("RoverIndoor-v0", render_mode="rgb_array").unwrapped, skip_render_check=False)


def _rollout(seed, layout, steps=150):
    env = RoverIndoorEnv(layout=layout)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(99)
    out = [obs.tobytes()]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        out.append(obs.tobytes() + np.float64(reward).tobytes())
        if terminated or truncated:
            break
    return out


def test_same_seed_same_actions_identical_bits():
    layout = make_layout(lidar_sectors=None)
    assert _rollout(11, layout) == _rollout(11, layout)
    assert _rollout(11, layout) != _rollout(12, layout)


def test_observation_has_no_global_position():
    """Two start positions with identical surroundings give identical observations."""
    layout = make_layout(lidar_sectors=8, num_targets=1)
    worlds = [box_world(12.0, 10.0, targets=[Rect(100, 100, 101, 101)], start=(5.0, 5.0, 0.2)),
              box_world(12.0, 10.0, targets=[Rect(100, 100, 101, 101)], start=(7.0, 5.0, 0.2))]
    # shift the second box so the rover sits at the same place relative to the walls
    worlds[1].walls = worlds[1].walls + np.array([2.0, 0.0, 2.0, 0.0])
    worlds[1].walls[0] = [2.0, 0.0, 14.0, 0.0]
    worlds[1].walls[2] = [14.0, 10.0, 2.0, 10.0]
    obs = []
    for world in worlds:
        env = RoverIndoorEnv(layout=layout, world_factory=lambda seed, w=world: w)
        obs.append(env.reset(seed=0)[0])
    assert np.allclose(obs[0], obs[1], atol=1e-12)


def test_compass_beacons_and_hazard():
    target = Rect(6.0, 8.0, 8.0, 9.0)  # 3 m ahead-left of the start
    world = box_world(12.0, 10.0, targets=[target], hazards=[Rect(3.0, 1.0, 4.0, 2.0)],
                      start=(5.0, 5.0, 0.0))
    layout = make_layout(lidar_sectors=4, num_targets=1)
    env = RoverIndoorEnv(layout=layout, world_factory=lambda seed: world)
    obs, _ = env.reset(seed=0)
    named = dict(zip(layout.names, obs, strict=True))
    assert named["heading_sin"] == 0.0 and named["heading_cos"] == 1.0
    assert named["target0_left"] == 1.0 and named["target0_right"] == 0.0
    # nearest fire corner at (4, 2): distance sqrt(1 + 9); heat fades to 0 at 3 m
    assert named["hazard"] == pytest.approx(1.0 - math.sqrt(10.0) / 3.0 if math.sqrt(10) < 3 else 0.0)
    for _ in range(20):  # turn half a circle: the target is now to the right
        obs, *_ = env.step(np.array([0.0, 1.0]))
    named = dict(zip(layout.names, obs, strict=True))
    assert named["heading_sin"] == pytest.approx(0.0, abs=1e-9) and named["heading_cos"] == pytest.approx(-1.0)
    assert named["target0_left"] == 0.0 and named["target0_right"] == 1.0


def test_hazard_level_near_fire():
    world = box_world(12.0, 10.0, targets=[Rect(10, 8, 11, 9)], hazards=[Rect(6.0, 4.0, 8.0, 6.0)],
                      start=(4.5, 5.0, 0.0))
    layout = make_layout(lidar_sectors=4, num_targets=1)
    env = RoverIndoorEnv(layout=layout, world_factory=lambda seed: world)
    obs, _ = env.reset(seed=0)
    assert obs[-1] == pytest.approx(0.5)  # 1.5 m from the fire, half of the 3 m falloff
    for _ in range(20):
        obs, _r, _te, _tr, info = env.step(np.array([1.0, 0.0]))
    assert obs[-1] == 1.0 and info["fitness_terms"]["hazard"] == -300.0


def test_vector_goal_mode_points_at_the_next_target():
    near, far = Rect(4.0, 8.0, 6.0, 9.0), Rect(25.0, 4.0, 27.0, 6.0)
    world = box_world(30.0, 10.0, targets=[far, near], start=(5.0, 5.0, 0.0))
    layout = make_layout(lidar_sectors=4, goal_mode="vector", num_targets=2)
    env = RoverIndoorEnv(layout=layout, world_factory=lambda seed: world)
    obs, _ = env.reset(seed=0)
    named = dict(zip(layout.names, obs, strict=True))
    # nearest target centre (5, 8.5) is 3.5 m straight to the left: (0, 0.35)
    assert named["goal_dx"] == pytest.approx(0.0, abs=1e-12)
    assert named["goal_dy"] == pytest.approx(0.35)
    for _ in range(10):  # face north: the goal is dead ahead
        obs, *_ = env.step(np.array([0.0, 1.0]))
    named = dict(zip(layout.names, obs, strict=True))
    assert named["goal_dx"] == pytest.approx(0.35) and named["goal_dy"] == pytest.approx(0.0, abs=1e-9)
    env.visited[1] = True  # once visited, the far one is next: 20.5 m away, saturated to norm 1
    obs = env._observe()
    named = dict(zip(layout.names, obs, strict=True))
    assert math.hypot(named["goal_dx"], named["goal_dy"]) == pytest.approx(1.0)
    assert named["goal_dy"] < -0.99  # east is to the right when facing north


def test_render_rgb_array():
    env = RoverIndoorEnv(render_mode="rgb_array")
    env.reset(seed=2)
    for _ in range(5):
        env.step(np.array([1.0, 0.0]))
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (300, 400, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) >= 5  # walls, floor, zones, rover...
    assert RoverIndoorEnv().render() is None


def test_layout_target_count_must_match_world():
    env = RoverIndoorEnv(layout=make_layout(num_targets=3))
    with pytest.raises(ValueError):
        env.reset(seed=0)


def test_fifty_hertz_control_and_reverse():
    world = box_world(20.0, 10.0, targets=[Rect(15, 8, 16, 9)], start=(5.0, 5.0, 0.0))
    layout = make_layout(lidar_sectors=4, num_targets=1)
    env = RoverIndoorEnv(layout=layout, world_factory=lambda seed: world, control_dt=0.02,
                         allow_reverse=True)
    env.reset(seed=0)
    for _ in range(50):
        *_, info = env.step(np.array([1.0, 0.0]))
    assert info["sim_time"] == pytest.approx(1.0) and info["pose"][0] == pytest.approx(6.0, abs=1e-9)
    for _ in range(25):
        *_, info = env.step(np.array([-1.0, 0.0]))
    assert info["pose"][0] == pytest.approx(5.5, abs=1e-9)
    assert info["fitness_terms"]["distance"] == pytest.approx(-0.5 * 1.5)


def test_draw_world_on_matplotlib_axes(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.episode import run_episode
    from sim.render import draw_world

    env = RoverIndoorEnv(max_time_s=3.0)
    result = run_episode(env, lambda obs: np.array([1.0, 0.1]), seed=1)
    fig, ax = plt.subplots()
    draw_world(ax, env.world, result.trajectory, env.visited)
    fig.savefig(tmp_path / "map.png")
    plt.close(fig)
    assert (tmp_path / "map.png").stat().st_size > 1000
    assert len(ax.lines) >= len(env.world.walls)
