"""``RoverIndoor-v0``: the large indoor firefighting scenario as a Gymnasium environment.

``reset(seed=S)`` builds floor number S (same seed, same floor, same episode for the same
actions, bit for bit). Without a seed the floor number is drawn from the env's RNG.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np

from sim.envs.episode_state import EpisodeStateMixin
from sim.fitness import TERMS, FitnessAccumulator, StagnationDetector
from sim.layout import SensorLayout, coerce_layout
from sim.physics import WorldPhysics
from sim.render import render_world
from sim.rover import SEVERE_IMPACT_SPEED, DriveLimits
from sim.scenarios import SCENARIOS
from sim.sensors import SensorSuite, make_suite
from sim.worlds.indoor import generate_indoor
from sim.worlds.world import World


@lru_cache(maxsize=64)
def indoor_world(seed: int) -> World:
    """Generated floors are cached: evolution replays the same few seeds for every genome.

    Treat the returned world as read-only.
    """
    return generate_indoor(seed)


class RoverIndoorEnv(EpisodeStateMixin, gym.Env):
    """Visit every target room, then return to the exit, within ``max_time_s`` simulated seconds."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    scenario = "indoor"
    fitness_constants = SCENARIOS["indoor"].fitness

    def __init__(self, layout: SensorLayout | dict | None = None, control_dt: float = 0.1,
                 max_time_s: float = SCENARIOS["indoor"].max_time_s, render_mode: str | None = None,
                 allow_reverse: bool = False,
                 world_factory: Callable[[int], World] | None = None,
                 charge_early_end: bool = False, collision_penalty: float | None = None,
                 goal_progress: float = 0.0, exploration_cap: int | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}")
        self.layout = coerce_layout(layout, "indoor")
        self.control_dt = float(control_dt)
        self.max_time_s = float(max_time_s)
        self.render_mode = render_mode
        self._set_training_options(charge_early_end, collision_penalty, goal_progress, exploration_cap)
        self.limits = DriveLimits(allow_reverse=allow_reverse)
        # seed -> world; tests and later scenarios substitute their own floors here
        self.world_factory = world_factory or indoor_world
        self._tilt = self.layout.tilt  # derived from the input names: computed once
        low = np.array([spec.low for spec in self.layout.inputs], dtype=np.float64)
        high = np.array([spec.high for spec in self.layout.inputs], dtype=np.float64)
        self.observation_space = gym.spaces.Box(low, high, (self.layout.width,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.world: World | None = None
        self.physics: WorldPhysics | None = None
        self.sensors: SensorSuite | None = None
        self.trail: list[tuple[float, float]] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.world = self.world_factory(self._world_seed(seed, options or {}))
        if not self.layout.pooled_beacons and len(self.world.targets) != self.layout.num_targets:
            raise ValueError(f"world has {len(self.world.targets)} targets, layout "
                             f"{self.layout.name!r} expects {self.layout.num_targets}")
        self.physics = WorldPhysics(self.world, self.limits)
        if self.sensors is None or self.sensors.world is not self.world:
            self.sensors = make_suite(self.layout, self.world)
        n = len(self.world.targets)
        self.visited = np.zeros(n, dtype=bool)
        self.cells = np.zeros(self.world.grid_shape, dtype=bool)
        x, y, _ = self.physics.rover.pose
        self.cells[self.world.cell_of(x, y)] = True
        self.explored = int(self.world.reachable_cells[self.world.cell_of(x, y)])
        self.reachable = int(self.world.reachable_cells.sum())
        self.in_hazard = [zone.contains(x, y) for zone in self.world.hazards]
        self.fitness = FitnessAccumulator(self._episode_constants(self.fitness_constants))
        self._start_goal_progress(x, y)
        self.stagnation = StagnationDetector(self.control_dt, self.fitness_constants)
        self.stagnation.reset(x, y)
        self.steps = 0
        self.collisions = 0
        self.success = False
        self.trail = [(x, y)]
        self._start_onboard(seed, x, y)
        obs = self._observe()
        return obs, self._info(dict.fromkeys(TERMS, 0.0))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.physics is None:
            raise RuntimeError("call reset() first")
        return self._after_physics(self.physics.step(self._drive_action(action), self.control_dt))

    def _drive_action(self, action: np.ndarray) -> np.ndarray:
        """The action as the physics takes it (indoors: as given). A hook of the batched engine
        (``sim.batch``), which steps the physics of many envs itself and then calls
        ``_after_physics``: ``step`` is exactly these two halves."""
        return action

    def _after_physics(self, travelled: float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Everything of a step after the physics advanced (``travelled`` metres)."""
        world = self.world
        self.steps += 1
        x, y, _ = self.physics.rover.pose
        self.trail.append((x, y))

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
        # the return bonus is paid once, even if a caller keeps stepping after success
        returned = not self.success and all(flags) and world.start_zone.contains(x, y)
        self.success = self.success or returned

        new_cells = self._visit_cell(x, y)

        entries = 0
        for k, zone in enumerate(world.hazards):
            inside = zone.contains(x, y)
            if inside and not self.in_hazard[k]:
                entries += 1
            self.in_hazard[k] = inside

        return self._finish_step(x=x, y=y, new_targets=new_targets, returned=returned, new_cells=new_cells,
                                 travelled=travelled, impacts=impacts, entries=entries, severe=severe)

    def _observe(self) -> np.ndarray:
        # every sensor is in its declared range by construction (ranges <= range_m, sin/cos,
        # binary beacons, a norm-capped goal vector, a clamped heat level)
        obs = self.sensors.observe(self.physics, self.visited)
        if self._tilt:  # the floor is flat: a tilt layout (for transfer) reads zeros
            obs = np.concatenate((obs[:-1], np.zeros(2), obs[-1:]))
        if self._onboard:  # (after hazard: the rover's own dead reckoning, clock and progress)
            obs = np.concatenate((obs, self._onboard_inputs(self.physics.rover.pose[2])))
        return obs

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.physics is None:
            return None
        return render_world(self.world, pose=self.physics.rover.pose, visited=self.visited,
                            obstacles=self.physics.obstacle_boxes(), trail=self.trail)
