"""The scenario registry: every fact about a scenario declared once, every consumer reads it here.

Before this module the same knowledge lived in about ten tables (env ids in ``sim/__init__``, the
toolkit's evaluators and a bench script; time limits in ``sim.fitness``, ``hil.sitl`` and
``toolkit.spec``; target counts and tilt in ``sim.layout``; baseline classes in ``sim.baselines``
and the heuristics' own module; env classes in ``sim.speed``), and adding a scenario meant
editing all of them in step. Now an entry here is the scenario: its env id and class, episode
limit, reward constants, sensor defaults and its two baselines.

This module itself imports nothing heavy (no gymnasium, no pymunk, no numpy): ``sim.layout`` and
the command line read it at start-up. Classes are named as ``"module:attribute"`` strings and
imported on use (``Scenario.env_class()``, ``.heuristic_class()``, ``.planner_class()``), as
Gymnasium's own ``entry_point`` strings are.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from sim.fitness import (
    FITNESS,
    INSPECTION_FITNESS,
    RESCUE_FITNESS,
    RESCUE_SURVIVORS_FOR_SUCCESS,
    FitnessConstants,
)

INDOOR_RANGE_M = 10.0  # the rooms are smaller than the LIDAR's 20 m reach: full scale at 10 m
OUTDOOR_RANGE_M = 20.0


def load_object(path: str) -> Any:
    """The attribute that a ``"module:attribute"`` string names (our own strings, never a file's)."""
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Scenario:
    """One scenario: the task, its env, its defaults and its comparison rows.

    ``heuristic`` is the sensor-only baseline (it reads the observation vector the network reads,
    plus its own odometry and memory); ``planner`` the privileged one (reads the map, plans on a
    grid): an upper bound on this simulator, not a fair opponent.
    """

    name: str
    env_id: str
    env_entry_point: str
    task: str
    max_time_s: float  # the task's limit: each env's default episode length and eval's default
    fitness: FitnessConstants
    targets: int  # beacon targets: target rooms, survivors, checkpoints
    lidar_range_m: float  # the LIDAR's full scale when a layout names none
    tilt: bool  # whether the default layout carries the tilt inputs (the indoor floor is flat)
    heuristic: str
    planner: str
    success_targets: int | None = None  # targets a success needs (None: every target of the map)
    success_needs_return: bool = True  # whether a success also needs the rover back at the start

    def targets_needed(self, num_targets: int) -> int:
        """Targets a success needs on a map with `num_targets` (the env's own rule, for reports)."""
        return num_targets if self.success_targets is None else min(self.success_targets, num_targets)

    def env_class(self) -> type:
        """The env class (imports gymnasium and pymunk: not for start-up paths)."""
        return load_object(self.env_entry_point)

    def heuristic_class(self) -> type:
        return load_object(self.heuristic)

    def planner_class(self) -> type:
        return load_object(self.planner)


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        name="indoor", env_id="RoverIndoor-v0", env_entry_point="sim.envs.indoor:RoverIndoorEnv",
        task="visit every target room, then return to the exit",
        max_time_s=300.0, fitness=FITNESS, targets=5, lidar_range_m=INDOOR_RANGE_M, tilt=False,
        heuristic="sim.heuristics.indoor:ReactiveRoomSearch", planner="sim.planners.indoor:GreedyRoomHeuristic"),
    Scenario(
        name="rescue", env_id="RoverRescue-v0", env_entry_point="sim.envs.rescue:RoverRescueEnv",
        task="reach at least 3 of 4 survivors (coming back to the base after pays a bonus)",
        # 300 s on the 100 m map leaves no time to reach the far survivors
        max_time_s=1200.0, fitness=RESCUE_FITNESS, targets=4, lidar_range_m=OUTDOOR_RANGE_M, tilt=True,
        heuristic="sim.heuristics.rescue:ReactiveSpiralSearch",
        success_targets=RESCUE_SURVIVORS_FOR_SUCCESS, success_needs_return=False,
        planner="sim.planners.rescue:SpiralSweepHeuristic"),
    Scenario(
        name="inspection", env_id="RoverInspection-v0", env_entry_point="sim.envs.inspection:RoverInspectionEnv",
        task="all five checkpoints in any order, then back to the start",
        max_time_s=1500.0, fitness=INSPECTION_FITNESS, targets=5, lidar_range_m=OUTDOOR_RANGE_M, tilt=True,
        heuristic="sim.heuristics.inspection:ReactiveCheckpointSearch",
        planner="sim.planners.inspection:GreedyCheckpointHeuristic"),
)}

SCENARIO_NAMES: tuple[str, ...] = tuple(SCENARIOS)
ENV_IDS: tuple[str, ...] = tuple(s.env_id for s in SCENARIOS.values())
SCENARIO_ENV_IDS: dict[str, str] = {s.name: s.env_id for s in SCENARIOS.values()}


class UnknownScenario(ValueError):
    """A scenario name that is not in the registry (the message lists the known ones)."""


def get_scenario(name: object) -> Scenario:
    """The registry entry for ``name``; an unknown name raises with the known ones listed."""
    try:
        return SCENARIOS[name]  # type: ignore[index]
    except (KeyError, TypeError):
        raise UnknownScenario(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})") from None


def scenario_of_env_id(env_id: str) -> Scenario:
    for s in SCENARIOS.values():
        if s.env_id == env_id:
            return s
    raise UnknownScenario(f"unknown env id {env_id!r} (known: {', '.join(ENV_IDS)})")


def max_time_s(scenario: str) -> float:
    """The task's time limit: the default episode length everywhere (evolve, eval, SITL)."""
    return get_scenario(scenario).max_time_s
