"""The sensor-only baselines (``sim.heuristics``): they read nothing but the observation,
are deterministic per seed, decode every layout, and reach targets on real maps; and every
baseline, heuristic or planner, still drives the episodes it was recorded driving."""

from __future__ import annotations

import hashlib
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the env ids)
import sim.heuristics
from sim.baselines import BASELINE_KINDS, make_baseline
from sim.envs import RoverIndoorEnv, RoverInspectionEnv, RoverRescueEnv
from sim.episode import run_episode
from sim.heuristics.angles import DIRECTIONS, wrap
from sim.heuristics.indoor import ReactiveRoomSearch
from sim.heuristics.inspection import ReactiveCheckpointSearch
from sim.heuristics.memory import FreeSpaceMap, ObservationDecoder, TargetTracker
from sim.heuristics.rescue import ReactiveSpiralSearch
from sim.layout import make_layout
from sim.planners.indoor import GreedyRoomHeuristic
from sim.planners.inspection import GreedyCheckpointHeuristic
from sim.planners.rescue import SpiralSweepHeuristic
from sim.scenarios import SCENARIOS
from sim.sensors import beacons
from sim.worlds.world import Rect

# every module of the sensor-only package (the guard below refuses env-state reads made from any)
HEURISTIC_FILES = frozenset(str(p) for p in Path(sim.heuristics.__file__).parent.glob("*.py"))


class PrivilegedAccess(AssertionError):
    """A controller touched something of the env beyond its configuration."""


class ConfigOnlyEnv:
    """What a controller may be configured with, and nothing else: any other attribute raises."""

    def __init__(self, env: gym.Env) -> None:
        base = env.unwrapped
        self.__dict__["_config"] = {"layout": base.layout, "control_dt": base.control_dt, "limits": base.limits,
                                    "max_time_s": base.max_time_s, "scenario": base.scenario}

    @property
    def unwrapped(self) -> ConfigOnlyEnv:
        return self

    def __getattr__(self, name: str) -> object:
        config = self.__dict__["_config"]
        if name in config:
            return config[name]
        raise PrivilegedAccess(f"a sensor-only controller read env.{name}")


class GuardedFromControllers:
    """Wraps an env attribute (world, physics, sensors): the env uses it as before, but an access
    made from a module of ``sim/heuristics/`` raises."""

    def __init__(self, obj: object) -> None:
        object.__setattr__(self, "_obj", obj)

    def __getattr__(self, name: str) -> object:
        frame = sys._getframe(1)
        while frame is not None:
            if frame.f_code.co_filename in HEURISTIC_FILES:
                raise PrivilegedAccess(f"a sensor-only controller read .{name} of the env's state")
            frame = frame.f_back
        return getattr(object.__getattribute__(self, "_obj"), name)


CASES = [
    ("indoor", {}, 600),
    ("indoor", {"goal_mode": "vector"}, 400),
    ("indoor", {"lidar_sectors": None}, 300),  # all 720 rays: pooled by the controller
    ("rescue", {}, 600),
    ("inspection", {"goal_mode": "vector"}, 600),
    ("inspection", {}, 300),
]
ENVS = {"indoor": RoverIndoorEnv, "rescue": RoverRescueEnv, "inspection": RoverInspectionEnv}
CLASSES = {"indoor": ReactiveRoomSearch, "rescue": ReactiveSpiralSearch, "inspection": ReactiveCheckpointSearch}


