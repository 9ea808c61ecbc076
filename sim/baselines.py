"""The reference controller of each scenario, by name, so callers need not know the classes.

``make_baseline(env)`` returns the research's heuristic for the env's scenario: greedy nearest
room (indoor), outward spiral sweep (rescue), greedy nearest checkpoint (inspection). All three
use privileged map knowledge and follow the ``policy(obs) -> action`` + ``reset()`` protocol.
"""

from __future__ import annotations

import gymnasium as gym

from sim.heuristic import GreedyRoomHeuristic
from sim.heuristic_inspection import GreedyCheckpointHeuristic
from sim.heuristic_rescue import SpiralSweepHeuristic

BASELINES = {"indoor": GreedyRoomHeuristic, "rescue": SpiralSweepHeuristic,
             "inspection": GreedyCheckpointHeuristic}


def make_baseline(env: gym.Env) -> GreedyRoomHeuristic:
    """The heuristic for ``env``'s scenario (``scenario`` class attribute; indoor when absent)."""
    scenario = getattr(env.unwrapped, "scenario", "indoor")
    return BASELINES[scenario](env)
