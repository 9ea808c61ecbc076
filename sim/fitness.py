"""The research's shaped reward: every constant lives here, every term is reported separately.

Term names (the keys of ``info["reward_terms"]`` and ``info["fitness_terms"]``):
``goal``, ``return``, ``exploration``, ``time``, ``distance``, ``collision``, ``hazard``,
``stagnation``.

Exploration cap: +10 per new 5 m x 5 m cell, at most 30 cells (+300). The 40 m x 30 m floor has
48 cells; the cap keeps wandering worth less than one target room (+1000), so exploring is a
hint towards the rooms, never a substitute for reaching them.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

TERMS = ("goal", "return", "exploration", "time", "distance", "collision", "hazard", "stagnation")


@dataclass(frozen=True)
class FitnessConstants:
    """Reward per event or per unit; signs included."""

    goal: float = 1000.0  # per target room, first visit
    return_bonus: float = 2000.0  # back at the start after every target
    exploration_per_cell: float = 10.0  # per new 5 m x 5 m cell
    exploration_cap_cells: int = 30
    cell_size_m: float = 5.0
    time_per_s: float = -1.0
    distance_per_m: float = -0.5
    collision: float = -500.0  # per collision; a severe one also ends the episode
    hazard_entry: float = -300.0  # per entry into a fire zone
    stagnation: float = -100.0  # once, when the episode is ended for being stuck
    stagnation_window_s: float = 5.0
    stagnation_min_displacement_m: float = 0.5


FITNESS = FitnessConstants()

# Scenario B (rescue): the same shaped reward, per survivor instead of per room. The return bonus
# is paid once the rover is back at the base with at least 3 survivors found (the success bar);
# exploration matters more on a 100 m x 100 m search area (400 cells), so its cap is higher,
# still below one survivor's worth (60 cells, +600).
RESCUE_FITNESS = FitnessConstants(goal=1000.0, return_bonus=1000.0, exploration_cap_cells=60)
RESCUE_SURVIVORS_FOR_SUCCESS = 3

# Scenario C (inspection): +500 per checkpoint (the number), +1000 for the return after
# all five; the hazard term stays 0 (the plant has no fire), collisions with the forklift, the
# patrol robot or a gate count like any other.
INSPECTION_FITNESS = FitnessConstants(goal=500.0, return_bonus=1000.0, exploration_cap_cells=30)
# Which constants each scenario uses, and its time limit, are registry facts (sim.scenarios).


class FitnessAccumulator:
    """Sums the per-step terms; the env reports both the step's terms and the running totals."""

    def __init__(self, constants: FitnessConstants = FITNESS) -> None:
        self.constants = constants
        self.totals = dict.fromkeys(TERMS, 0.0)
        self.cells_rewarded = 0

    def step(self, *, new_targets: int = 0, returned: bool = False, new_cells: int = 0,
             dt: float = 0.0, travelled_m: float = 0.0, collisions: int = 0,
             hazard_entries: int = 0, stuck: bool = False) -> dict[str, float]:
        """Terms for one control step, added to the totals and returned."""
        c = self.constants
        rewarded = min(new_cells, max(0, c.exploration_cap_cells - self.cells_rewarded))
        self.cells_rewarded += rewarded
        terms = {
            "goal": c.goal * new_targets,
            "return": c.return_bonus if returned else 0.0,
            "exploration": c.exploration_per_cell * rewarded,
            "time": c.time_per_s * dt,
            "distance": c.distance_per_m * travelled_m,
            "collision": c.collision * collisions,
            "hazard": c.hazard_entry * hazard_entries,
            "stagnation": c.stagnation if stuck else 0.0,
        }
        for key, value in terms.items():
            self.totals[key] += value
        return terms

    def charge_time(self, seconds: float) -> float:
        """Add the time term for ``seconds`` not driven (``charge_early_end``); returns the charge.

        Why: an episode that ends early by getting stuck or crashing stops the clock, so without
        this charge stopping dead after 5 s (-105) scores better than any search that has not yet
        found a target (about -1 per second driven). Charging the unused time makes failing early
        cost what failing late costs, and leaves exploring as the way up.
        """
        charge = self.constants.time_per_s * max(0.0, float(seconds))
        self.totals["time"] += charge
        return charge

    def add_shaping(self, term: str, value: float) -> float:
        """Add a training-only shaping ``value`` to ``term`` (``goal_progress``); returns it."""
        self.totals[term] += value
        return value

    @property
    def total(self) -> float:
        return float(sum(self.totals.values()))


class StagnationDetector:
    """Stuck = displacement under 0.5 m across the last 5 s with no goal reached in that window."""

    def __init__(self, control_dt: float, constants: FitnessConstants = FITNESS) -> None:
        self.window = max(1, int(round(constants.stagnation_window_s / control_dt)))
        self.min_displacement = constants.stagnation_min_displacement_m
        self.history: deque[tuple[float, float]] = deque(maxlen=self.window + 1)
        self.steps_since_goal = 0

    def reset(self, x: float, y: float) -> None:
        self.history.clear()
        self.history.append((x, y))
        self.steps_since_goal = 0

    def update(self, x: float, y: float, goal_reached: bool) -> bool:
        """Record one control step; True when the rover is stuck."""
        self.history.append((x, y))
        self.steps_since_goal = 0 if goal_reached else self.steps_since_goal + 1
        if len(self.history) <= self.window or self.steps_since_goal < self.window:
            return False
        x0, y0 = self.history[0]
        return (x - x0) ** 2 + (y - y0) ** 2 < self.min_displacement ** 2
