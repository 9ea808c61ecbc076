"""The baseline controllers of each scenario, by name, so callers need not know the classes.

Two kinds, both following the ``policy(obs) -> action`` + ``reset()`` protocol:

* ``"heuristic"`` (the default): the research's rule-based comparison row, built on the rover's
  own sensors only (``sim.heuristics``): greedy to the nearest lit target room beacon
  with reactive LIDAR avoidance (indoor), an outward spiral sweep from the base by dead
  reckoning (rescue), greedy to the nearest checkpoint bearing (inspection). They see the
  observation vector the NEAT network sees and keep their own memory; nothing else.
* ``"planner"``: the privileged reference (``sim.planners``: ``indoor``, ``rescue``,
  ``inspection``): reads the map, plans on a grid, knows the patrol schedule.
  An upper bound on this simulator, not a fair opponent for a sensor-driven network.

``make_baseline(env)`` keeps working and means ``make_baseline(env, "heuristic")``.
"""

from __future__ import annotations

from typing import Any

from sim.scenarios import get_scenario

BASELINE_KINDS = ("heuristic", "planner")


def baseline_class(scenario: str, kind: str = "heuristic") -> type:
    """The ``kind`` baseline class of ``scenario``, from the registry (``sim.scenarios``)."""
    if kind not in BASELINE_KINDS:
        raise ValueError(f"unknown baseline kind {kind!r} (known: {', '.join(BASELINE_KINDS)})")
    entry = get_scenario(scenario)
    return entry.heuristic_class() if kind == "heuristic" else entry.planner_class()


def make_baseline(env: Any, kind: str = "heuristic") -> Any:
    """The ``kind`` baseline for ``env``'s scenario (``scenario`` class attribute; indoor when absent)."""
    return baseline_class(getattr(env.unwrapped, "scenario", "indoor"), kind)(env)
