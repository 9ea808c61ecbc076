"""The per-step bookkeeping every rover env shares: exploration cells, the fitness step, the end
of an episode and the common `info` keys.

Why a mixin: the indoor floor and the outdoor fields differ in what counts as a target, a return
and a hazard, but must account for exploration, stagnation, the reward terms and termination in
exactly one way, so that a fitness means the same thing in every scenario.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pymunk

from sim.fitness import FitnessConstants
from sim.sensors import OnboardSensorSuite, next_goal


class EpisodeStateMixin:
    """Expects the env to hold world, cells, explored, reachable, stagnation, fitness, control_dt,
    max_time_s, success, collisions, visited, physics, steps and gymnasium's np_random, and the
    training options set by ``_set_training_options``."""

    _onboard: bool = False  # the layout has on-board inputs (set by ``_start_onboard`` at reset)

    @property
    def space(self) -> pymunk.Space:
        """The pymunk space of the current episode (after ``reset``)."""
        if self.physics is None:
            raise RuntimeError("call reset() first")
        return self.physics.space

    @property
    def sim_time(self) -> float:
        return self.steps * self.control_dt

    def _set_training_options(self, charge_early_end: bool, collision_penalty: float | None,
                              goal_progress: float = 0.0, exploration_cap: int | None = None) -> None:
        """The env keywords of `toolkit evolve --charge-early-end` / `--collision-penalty` /
        `--goal-progress` / `--exploration-cap` (both envs).

        ``charge_early_end``: an early end (stuck, severe crash) is charged the unused time.
        ``collision_penalty``: per-collision cost instead of the scenario's (None = the research's).
        ``goal_progress``: reward per metre of progress towards the next goal (0 = off).
        ``exploration_cap``: new cells paid by the exploration term instead of the scenario's cap
        (None = the research's).
        """
        if collision_penalty is not None and not (math.isfinite(collision_penalty) and collision_penalty >= 0):
            raise ValueError(f"collision_penalty must be a finite number >= 0, got {collision_penalty!r}")
        if not (math.isfinite(goal_progress) and goal_progress >= 0):
            raise ValueError(f"goal_progress must be a finite number >= 0, got {goal_progress!r}")
        self.charge_early_end = bool(charge_early_end)
        self.collision_penalty = None if collision_penalty is None else float(collision_penalty)
        self.goal_progress = float(goal_progress)
        if exploration_cap is not None and (isinstance(exploration_cap, bool) or not isinstance(exploration_cap, int)
                                            or exploration_cap < 0):
            raise ValueError(f"exploration_cap must be a whole number of cells >= 0, got {exploration_cap!r}")
        self.exploration_cap = None if exploration_cap is None else int(exploration_cap)

    def targets_for_return(self) -> int:
        """How many targets must be visited before coming home pays (indoors: all of them)."""
        return len(self.world.targets)

    def _start_onboard(self, seed: int | None, x: float, y: float) -> None:
        """At reset: the on-board inputs' episode state (the odometer from the start pose).

        The odometer's errors are drawn from the reset seed (the world's seed when reset without
        one), not from ``np_random``, so a layout with a home vector changes nothing else.
        """
        self._onboard = isinstance(self.sensors, OnboardSensorSuite)
        if self._onboard:
            self.sensors.start_episode(self.world.seed if seed is None else int(seed), x, y)

    def _onboard_inputs(self, theta: float) -> np.ndarray:
        """The layout's on-board inputs now (``sensors.onboard_inputs``): the home vector, the
        clock over the time limit, the targets still needed over their number (0 when none are)."""
        needed = self.targets_for_return()
        left = max(0, needed - int(np.count_nonzero(self.visited))) / needed if needed else 0.0
        return self.sensors.onboard_inputs(theta, self.sim_time / self.max_time_s, left)

    def _goal_distance(self, x: float, y: float, visited: np.ndarray) -> float:
        gx, gy = next_goal(x, y, self.world, visited)
        return math.hypot(gx - x, gy - y)

    def _start_goal_progress(self, x: float, y: float) -> None:
        """At reset: the potential of the first step (distance to the nearest target)."""
        if self.goal_progress:
            self._progress_visited = self.visited.copy()
            self._progress_d = self._goal_distance(x, y, self._progress_visited)

    def _add_goal_progress(self, x: float, y: float, new_targets: int, terms: dict[str, float]) -> None:
        """``goal_progress`` x the metres this step closed on the step's goal, into the goal term.

        Why: on the 200 m plant a checkpoint pays +500 only when reached, so a controller that
        heads for it and is stopped by the first tank scores no better than one that wanders;
        evolution got no signal towards goal-following. This is potential-based shaping (Ng,
        Harada and Russell, 1999) with the potential -distance to the goal the goal vector shows
        (the nearest unvisited target, then the start): within the leg to one goal the shaping
        sums to the distance closed, so circling earns nothing. The goal of a step is taken with
        the visited set from before the step, so reaching a target and turning to the next one
        is not charged the jump in distance; only then (``new_targets``) does the goal change.
        """
        d = self._goal_distance(x, y, self._progress_visited)
        terms["goal"] += self.fitness.add_shaping("goal", self.goal_progress * (self._progress_d - d))
        if new_targets:
            self._progress_visited = self.visited.copy()
            d = self._goal_distance(x, y, self._progress_visited)
        self._progress_d = d

    def _episode_constants(self, base: FitnessConstants) -> FitnessConstants:
        """The scenario's fitness constants, with ``collision_penalty`` and ``exploration_cap``
        (training options) applied.

        Why an override and not new constants: evolution on the 200 m plant has to cross a valley
        (a controller that heads for a checkpoint hits equipment long before it avoids it well, and
        each contact costs -500), so a run may train with a milder per-collision cost; evaluation
        always builds the env without it and reports the research's reward.

        The exploration cap likewise: on rescue the research's 60 cells (15 % of the map) are
        paid within minutes, after which every metre driven only costs (the distance term), so
        the fitness favours slowing down exactly where finding survivors needs more ground
        covered; a run may pay more cells.
        """
        constants = base if self.collision_penalty is None else replace(base, collision=-self.collision_penalty)
        if self.exploration_cap is not None:
            constants = replace(constants, exploration_cap_cells=self.exploration_cap)
        return constants

    def _world_seed(self, seed: int | None, options: dict[str, Any]) -> int:
        """The map of this episode: ``options["world_seed"]``, else the reset seed, else a draw."""
        if "world_seed" in options:
            return int(options["world_seed"])
        if seed is not None:
            return int(seed)
        return int(self.np_random.integers(0, 2**31 - 1))

    def _visit_cell(self, x: float, y: float) -> int:
        """1 if (x, y) is in a 5 m cell not visited before this episode (the exploration bonus)."""
        cell = self.world.cell_of(x, y)
        if self.cells[cell]:
            return 0
        self.cells[cell] = True
        self.explored += int(self.world.reachable_cells[cell])
        return 1

    def _finish_step(self, *, x: float, y: float, new_targets: int, returned: bool, new_cells: int,
                     travelled: float, impacts: list[float], entries: int, severe: bool
                     ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Stagnation, the step's reward terms, termination/truncation, observation and info."""
        stuck = self.stagnation.update(x, y, new_targets > 0 or returned) and not returned
        terms = self.fitness.step(new_targets=new_targets, returned=returned, new_cells=new_cells,
                                  dt=self.control_dt, travelled_m=travelled, collisions=len(impacts),
                                  hazard_entries=entries, stuck=stuck)
        terminated = returned or severe or stuck
        if terminated and not returned and self.charge_early_end:
            terms["time"] += self.fitness.charge_time(self.max_time_s - self.sim_time)
        if self.goal_progress:
            self._add_goal_progress(x, y, new_targets, terms)
        truncated = not terminated and self.sim_time >= self.max_time_s - 1e-9
        if self._onboard:
            self.sensors.advance(x, y, self.sim_time)
        obs = self._observe()
        info = self._info(terms)
        info["severe_collision"] = severe
        info["stuck"] = stuck
        return obs, float(sum(terms.values())), terminated, truncated, info

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        return {
            "reward_terms": dict(terms),
            "fitness_terms": dict(self.fitness.totals),
            "fitness": self.fitness.total,
            "success": self.success,
            "collisions": self.collisions,
            "targets_visited": int(np.count_nonzero(self.visited)),  # == visited.sum() (bools), 4x faster
            "num_targets": len(self.world.targets),
            "area_explored": self.explored / self.reachable if self.reachable else 0.0,
            "sim_time": self.sim_time,
            "pose": self.physics.rover.pose,
            "world_seed": self.world.seed,
        }