@pytest.mark.parametrize(("scenario", "layout_kw", "steps"), CASES)
def test_controllers_see_only_the_observation(scenario: str, layout_kw: dict, steps: int) -> None:
    env = ENVS[scenario](layout=make_layout(scenario, **layout_kw))
    cls = CLASSES[scenario]
    assert sys.modules[cls.__module__].__file__ in HEURISTIC_FILES  # the guard below covers its module
    blind = cls(ConfigOnlyEnv(env))  # cannot reach the world, the pose or the visit flags at all
    normal = cls(env)
    # it keeps no reference to the env (or anything of its state) after construction
    obs, _ = env.reset(seed=3)
    state = [o for o in (env, env.unwrapped, env.unwrapped.world, env.unwrapped.physics, env.unwrapped.sensors)
             if o is not None]
    assert not any(any(v is o for o in state) for v in vars(normal).values())
    # the env's own state objects now refuse any access made from the controllers' module
    for name in ("world", "physics", "sensors"):
        setattr(env.unwrapped, name, GuardedFromControllers(getattr(env.unwrapped, name)))
    blind.reset()
    normal.reset()
    for _ in range(steps):
        a = blind(obs)
        b = normal(obs)
        assert a.tobytes() == b.tobytes()  # the same observations give the same actions
        assert a.shape == (2,) and np.all(np.isfinite(a)) and 0.0 <= a[0] <= 1.0 and -1.0 <= a[1] <= 1.0
        obs, _r, terminated, truncated, _info = env.step(a)
        if terminated or truncated:
            break


def test_deterministic_per_seed() -> None:
    env = RoverIndoorEnv(layout=make_layout("indoor"), max_time_s=120.0)
    first = run_episode(env, make_baseline(env), seed=6)
    again = run_episode(env, make_baseline(env), seed=6)
    reused = make_baseline(env)
    run_episode(env, reused, seed=2)
    after_other = run_episode(env, reused, seed=6)  # reset() forgets the previous episode
    for other in (again, after_other):
        assert first.actions.tobytes() == other.actions.tobytes()
        assert first.trajectory.tobytes() == other.trajectory.tobytes()
        assert first.fitness == other.fitness


def test_make_baseline_kinds() -> None:
    indoor, rescue, inspection = RoverIndoorEnv(), gym.make("RoverRescue-v0"), RoverInspectionEnv()
    # the default (and "heuristic") is the sensor-only controller, the research's comparison row
    assert type(make_baseline(indoor)) is ReactiveRoomSearch
    assert type(make_baseline(rescue, "heuristic")) is ReactiveSpiralSearch
    assert type(make_baseline(inspection)) is ReactiveCheckpointSearch
    # "planner": the privileged map-reading reference
    assert type(make_baseline(indoor, "planner")) is GreedyRoomHeuristic
    assert type(make_baseline(rescue, kind="planner")) is SpiralSweepHeuristic
    assert type(make_baseline(inspection, "planner")) is GreedyCheckpointHeuristic
    assert set(BASELINE_KINDS) == {"heuristic", "planner"}
    with pytest.raises(ValueError, match="unknown baseline kind"):
        make_baseline(indoor, "oracle")


def test_decoder_reads_every_layout_by_name() -> None:
    env = RoverRescueEnv(layout=make_layout("rescue", lidar_sectors=None, goal_mode="vector"))
    obs, _ = env.reset(seed=1)
    d = ObservationDecoder(env.layout)
    theta = env.unwrapped.physics.rover.pose[2]
    assert d.heading(obs) == pytest.approx(wrap(theta), abs=1e-12)
    ranges = d.ranges(obs)
    assert ranges.shape == (d.sectors,) and d.sectors == 72
    raw = env.unwrapped.sensors.last_ranges
    assert ranges.min() == pytest.approx(raw.min()) and ranges.max() <= env.layout.lidar_range_m + 1e-9
    assert d.goal is not None and d.beacons is None and d.i_pitch is not None
    assert d.slope_speed_scale(obs) == pytest.approx(1.0, abs=0.7)
    indoor = ObservationDecoder(make_layout("indoor", lidar_sectors=8))
    assert indoor.sectors == 8 and indoor.beacons.shape == (5, 2) and indoor.i_pitch is None


