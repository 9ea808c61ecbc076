"""Shared machinery of the outdoor and industrial scenarios (``RoverRescue-v0``, ``RoverInspection-v0``).

Same rover, drive, LIDAR, compass, goal inputs and hazard detector as indoors, so a controller
with a matching layout runs unchanged in every scenario. What the field scenarios add:

* traction: the speed set-point is scaled by the ground (surface x slope, ``sim.worlds.features``)
  before the physics sees it, so slopes and gravel slow the rover without any new actuator;
* tilt inputs (layout option, on by default here): pitch and roll of the ground under the rover;
* moving hazards (plumes) evaluated in closed form at the episode's time;
* ``num_targets`` in a beacon layout may exceed the world's targets: the extra beacon pairs read 0,
  which lets a 5-beacon controller run on the 4-survivor map.

``reset(seed=S)`` builds map S (``options={"world_seed": S}`` overrides); maps are cached per
process. Same seed and same actions give bit-identical observations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from sim.envs.episode_state import EpisodeStateMixin
from sim.fitness import TERMS, FitnessAccumulator, FitnessConstants, StagnationDetector
from sim.layout import SensorLayout, coerce_layout
from sim.lidar import sector_index
from sim.physics import WorldPhysics
from sim.render import render_world
from sim.rover import SEVERE_IMPACT_SPEED, DriveLimits
from sim.sensors import (
    HEAT_FALLOFF_M,
    SensorSuite,
    beacons,
    compass,
    goal_vector,
    hazard_level,
    make_suite,
    next_goal,
    pool_beacons,
)
from sim.worlds.features import slope_traction, tilt_inputs
from sim.worlds.world import World


def ground_traction(world: World, x: float, y: float, theta: float) -> float:
    """Speed scale at a pose: the surface under the rover (last matching patch) times the slope's."""
    factor = world.base_traction
    for surface in world.surfaces:
        if surface.rect.contains(x, y):
            factor = surface.traction
    if world.terrain is not None:
        factor *= slope_traction(*world.terrain.slopes(x, y, theta))
    return factor


def plume_level(world: World, x: float, y: float, t: float, falloff: float = HEAT_FALLOFF_M) -> float:
    """Gas level from the drifting plumes: 1 inside one, fading linearly to 0 at ``falloff``."""
    level = 0.0
    for plume in world.plumes:
        level = max(level, 1.0 - plume.distance(x, y, t) / falloff)
    return max(0.0, min(1.0, level))


