"""Worlds: plain geometry descriptions, one generator module per scenario."""

from sim.worlds.indoor import generate_indoor
from sim.worlds.world import MovingObstacle, Rect, Room, World

__all__ = ["MovingObstacle", "Rect", "Room", "World", "generate_indoor"]
