"""The baseline controllers of each scenario, by name, so callers need not know the classes.

Two kinds, both following the ``policy(obs) -> action`` + ``reset()`` protocol:

* ``"heuristic"`` (the default): the research's rule-based comparison row, built on the rover's
  own sensors only (``sim.reactive_baselines``): greedy to the nearest lit target room beacon
  with reactive LIDAR avoidance (indoor), an outward spiral sweep from the base by dead
  reckoning (rescue), greedy to the nearest checkpoint bearing (inspection). They see the
  observation vector the NEAT network sees and keep their own memory; nothing else.
* ``"planner"``: the privileged reference (``sim.heuristic``, ``sim.heuristic_rescue``,
  ``sim.heuristic_inspection``): reads the map, plans on a grid, knows the patrol schedule.
  An upper bound on this simulator, not a fair opponent for a sensor-driven network.

``make_baseline(env)`` keeps working and means ``make_baseline(env, "heuristic")``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from sim.heuristic import GreedyRoomHeuristic
from sim.heuristic_inspection import GreedyCheckpointHeuristic
from sim.heuristic_rescue import SpiralSweepHeuristic
from sim.reactive_baselines import REACTIVE_BASELINES

PLANNERS = {"indoor": GreedyRoomHeuristic, "rescue": SpiralSweepHeuristic,
            "inspection": GreedyCheckpointHeuristic}
HEURISTICS = dict(REACTIVE_BASELINES)
BASELINE_KINDS = {"heuristic": HEURISTICS, "planner": PLANNERS}
# the table of each kind, by scenario (kept under its old name: before the sensor-only
# heuristics existed it held the planners, which callers should now ask for as kind="planner")
BASELINES = PLANNERS


def make_baseline(env: gym.Env, kind: str = "heuristic") -> Any:
    """The ``kind`` baseline for ``env``'s scenario (``scenario`` class attribute; indoor when absent)."""
    try:
        table = BASELINE_KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown baseline kind {kind!r} (known: {', '.join(BASELINE_KINDS)})") from None
    scenario = getattr(env.unwrapped, "scenario", "indoor")
    return table[scenario](env)
