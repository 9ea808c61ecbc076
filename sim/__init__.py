"""Rover simulator: pymunk worlds, sensors, shaped fitness and Gymnasium environments.

Importing ``sim`` registers the environment ids (``RoverIndoor-v0``, ``RoverRescue-v0``,
``RoverInspection-v0``).
"""

import gymnasium as gym

from sim.layout import InputSpec, SensorLayout, make_layout

ENV_IDS = ("RoverIndoor-v0", "RoverRescue-v0", "RoverInspection-v0")
SCENARIO_ENV_IDS = {"indoor": "RoverIndoor-v0", "rescue": "RoverRescue-v0", "inspection": "RoverInspection-v0"}
_ENTRY_POINTS = {
    "RoverIndoor-v0": "sim.envs.indoor:RoverIndoorEnv",
    "RoverRescue-v0": "sim.envs.rescue:RoverRescueEnv",
    "RoverInspection-v0": "sim.envs.inspection:RoverInspectionEnv",
}

for _env_id, _entry in _ENTRY_POINTS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry)

__all__ = ["ENV_IDS", "SCENARIO_ENV_IDS", "InputSpec", "SensorLayout", "make_layout"]
