"""run_episode records everything, and the greedy heuristic reaches the goal on some floors."""

import numpy as np

from sim.envs import RoverIndoorEnv
from sim.episode import run_episode
from sim.layout import make_layout
from sim.planners.indoor import GreedyRoomHeuristic


class CountingPolicy:
    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def __call__(self, obs):
        return np.array([0.6, 0.2])


def test_run_episode_records_aligned_traces():
    env = RoverIndoorEnv(layout=make_layout(lidar_sectors=12), max_time_s=20.0)
    policy = CountingPolicy()
    result = run_episode(env, policy, seed=4)
    assert policy.resets == 1
    assert result.steps == len(result.actions) == len(result.observations)
    assert result.trajectory.shape == (result.steps + 1, 3)
    assert result.observations.shape[1] == env.layout.width
    assert np.allclose(result.actions, [0.6, 0.2])
    assert result.fitness == sum(result.terms.values())
    assert result.time_s == result.steps * 0.1
    # replaying the recorded actions open-loop reproduces the recorded observations bit for bit
    obs, _ = env.reset(seed=4)
    for k, action in enumerate(result.actions):
        assert obs.tobytes() == result.observations[k].tobytes()
        obs, *_ = env.step(action)


def test_greedy_heuristic_completes_episodes():
    env = RoverIndoorEnv(layout=make_layout(lidar_sectors=16))
    heuristic = GreedyRoomHeuristic(env)
    results = [run_episode(env, heuristic, seed) for seed in range(4, 10)]
    assert sum(r.success for r in results) >= 4  # it succeeds on ~85 % of floors
    assert sum(r.targets_visited for r in results) >= 0.8 * 5 * len(results)
    for r in results:
        if r.success:
            assert r.terms["goal"] == 5000.0 and r.terms["return"] == 2000.0
            assert r.time_s <= 300.0
