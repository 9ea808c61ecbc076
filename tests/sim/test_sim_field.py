"""Scenarios B (RoverRescue-v0) and C (RoverInspection-v0): contract, physics of the new features,
scripted fitness totals computed by hand, solvability over many seeds, the baselines."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from sim_worlds_fixtures import box_world

import sim
from sim.envs import RoverIndoorEnv, RoverInspectionEnv, RoverRescueEnv
from sim.envs.field import plume_level
from sim.envs.inspection import inspection_world
from sim.envs.rescue import rescue_world
from sim.fitness import INSPECTION_FITNESS, RESCUE_FITNESS, TERMS
from sim.layout import make_layout
from sim.scenarios import SCENARIOS
from sim.worlds.features import Plume, ScheduledGate, Surface, Terrain, slope_traction, tilt_inputs
from sim.worlds.grid import ROVER_CLEARANCE_M, OccupancyGrid, world_grid
from sim.worlds.inspection import generate_inspection
from sim.worlds.rescue import generate_rescue
from sim.worlds.world import MovingObstacle, Rect

FORWARD = np.array([1.0, 0.0])
TURN_LEFT = np.array([0.0, 1.0])


def run(env, actions):
    infos = []
    terminated = truncated = False
    for action in actions:
        _obs, reward, terminated, truncated, info = env.step(action)
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        infos.append(info)
        if terminated or truncated:
            break
    return infos, terminated, truncated


# Every new map costs a LIDAR culling table (sim.lidar, seconds for the 200 m plant): the tests
# share maps 0 and 1, and check_env's random seeds are folded onto them.
CACHED = {"RoverRescue-v0": rescue_world, "RoverInspection-v0": inspection_world}


@pytest.mark.parametrize("env_id", ["RoverRescue-v0", "RoverInspection-v0"])
def test_registered_and_check_env(env_id):
    assert env_id in sim.ENV_IDS
    assert gym.spec(env_id).entry_point.startswith("sim.envs.")
    factory = CACHED[env_id]
    env = gym.make(env_id, render_mode="rgb_array", world_factory=lambda s: factory(s % 2)).unwrapped
    check_env(env, skip_render_check=False)
    obs, info = env.reset(seed=1)
    assert obs in env.observation_space and set(info["reward_terms"]) == set(TERMS)
    assert env.space.shapes
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and len(np.unique(img.reshape(-1, 3), axis=0)) >= 5


def test_layouts_tilt_targets_and_transfer():
    rescue, inspection, indoor = make_layout("rescue"), make_layout("inspection"), make_layout("indoor")
    assert rescue.num_targets == 4 and inspection.num_targets == 5 and indoor.num_targets == 5
    assert rescue.tilt and inspection.tilt and not indoor.tilt
    assert rescue.names[-3:] == ("tilt_pitch", "tilt_roll", "hazard")
    assert rescue.width == 16 + 2 + 8 + 2 + 1 and inspection.width == 16 + 2 + 10 + 2 + 1
    assert rescue.lidar_range_m == 20.0 and indoor.lidar_range_m == 10.0
    # transfer: vector goal mode + tilt everywhere gives the same inputs in every scenario
    shared = [make_layout(s, goal_mode="vector", tilt=True) for s in ("indoor", "rescue", "inspection")]
    assert len({layout.names for layout in shared}) == 1
    # indoor with tilt reads zeros there and otherwise the same observation as without
    plain, tilted = RoverIndoorEnv(), RoverIndoorEnv(layout=make_layout(tilt=True))
    a, b = plain.reset(seed=3)[0], tilted.reset(seed=3)[0]
    assert np.array_equal(b[-3:-1], [0.0, 0.0]) and np.array_equal(np.delete(b, [-3, -2]), a)
    # a 5-beacon controller runs on the 4-survivor map: the fifth pair reads 0
    env = RoverRescueEnv(layout=make_layout("rescue", num_targets=5))
    obs, _ = env.reset(seed=1)
    names = env.layout.names
    assert obs[names.index("target4_left")] == 0.0 and obs[names.index("target4_right")] == 0.0
    with pytest.raises(ValueError):
        RoverInspectionEnv(layout=make_layout("inspection", num_targets=4)).reset(seed=1)
    assert SCENARIOS["rescue"].fitness is RESCUE_FITNESS and INSPECTION_FITNESS.goal == 500.0


def _rollout(cls, seed, steps=120):
    env = cls(layout=make_layout(cls.scenario, lidar_sectors=None))
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(7)
    out = [obs.tobytes()]
    for _ in range(steps):
        obs, reward, terminated, truncated, _info = env.step(rng.uniform(-1, 1, 2))
        out.append(obs.tobytes() + np.float64(reward).tobytes())
        if terminated or truncated:
            break
    return out


@pytest.mark.parametrize("cls", [RoverRescueEnv, RoverInspectionEnv])
def test_same_seed_same_actions_identical_bits(cls):
    assert _rollout(cls, 0) == _rollout(cls, 0)
    assert _rollout(cls, 0) != _rollout(cls, 1)


def test_rescue_maps_solvable_and_as_specified():
    for seed in range(60):
        world = generate_rescue(seed)
        assert (world.width, world.height) == (100.0, 100.0) and len(world.targets) == 4
        grid = world_grid(world, ROVER_CLEARANCE_M)
        reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
        for zone in world.targets:
            assert reach[grid.cells_in(zone)].any(), f"seed {seed}: survivor {zone} unreachable"
            cx, cy = zone.centre
            assert math.hypot(cx - world.start[0], cy - world.start[1]) >= 25.0
            for plume in world.plumes:  # never gassed where it lies: reachable at any time
                assert plume.band_distance(cx, cy) > plume.radius + 1.0
        centres = [z.centre for z in world.targets]
        spread = min(math.dist(a, b) for i, a in enumerate(centres) for b in centres[i + 1:])
        assert spread >= 15.0, f"seed {seed}: survivors only {spread:.1f} m apart"
        for plume in world.plumes:
            assert plume.band_distance(world.start[0], world.start[1]) > plume.radius + 3.0
        assert len(world.plumes) >= 1 and len(world.debris) >= 20 and world.terrain is not None
        assert world.reachable_cells.sum() > 300
    a, b = generate_rescue(9), generate_rescue(9)
    assert np.array_equal(a.static_segments(), b.static_segments()) and a.targets == b.targets


def test_inspection_plants_solvable_with_every_gate_shut():
    for seed in range(15):
        world = generate_inspection(seed)
        assert (world.width, world.height) == (200.0, 200.0) and len(world.targets) == 5
        gates = [ob for ob in world.obstacles if isinstance(ob, ScheduledGate)]
        vehicles = [ob for ob in world.obstacles if isinstance(ob, MovingObstacle)]
        assert len(gates) >= 1 and len(vehicles) >= 1
        grid = world_grid(world, ROVER_CLEARANCE_M)
        c = ROVER_CLEARANCE_M
        for gate in gates:
            r = gate.closed_rect
            grid.block_rect(r.x0 - c, r.y0 - c, r.x1 + c, r.y1 + c)
        reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
        for zone in world.targets:
            assert reach[grid.cells_in(zone)].any(), f"seed {seed}: checkpoint {zone} unreachable"
        assert reach[grid.cells_in(world.start_zone)].any()
        assert {s.kind for s in world.surfaces} == {"concrete"} and world.base_traction < 1.0


def test_bounded_segment_blocking_matches_the_whole_grid():
    rng = np.random.default_rng(0)
    for _ in range(20):
        seg = rng.uniform(0.0, 10.0, 4)
        fast = OccupancyGrid(10.0, 8.0)
        fast.block_segments(seg[None, :], 0.35)
        xs = (np.arange(fast.cols) + 0.5) * fast.resolution
        ys = (np.arange(fast.rows) + 0.5) * fast.resolution
        px, py = np.meshgrid(xs, ys)
        ax, ay, bx, by = seg
        ex, ey = bx - ax, by - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        assert np.array_equal(fast.free, np.hypot(px - (ax + t * ex), py - (ay + t * ey)) > 0.35)


def _field_world(scenario, targets, **kwargs):
    world = box_world(40.0, 10.0, targets=targets, start_zone=Rect(0.0, 3.0, 3.0, 7.0), **kwargs)
    world.scenario = scenario
    return world


def test_rescue_scripted_survivors_plume_and_return():
    survivors = [Rect(8.0, 4.0, 9.0, 6.0), Rect(14.0, 4.0, 15.0, 6.0), Rect(20.0, 4.0, 21.0, 6.0),
                 Rect(35.0, 8.0, 36.0, 9.0)]
    world = _field_world("rescue", survivors)
    world.plumes = [Plume((11.0, 5.0), (1.0, 0.0), 0.0, 50.0, 0.5)]  # no wind: it stays put
    env = RoverRescueEnv(layout=make_layout("rescue", lidar_sectors=8), world_factory=lambda s: world)
    env.reset(seed=0)
    # out 190 steps to x = 21.05, half a turn, back 181 steps to x = 2.95 (inside the base)
    infos, terminated, truncated = run(env, [FORWARD] * 190 + [TURN_LEFT] * 20 + [FORWARD] * 181)
    last = infos[-1]
    assert terminated and not truncated and len(infos) == 391 and last["returned"]
    assert [i for i, inf in enumerate(infos) if inf["reward_terms"]["goal"]] == [59, 119, 179]
    assert not infos[178]["success"] and infos[179]["success"]  # 3 of 4 is success
    assert last["survivors_found"] == 3
    expected = {"goal": 3000.0, "return": 1000.0, "exploration": 40.0, "time": -39.1,
                "distance": -0.5 * (19.0 + 18.1), "collision": 0.0, "hazard": -600.0, "stagnation": 0.0}
    assert last["fitness_terms"] == pytest.approx(expected, abs=1e-6)
    assert last["fitness"] == pytest.approx(sum(expected.values()), abs=1e-6)
    assert last["area_explored"] == pytest.approx(5 / 16)


def test_inspection_scripted_checkpoints_and_return():
    checkpoints = [Rect(6.0 + 4 * k, 4.0, 7.0 + 4 * k, 6.0) for k in range(5)]  # last at x = 22..23
    env = RoverInspectionEnv(layout=make_layout("inspection", lidar_sectors=8),
                             world_factory=lambda s: _field_world("inspection", checkpoints))
    env.reset(seed=0)
    infos, terminated, _ = run(env, [FORWARD] * 210 + [TURN_LEFT] * 20 + [FORWARD] * 201)
    last = infos[-1]
    assert terminated and last["success"] and len(infos) == 431 and last["checkpoints_visited"] == 5
    assert not infos[-2]["success"]  # all five, but success only on the return
    expected = {"goal": 2500.0, "return": 1000.0, "exploration": 40.0, "time": -43.1,
                "distance": -0.5 * (21.0 + 20.1), "collision": 0.0, "hazard": 0.0, "stagnation": 0.0}
    assert last["fitness_terms"] == pytest.approx(expected, abs=1e-6)


def test_slope_slows_the_rover_and_shows_on_the_tilt_inputs():
    world = _field_world("rescue", [Rect(35.0, 8.0, 36.0, 9.0)] * 4, start=(12.0, 5.0, 0.0))
    world.terrain = Terrain([20.0], [5.0], [4.0], [6.0])  # a hill ahead (east)
    env = RoverRescueEnv(layout=make_layout("rescue", lidar_sectors=8), world_factory=lambda s: world)
    obs, info = env.reset(seed=0)
    names = env.layout.names
    pitch, roll = obs[names.index("tilt_pitch")], obs[names.index("tilt_roll")]
    along, across = world.terrain.slopes(12.0, 5.0, 0.0)
    assert along > 0.2 and across == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(math.atan(along) / math.radians(30.0)) and pitch > 0.3 and roll == 0.0
    assert info["traction"] == pytest.approx(slope_traction(along, across)) and info["traction"] < 0.7
    x0 = info["pose"][0]
    for _ in range(5):  # climbing: each step covers 0.1 s x traction at its start
        expected = info["traction"] * 0.1
        _obs, _r, _te, _tr, info = env.step(FORWARD)
        assert info["pose"][0] - x0 == pytest.approx(expected, abs=1e-9)
        x0 = info["pose"][0]
    for _ in range(10):  # face north: the hill is on the right, so the left side is down
        obs, *_ = env.step(TURN_LEFT)
    assert obs[names.index("tilt_roll")] < -0.3
    assert abs(obs[names.index("tilt_pitch")]) < 0.05
    assert tilt_inputs(10.0, -10.0) == (1.0, -1.0)  # saturates


def test_surface_traction_scales_speed():
    world = _field_world("inspection", [Rect(35.0, 8.0, 36.0, 9.0)] * 5, start=(5.0, 5.0, 0.0))
    world.base_traction = 0.7
    world.surfaces = [Surface(Rect(8.0, 0.0, 40.0, 10.0), 1.0, "concrete")]
    env = RoverInspectionEnv(layout=make_layout("inspection", lidar_sectors=8), world_factory=lambda s: world)
    env.reset(seed=0)
    infos, *_ = run(env, [FORWARD] * 10)
    assert infos[-1]["pose"][0] == pytest.approx(5.7, abs=1e-9)  # gravel: 0.7 m/s
    infos, *_ = run(env, [FORWARD] * 60)
    assert infos[-1]["traction"] == 1.0


def test_plume_drifts_in_closed_form_and_is_sensed():
    plume = Plume((-10.0, 5.0), (1.0, 0.0), 0.5, 60.0, 2.0, phase_m=10.0)
    assert plume.centre(0.0) == (0.0, 5.0) and plume.centre(20.0) == pytest.approx((10.0, 5.0))
    assert plume.centre(20.0 + 120.0) == pytest.approx(plume.centre(20.0))  # wraps after 60 m
    world = _field_world("rescue", [Rect(35.0, 8.0, 36.0, 9.0)] * 4, start=(10.0, 5.0, 0.0))
    world.plumes = [plume]
    env = RoverRescueEnv(layout=make_layout("rescue", lidar_sectors=8), world_factory=lambda s: world)
    obs, _ = env.reset(seed=0)
    assert obs[-1] == pytest.approx(1.0 - 8.0 / 3.0 if 8.0 < 3.0 else 0.0)
    # the centre is at x = 0.5 t: the edge is 8 - 0.5 t from the rover, felt within 3 m
    infos, *_ = run(env, [np.zeros(2)] * 40)
    assert infos[-1]["sim_time"] == pytest.approx(4.0) and env._observe()[-1] == 0.0
    env.stagnation.reset(10.0, 5.0)  # standing still on purpose: not a stuck rover here
    infos, *_ = run(env, [np.zeros(2)] * 40)  # t = 8 s: edge 4 m away
    env.stagnation.reset(10.0, 5.0)
    infos, *_ = run(env, [np.zeros(2)] * 40)  # t = 12 s: edge 2 m away
    assert env._observe()[-1] == pytest.approx(plume_level(world, 10.0, 5.0, 12.0)) == pytest.approx(1.0 / 3.0)
    assert infos[-1]["fitness_terms"]["hazard"] == 0.0
    env.stagnation.reset(10.0, 5.0)
    infos, *_ = run(env, [np.zeros(2)] * 45)  # t = 16.5 s: it has reached the rover, one entry
    assert infos[-1]["fitness_terms"]["hazard"] == -300.0 and env._observe()[-1] == 1.0


def test_gate_schedule_blocks_then_lets_through():
    gate = ScheduledGate(0.3, 2.0, (10.0, 5.0), (10.0, 9.5), 1.0, closed_s=20.0, open_s=100.0)
    assert gate.state(3.0) == (10.0, 5.0, 0.0, 0.0) and gate.is_closed(3.0)
    assert gate.position(20.0 + 4.5) == pytest.approx((10.0, 9.5)) and not gate.is_closed(30.0)
    assert gate.velocity(21.0) == (0.0, 1.0) and gate.velocity(126.0) == (0.0, -1.0)
    assert gate.position(3.0 + gate.period) == pytest.approx(gate.position(3.0))

    def gated_env():
        world = _field_world("inspection", [Rect(35.0, 4.0, 36.0, 6.0)] * 5, start=(9.0, 5.0, 0.0),
                             obstacles=[gate])
        return RoverInspectionEnv(layout=make_layout("inspection", lidar_sectors=None),
                                  world_factory=lambda s: world)

    env = gated_env()
    obs, _ = env.reset(seed=0)
    assert obs[0] * 20.0 == pytest.approx(10.0 - 0.3 - 9.0)  # the LIDAR sees the closed gate
    infos, *_ = run(env, [np.array([0.3, 0.0])] * 30)  # the nose (9.25) meets the gate (9.7)
    assert infos[-1]["collisions"] == 1 and infos[-1]["fitness_terms"]["collision"] == -500.0
    assert infos[-1]["pose"][0] < 9.46
    env = gated_env()
    env.reset(seed=0)
    for _ in range(7):  # wait 28 s in front of it (not counted as stuck: this is a test)
        env.stagnation.reset(9.0, 5.0)
        infos, terminated, _ = run(env, [np.zeros(2)] * 40)
        assert not terminated
    assert env._observe()[0] == 1.0  # open: nothing ahead within 20 m (the far wall is 31 m away)
    env.stagnation.reset(9.0, 5.0)
    infos, *_ = run(env, [FORWARD] * 30)
    assert infos[-1]["pose"][0] > 11.5 and infos[-1]["collisions"] == 0


def test_spiral_sweep_finds_three_survivors():
    from sim.planners.rescue import SpiralSweepHeuristic, spiral_points

    pts = spiral_points(50.0, 50.0, 100.0, 100.0)
    assert pts[:3] == [(50.0, 50.0), (60.0, 50.0), (60.0, 60.0)] and len(pts) > 80
    env = RoverRescueEnv()
    policy = SpiralSweepHeuristic(env)
    obs, info = env.reset(seed=0)
    policy.reset()
    while not info["success"]:
        obs, _r, terminated, truncated, info = env.step(policy(obs))
        assert not (terminated or truncated), info
    assert info["survivors_found"] >= 3 and info["collisions"] == 0


def test_greedy_checkpoint_plans_around_shut_gates_and_completes():
    from sim.planners.inspection import GreedyCheckpointHeuristic

    # a wall across a 40 m x 20 m yard at x = 20 with a gated opening in the middle (shut for
    # 500 s) and a permanently open one near the top; checkpoints on both sides; a forklift
    width, height = 40.0, 20.0
    gate = ScheduledGate(0.3, 1.6, (20.0, 10.0), (20.0, 13.4), 0.6, closed_s=500.0, open_s=50.0)
    world = box_world(width, height, targets=[Rect(6.0, 15.0, 8.0, 17.0), Rect(12.0, 3.0, 14.0, 5.0),
                                              Rect(30.0, 3.0, 32.0, 5.0), Rect(34.0, 14.0, 36.0, 16.0),
                                              Rect(26.0, 9.0, 28.0, 11.0)],
                      start=(2.5, 10.0, 0.0), start_zone=Rect(1.0, 8.0, 4.0, 12.0),
                      obstacles=[gate, MovingObstacle(0.6, 0.4, (24.0, 6.5), (36.0, 6.5), 0.8)])
    world.walls = np.concatenate([world.walls, [[20.0, 0.0, 20.0, 8.4], [20.0, 11.6, 20.0, 16.0]]])
    world.scenario = "inspection"
    world.base_traction = 0.7
    world.surfaces = [Surface(Rect(0.0, 8.0, 40.0, 12.0), 1.0, "concrete")]
    env = RoverInspectionEnv(layout=make_layout("inspection", lidar_sectors=8), world_factory=lambda s: world,
                             max_time_s=400.0)
    from sim.episode import run_episode

    result = run_episode(env, GreedyCheckpointHeuristic(env), seed=0)
    assert result.success and result.targets_visited == 5 and result.collisions == 0
    # it never went through the gated opening
    through = (np.abs(result.trajectory[:, 0] - 20.0) < 0.5) & (np.abs(result.trajectory[:, 1] - 10.0) < 1.6)
    assert not through.any()


@pytest.mark.parametrize("cls", [RoverRescueEnv, RoverInspectionEnv])
def test_stuck_and_time_limit_terms(cls):
    world = _field_world(cls.scenario, [Rect(35.0, 8.0, 36.0, 9.0)] * 5, start=(5.0, 5.0, 0.0))
    env = cls(layout=make_layout(cls.scenario, lidar_sectors=8, num_targets=5), world_factory=lambda s: world)
    env.reset(seed=0)
    infos, terminated, _ = run(env, [np.zeros(2)] * 100)
    assert terminated and len(infos) == 50 and infos[-1]["stuck"]
    assert infos[-1]["fitness"] == pytest.approx(-5.0 - 100.0)
    env = cls(layout=make_layout(cls.scenario, lidar_sectors=8, num_targets=5), world_factory=lambda s: world,
              max_time_s=2.0)
    assert cls().max_time_s == SCENARIOS[cls.scenario].max_time_s == (1200.0 if cls is RoverRescueEnv else 1500.0)
    assert RoverIndoorEnv().max_time_s == SCENARIOS["indoor"].max_time_s
    env.reset(seed=0)
    infos, terminated, truncated = run(env, [TURN_LEFT] * 100)
    assert truncated and not terminated and len(infos) == 20


def test_make_baseline_picks_the_scenario_heuristic():
    from sim.baselines import make_baseline
    from sim.planners.indoor import GreedyRoomHeuristic
    from sim.planners.inspection import GreedyCheckpointHeuristic
    from sim.planners.rescue import SpiralSweepHeuristic

    assert type(make_baseline(RoverIndoorEnv(), kind="planner")) is GreedyRoomHeuristic
    assert type(make_baseline(gym.make("RoverRescue-v0"), kind="planner")) is SpiralSweepHeuristic
    assert type(make_baseline(RoverInspectionEnv(), kind="planner")) is GreedyCheckpointHeuristic


def test_a_shorter_lidar_range_clips_and_rescales_the_same_ranges():
    """Same map, same drive: every LIDAR input at 5 m is min(1, 4 x the 20 m input); nothing else moves."""
    envs = [RoverInspectionEnv(layout=make_layout("inspection", 4, "vector", lidar_range_m=m), max_time_s=30.0)
            for m in (None, 5.0)]
    obs = [e.reset(seed=3)[0] for e in envs]
    seen_near = seen_far = False
    for step in range(120):
        action = np.array([1.0, 0.3 if step < 60 else -0.5])
        far, near = obs
        np.testing.assert_allclose(near[:4], np.minimum(1.0, far[:4] * 4.0), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(near[4:], far[4:])
        seen_near |= bool((far[:4] < 0.25).any())
        seen_far |= bool((far[:4] > 0.25).any())
        obs = [e.step(action)[0] for e in envs]
    assert seen_near and seen_far  # both sides of the 5 m clip were exercised


@pytest.mark.parametrize("cls", [RoverIndoorEnv, RoverInspectionEnv])
def test_proximity_encoding_is_one_minus_the_range_inputs(cls):
    """Same map, same drive: each proximity input is exactly 1 - the range input; nothing else moves.

    Both envs go through SensorLayout.encode_lidar, and the reactive decoder gets the same metres back.
    """
    from sim.heuristics.memory import ObservationDecoder

    layouts = [make_layout(cls.scenario, 4, "vector", lidar_range_m=10.0, lidar_encoding=e)
               for e in ("range", "proximity")]
    envs = [cls(layout=lay, max_time_s=30.0) for lay in layouts]
    decoders = [ObservationDecoder(lay) for lay in layouts]
    obs = [e.reset(seed=3)[0] for e in envs]
    near = False
    for step in range(80):
        ranged, prox = obs
        np.testing.assert_array_equal(prox[:4], 1.0 - ranged[:4])
        np.testing.assert_array_equal(prox[4:], ranged[4:])
        np.testing.assert_allclose(decoders[1].ranges(prox), decoders[0].ranges(ranged), rtol=0, atol=1e-12)
        near |= bool((prox[:4] > 0.0).any())
        obs = [e.step(np.array([1.0, 0.4 if step < 40 else -0.4]))[0] for e in envs]
    assert near  # something came within the 10 m range, so the encoding was exercised off its free value


@pytest.mark.parametrize("scenario", ["rescue", "indoor"])
def test_pooled_beacons_read_the_per_target_pairs_maximum(scenario):
    """`pooled_beacons`: one pair, lit on a side when any unvisited target is lit there; every other input unchanged."""
    survivors = [Rect(8.0, 4.0, 9.0, 6.0), Rect(12.0, 7.5, 13.0, 8.5), Rect(20.0, 4.0, 21.0, 6.0),
                 Rect(35.0, 8.0, 36.0, 9.0)]
    if scenario == "indoor":
        survivors.append(Rect(38.0, 1.0, 39.0, 2.0))
    world = _field_world(scenario, survivors)
    cls = RoverRescueEnv if scenario == "rescue" else RoverIndoorEnv
    pooled = make_layout(scenario, lidar_sectors=8, pooled_beacons=True)
    per_target = make_layout(scenario, lidar_sectors=8)
    assert pooled.num_targets == 1 and pooled.names[10:12] == ("beacon_left", "beacon_right")
    envs = [cls(layout=lay, world_factory=lambda s: world) for lay in (pooled, per_target)]
    obs = [env.reset(seed=0)[0] for env in envs]
    seen = set()
    n = 2 * len(survivors)
    for action in [FORWARD] * 190 + [TURN_LEFT] * 20:
        p, q = obs
        assert p.shape == (pooled.width,) and q.shape == (per_target.width,)
        pairs = q[10:10 + n].reshape(-1, 2)
        assert (p[10], p[11]) == (pairs[:, 0].max(), pairs[:, 1].max())
        assert np.array_equal(np.delete(p, [10, 11]), np.delete(q, range(10, 10 + n)))
        seen.add((p[10], p[11]))
        obs = [env.step(action)[0] for env in envs]
    assert {(1.0, 1.0), (1.0, 0.0), (0.0, 0.0)} <= seen  # dead ahead, off to the left, none in range