class FieldEnv(EpisodeStateMixin, gym.Env):
    """Base class: visit targets, go home, on a world with traction, slopes and moving hazards."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    scenario: ClassVar[str] = ""
    default_max_time_s: ClassVar[float] = 900.0
    fitness_constants: ClassVar[FitnessConstants]
    render_scale: ClassVar[int] = 4
    # (x, y, theta, traction) computed ahead by the batched engine (``sim.batch``), or None
    _pretraction: tuple | None = None

    def __init__(self, layout: SensorLayout | dict | None = None, control_dt: float = 0.1,
                 max_time_s: float | None = None, render_mode: str | None = None,
                 allow_reverse: bool = False,
                 world_factory: Callable[[int], World] | None = None,
                 charge_early_end: bool = False, collision_penalty: float | None = None,
                 goal_progress: float = 0.0, exploration_cap: int | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        self.layout = coerce_layout(layout, self.scenario)
        self.control_dt = float(control_dt)
        self.max_time_s = float(self.default_max_time_s if max_time_s is None else max_time_s)
        self.render_mode = render_mode
        self._set_training_options(charge_early_end, collision_penalty, goal_progress, exploration_cap)
        self.limits = DriveLimits(allow_reverse=allow_reverse)
        self.world_factory = world_factory or self.default_world
        low = np.array([spec.low for spec in self.layout.inputs], dtype=np.float64)
        high = np.array([spec.high for spec in self.layout.inputs], dtype=np.float64)
        self.observation_space = gym.spaces.Box(low, high, (self.layout.width,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self._tilt = self.layout.tilt  # (derived from the names: computed once, not per step)
        if self.layout.lidar_sectors is not None:
            self._order, self._bounds = sector_index(self.layout.lidar_rays, self.layout.lidar_sectors)
        self.world: World | None = None
        self.physics: WorldPhysics | None = None
        self.sensors: SensorSuite | None = None
        self.trail: list[tuple[float, float]] = []
        self.traction = 1.0

    # -- scenario hooks -------------------------------------------------------------------
    @staticmethod
    def default_world(seed: int) -> World:  # pragma: no cover - every scenario overrides it
        raise NotImplementedError

    def targets_for_return(self) -> int:
        """How many targets must be visited before coming home pays (and ends the episode)."""
        return len(self.world.targets)

    def is_success(self) -> bool:
        return self.returned

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.world = self.world_factory(self._world_seed(seed, options or {}))
        n = len(self.world.targets)
        if self.layout.goal_mode == "beacons" and not self.layout.pooled_beacons and self.layout.num_targets < n:
            raise ValueError(f"world has {n} targets, layout {self.layout.name!r} has beacons for "
                             f"{self.layout.num_targets}")
        self.physics = WorldPhysics(self.world, self.limits)
        if self.sensors is None or self.sensors.world is not self.world:
            self.sensors = make_suite(self.layout, self.world)
        self.visited = np.zeros(n, dtype=bool)
        self.cells = np.zeros(self.world.grid_shape, dtype=bool)
        x, y, theta = self.physics.rover.pose
        self.cells[self.world.cell_of(x, y)] = True
        self.explored = int(self.world.reachable_cells[self.world.cell_of(x, y)])
        self.reachable = int(self.world.reachable_cells.sum())
        self.steps = 0
        self.in_hazard = [zone.contains(x, y) for zone in self.world.hazards]
        self.in_plume = [plume.distance(x, y, 0.0) < 0.0 for plume in self.world.plumes]
        self.fitness = FitnessAccumulator(self._episode_constants(self.fitness_constants))
        self._start_goal_progress(x, y)
        self.stagnation = StagnationDetector(self.control_dt, self.fitness_constants)
        self.stagnation.reset(x, y)
        self.collisions = 0
        self.returned = False
        self.success = False
        self.traction = ground_traction(self.world, x, y, theta)
        self.trail = [(x, y)]
        self._start_onboard(seed, x, y)
        return self._observe(), self._info(dict.fromkeys(TERMS, 0.0))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.physics is None:
            raise RuntimeError("call reset() first")
        return self._after_physics(self.physics.step(self._drive_action(action), self.control_dt))

    def _drive_action(self, action: np.ndarray) -> np.ndarray:
        """The action as the physics takes it: the forward set-point scaled by the traction at
        the pose where the step starts. A hook of the batched engine (``sim.batch``), which
        steps the physics of many envs itself and then calls ``_after_physics``: ``step`` is
        exactly these two halves."""
        a = np.asarray(action, dtype=np.float64).reshape(2)
        v = float(a[0])
        v = v if math.isfinite(v) else 0.0
        v = min(max(v, -1.0 if self.limits.allow_reverse else 0.0), 1.0) * self.traction
        return np.array([v, a[1]])

    def _after_physics(self, travelled: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Everything of a step after the physics advanced (``travelled`` metres)."""
        world = self.world
        self.steps += 1
        x, y, theta = self.physics.rover.pose
        self.trail.append((x, y))
        pre = self._pretraction
        if pre is not None and pre[0] == x and pre[1] == y and pre[2] == theta:
            self.traction = pre[3]  # computed natively for this very pose by the batched engine
        else:
            self.traction = ground_traction(world, x, y, theta)
        self._pretraction = None

        impacts = self.physics.rover.monitor.drain()
        severe = any(speed >= SEVERE_IMPACT_SPEED for speed in impacts)
        self.collisions += len(impacts)

        new_targets = 0
        visited = self.visited
        flags = visited.tolist()  # Python bools: cheaper to test than numpy scalars, same truth
        for i, zone in enumerate(world.targets):
            if not flags[i] and zone.contains(x, y):
                visited[i] = flags[i] = True
                new_targets += 1
        # (count_nonzero == sum over the bool flags, without numpy's slower reduction)
        returned = (not self.returned and int(np.count_nonzero(visited)) >= self.targets_for_return()
                    and world.start_zone.contains(x, y))
        self.returned = self.returned or returned
        self.success = self.is_success()

        new_cells = self._visit_cell(x, y)

        entries = 0
        for k, zone in enumerate(world.hazards):
            inside = zone.contains(x, y)
            entries += int(inside and not self.in_hazard[k])
            self.in_hazard[k] = inside
        t = self.sim_time
        for k, plume in enumerate(world.plumes):
            inside = plume.distance(x, y, t) < 0.0
            entries += int(inside and not self.in_plume[k])
            self.in_plume[k] = inside

        return self._finish_step(x=x, y=y, new_targets=new_targets, returned=returned, new_cells=new_cells,
                                 travelled=travelled, impacts=impacts, entries=entries, severe=severe)

    # -- sensing ---------------------------------------------------------------------------
    def hazard_reading(self, x: float, y: float) -> float:
        level = hazard_level(x, y, self.world.hazards) if self.world.hazards else 0.0
        if self.world.plumes:
            level = max(level, plume_level(self.world, x, y, self.sim_time))
        return level

    def _observe(self) -> np.ndarray:
        layout = self.layout
        world = self.world
        x, y, theta = self.physics.rover.pose
        raw = self.sensors.lidar_ranges(self.physics)
        self.sensors.last_ranges = raw  # the heuristics read it: no second scan
        pre = self.sensors.preobs
        if pre is not None:
            # the batched engine (``sim.batch``) assembles every rover's observation but the hazard
            # reading in one native call, from the very scan above and these visited flags
            self.sensors.preobs = None
            if pre[0] is raw and pre[1] == self.visited.tolist():
                obs = pre[2]
                obs[-1] = self.hazard_reading(x, y)
                return np.concatenate((obs, self._onboard_inputs(theta))) if self._onboard else obs
        if layout.lidar_sectors is not None:
            ranges = layout.encode_lidar(np.minimum.reduceat(raw[self._order], self._bounds))
        else:
            ranges = layout.encode_lidar(raw)
        parts = [ranges, np.array(compass(theta))]
        if layout.goal_mode == "beacons":
            lit = beacons(x, y, theta, world.targets, self.visited)
            if layout.pooled_beacons:
                lit = pool_beacons(lit)
            elif lit.size < 2 * layout.num_targets:  # beacon slots the world has no target for
                lit = np.concatenate((lit, np.zeros(2 * layout.num_targets - lit.size)))
            parts.append(lit)
        else:
            parts.append(np.array(goal_vector(x, y, theta, next_goal(x, y, world, self.visited))))
        if self._tilt:
            along, across = world.terrain.slopes(x, y, theta) if world.terrain is not None else (0.0, 0.0)
            parts.append(np.array(tilt_inputs(along, across)))
        parts.append(np.array([self.hazard_reading(x, y)]))
        if self._onboard:  # (after hazard: the rover's own dead reckoning, clock and progress)
            parts.append(self._onboard_inputs(theta))
        return np.concatenate(parts)

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        info = super()._info(terms)
        info["returned"] = self.returned
        info["traction"] = self.traction
        return info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.physics is None:
            return None
        return render_world(self.world, pose=self.physics.rover.pose, visited=self.visited,
                            obstacles=self.physics.obstacle_boxes(), trail=self.trail,
                            scale=self.render_scale, time=self.sim_time)
