"""Gymnasium environments of the toolkit's scenarios."""

from sim.envs.indoor import RoverIndoorEnv
from sim.envs.inspection import RoverInspectionEnv
from sim.envs.rescue import RoverRescueEnv

__all__ = ["RoverIndoorEnv", "RoverInspectionEnv", "RoverRescueEnv"]
