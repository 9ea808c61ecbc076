"""Rover simulator: pymunk worlds, sensors, shaped fitness and Gymnasium environments.

Importing ``sim`` registers the environment ids (``RoverIndoor-v0``).
"""

import gymnasium as gym

from sim.layout import InputSpec, SensorLayout, make_layout

ENV_IDS = ("RoverIndoor-v0",)

if "RoverIndoor-v0" not in gym.registry:
    gym.register(id="RoverIndoor-v0", entry_point="sim.envs.indoor:RoverIndoorEnv")

__all__ = ["ENV_IDS", "InputSpec", "SensorLayout", "make_layout"]
