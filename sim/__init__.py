"""Rover simulator: pymunk worlds, sensors, shaped fitness and Gymnasium environments.

Importing ``sim`` registers the environment ids (``RoverIndoor-v0``, ``RoverRescue-v0``,
``RoverInspection-v0``) with Gymnasium: at once if gymnasium is imported, else the moment it is
(``sim.registration``), so that ``import sim.layout`` does not pay for importing gymnasium.
Every scenario fact lives in ``sim.scenarios``.
"""

from sim import registration
from sim.layout import InputSpec, SensorLayout, make_layout
from sim.scenarios import ENV_IDS, SCENARIO_ENV_IDS, SCENARIOS, Scenario, get_scenario

registration.install()

__all__ = ["ENV_IDS", "SCENARIOS", "SCENARIO_ENV_IDS", "InputSpec", "Scenario", "SensorLayout", "get_scenario",
           "make_layout"]