def test_a_beacon_flip_gives_the_bearing() -> None:
    """Turning on the spot towards a lit beacon, the heading where left/right flips is its bearing."""
    target = [Rect(3.0, 2.0, 3.5, 2.5)]  # nearest point (3, 2) from the origin: bearing 33.7 deg
    tracker = TargetTracker(1)
    visited = np.zeros(1, dtype=bool)
    prev = 0.0
    for k in range(60):
        heading = math.radians(3.0 * k)
        tracker.update(beacons(0.0, 0.0, heading, target, visited).reshape(1, 2), 0.0, 0.0, heading, prev, None,
                       0.1 * k)
        prev = heading
        if tracker.known[0]:
            break
    assert tracker.known[0]
    assert abs(math.degrees(wrap(tracker.bearing[0] - math.atan2(2.0, 3.0)))) < 3.0
    # it goes dark while being driven towards: visited; while driven away: only out of range
    lit = beacons(0.0, 0.0, tracker.bearing[0], target, visited).reshape(1, 2)
    tracker.update(lit, 0.0, 0.0, tracker.bearing[0], tracker.bearing[0], tracker.bearing[0], 7.0)
    assert tracker.update(np.zeros((1, 2)), 1.0, 0.7, tracker.bearing[0], tracker.bearing[0],
                          tracker.bearing[0], 7.1) == [0]
    away = TargetTracker(1)
    away.update(lit, 0.0, 0.0, 0.0, 0.0, None, 0.0)
    away.update(np.zeros((1, 2)), -1.0, 0.0, math.pi, math.pi, math.pi, 0.1)
    assert not away.visited[0] and away.remembered[0]


def test_free_space_map_remembers_a_doorway_it_drove_past() -> None:
    """Sectors give the minimum range over 22.5 deg: what lies beyond a 1.4 m doorway is known only
    from the scans taken while passing it; the map keeps them for a few seconds."""
    m = FreeSpaceMap(16, 10.0)

    def scan(x: float) -> np.ndarray:
        # a wall along y = -1.6 with a 1.4 m gap at x in [2.0, 3.4]; the hallway is open ahead/behind
        rays = np.radians(np.arange(0.0, 360.0, 0.5))
        out = np.full(rays.size, 10.0)
        down = np.sin(rays) < -1e-9
        t = -1.6 / np.sin(rays[down])
        hit_x = x + t * np.cos(rays[down])
        wall = (hit_x < 2.0) | (hit_x > 3.4)
        out[np.nonzero(down)[0][wall]] = np.minimum(t[wall], 10.0)
        order = (np.arange(720) - 22) % 720
        return np.minimum.reduceat(out[order], np.round(np.arange(16) * 45).astype(int))

    down = int(np.argmin(np.abs(DIRECTIONS + 0.5 * math.pi)))
    m.carve(-1.0, 0.0, 0.0, scan(-1.0), 0.0)  # 3 m before the doorway: through it is unknown
    assert m.free_distances(2.7, 0.0, 0.0, 0.2, 0.4, 3.5)[0][down] < 1.7
    t = 0.0
    for x in np.arange(-0.95, 2.72, 0.05):  # driving up to the middle of it at 0.5 m/s
        t += 0.1
        m.carve(x, 0.0, 0.0, scan(x), t)
    narrow = m.free_distances(2.7, 0.0, t, 0.2, 0.4, 3.5)[0]
    assert narrow[down] >= 3.0  # the way through the middle of it is known to fit the body
    assert m.free_distances(2.7, 0.0, t + 3.5, 0.2, 0.4, 3.5)[0][down] < 1.0  # forgotten after 3 s


def test_indoor_floor_on_a_few_maps() -> None:
    env = RoverIndoorEnv(layout=make_layout("indoor"))
    results = [run_episode(env, make_baseline(env), seed) for seed in range(4, 10)]
    assert sum(r.success for r in results) >= 1
    assert sum(r.targets_visited for r in results) >= 18  # of 30 (measured: 24, 2 successes)
    assert all(not r.info["severe_collision"] for r in results)
    for r in results:
        if r.success:
            assert r.terms["goal"] == 5000.0 and r.terms["return"] == 2000.0


