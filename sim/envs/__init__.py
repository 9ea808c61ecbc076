"""Gymnasium environments of the toolkit's scenarios."""

from sim.envs.indoor import RoverIndoorEnv

__all__ = ["RoverIndoorEnv"]