def test_rescue_finds_survivors_and_inspection_reaches_checkpoints() -> None:
    env = RoverRescueEnv()
    rescued = run_episode(env, make_baseline(env), seed=3)
    assert rescued.success and rescued.targets_visited >= 3  # measured: 3 survivors in 932 s
    env = RoverInspectionEnv(layout=make_layout("inspection", goal_mode="vector"), max_time_s=400.0)
    inspected = run_episode(env, make_baseline(env), seed=0)
    assert inspected.targets_visited >= 1  # measured: 2 checkpoints in 400 s


def test_pooled_beacon_layouts_are_refused_with_the_twin_to_use():
    pooled = make_layout("rescue", 16, "beacons", pooled_beacons=True)
    with pytest.raises(ValueError, match="pools its beacons.*per_target_twin"):
        ObservationDecoder(pooled)
    with pytest.raises(ValueError, match="pools its beacons"):
        make_baseline(RoverRescueEnv(layout=pooled), "heuristic")


# (scenario, goal mode, kind) -> (summed reward, final pose, first 16 hex digits of the sha256 of the
# action bytes) of one 120 s episode on seed 7, recorded before the baselines moved into
# sim/heuristics and sim/planners: a refactoring of either package must drive the same episodes
# bit for bit. A deliberate change of behaviour re-records them (and says so in its commit).
RECORDED = {
    ("indoor", "beacons", "heuristic"): (1870.9204683611752, (27.302709069188428, 15.460355865569223, -2.619287692644395), "e4575febe3e596a5"),
    ("indoor", "beacons", "planner"): (4962.265747754101, (34.24395873967547, 15.08304513843702, -9.478157511909806), "05cc0060087e383b"),
    ("indoor", "vector", "heuristic"): (3951.4084976738573, (36.3212228101382, 12.946222206725306, 4.610513601348208), "3fcbf11d31d943b4"),
    ("rescue", "beacons", "heuristic"): (1080.8208471245619, (42.42132732659024, 70.26898621875895, 4.7979061296651375), "1942c204751852e6"),
    ("rescue", "beacons", "planner"): (58.65211122292407, (85.50253599299343, 70.80297706190883, 8.603140511147497), "3fa5e76fb40761ba"),
    ("rescue", "vector", "heuristic"): (2090.404526505348, (84.67682600389536, 26.611524777039044, -2.5341062262804153), "e1b888475c9ec7b3"),
    ("inspection", "beacons", "heuristic"): (-31.056862061609078, (105.62639501575931, 3.90857802925848, 19.111346348659243), "dce158f7bb5c0a9a"),
    ("inspection", "beacons", "planner"): (589.9131376183487, (156.80397059388835, 57.52225724982887, 0.7444537159951614), "5bae622d25aa4660"),
    ("inspection", "vector", "heuristic"): (517.5310375609458, (141.58658267459842, 44.807278100011196, 0.8726646259971638), "296204d6565fdb24"),
}


@pytest.mark.parametrize(("scenario", "mode", "kind"), list(RECORDED))
def test_baselines_drive_their_recorded_episodes(scenario: str, mode: str, kind: str) -> None:
    env = SCENARIOS[scenario].env_class()(layout=make_layout(scenario, goal_mode=mode), max_time_s=120.0)
    controller = make_baseline(env, kind)
    obs, info = env.reset(seed=7)
    controller.reset()
    total, actions = 0.0, hashlib.sha256()
    while True:
        action = np.asarray(controller(obs), dtype=np.float64).reshape(2)
        actions.update(action.tobytes())
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            break
    pose = tuple(float(v) for v in info["pose"])
    assert (total, pose, actions.hexdigest()[:16]) == RECORDED[(scenario, mode, kind)]
