"""The non-LIDAR sensors and the assembly of one observation vector in layout order.

Nothing here reveals the rover's global position: the compass gives heading only, the goal
inputs are relative (left/right beacons or a rover-frame vector), the hazard detector reads a
local heat level.
"""

from __future__ import annotations

import math

import numpy as np

from sim.layout import SensorLayout
from sim.lidar import FastLidar, box_segments, sector_index
from sim.physics import WorldPhysics
from sim.worlds.world import Rect, World

BEACON_RADIUS_M = 5.0
GOAL_VECTOR_SCALE_M = 10.0  # the goal vector saturates (keeps its direction) beyond this distance
HEAT_FALLOFF_M = 3.0  # heat is felt this far outside a fire zone, fading linearly to zero


def compass(theta: float) -> tuple[float, float]:
    """(sin, cos) of the heading: continuous across +-pi, unlike the raw angle."""
    return (math.sin(theta), math.cos(theta))


def _closest_point(rect: Rect, x: float, y: float) -> tuple[float, float]:
    return (min(max(x, rect.x0), rect.x1), min(max(y, rect.y0), rect.y1))


def beacons(x: float, y: float, theta: float, targets: list[Rect], visited: np.ndarray,
            radius: float = BEACON_RADIUS_M) -> np.ndarray:
    """For each target: (left, right) in {0, 1}, lit when the unvisited target is within ``radius``.

    The bearing is to the nearest point of the target zone; straight ahead lights both.
    """
    out = np.zeros(2 * len(targets))
    c, s = math.cos(theta), math.sin(theta)
    for i, zone in enumerate(targets):
        if visited[i]:
            continue
        px, py = _closest_point(zone, x, y)
        dx, dy = px - x, py - y
        if dx * dx + dy * dy > radius * radius:
            continue
        lateral = -s * dx + c * dy  # positive: to the left of the heading
        if lateral >= 0.0:
            out[2 * i] = 1.0
        if lateral <= 0.0:
            out[2 * i + 1] = 1.0
    return out


def next_goal(x: float, y: float, world: World, visited: np.ndarray) -> tuple[float, float]:
    """Centre of the nearest unvisited target zone, or the start once all are visited."""
    best, best_d2 = None, math.inf
    for i, zone in enumerate(world.targets):
        if visited[i]:
            continue
        cx, cy = zone.centre
        d2 = (cx - x) ** 2 + (cy - y) ** 2
        if d2 < best_d2:
            best, best_d2 = (cx, cy), d2
    if best is None:
        return (world.start[0], world.start[1])
    return best


def goal_vector(x: float, y: float, theta: float, goal: tuple[float, float],
                scale: float = GOAL_VECTOR_SCALE_M) -> tuple[float, float]:
    """Rover-frame (forward, left) vector to the goal over ``scale``, norm capped at 1."""
    dx, dy = goal[0] - x, goal[1] - y
    c, s = math.cos(theta), math.sin(theta)
    fwd = (c * dx + s * dy) / scale
    left = (-s * dx + c * dy) / scale
    norm = math.hypot(fwd, left)
    if norm > 1.0:
        fwd, left = fwd / norm, left / norm
    return (fwd, left)


def hazard_level(x: float, y: float, hazards: list[Rect], falloff: float = HEAT_FALLOFF_M) -> float:
    """1 inside a fire zone, fading linearly to 0 at ``falloff`` metres outside the nearest one."""
    level = 0.0
    for zone in hazards:
        level = max(level, 1.0 - zone.distance(x, y) / falloff)
    return max(0.0, min(1.0, level))


class SensorSuite:
    """Everything the rover senses, concatenated in the layout's order."""

    def __init__(self, layout: SensorLayout, world: World) -> None:
        self.layout = layout
        self.world = world
        self.lidar = FastLidar(world.static_segments(), layout.lidar_rays, layout.lidar_range_m)
        if layout.lidar_sectors is not None:
            self._order, self._bounds = sector_index(layout.lidar_rays, layout.lidar_sectors)
        self.last_ranges: np.ndarray | None = None

    def lidar_ranges(self, physics: WorldPhysics) -> np.ndarray:
        """Raw ranges in metres for every ray (moving obstacles where pymunk has them now)."""
        x, y, theta = physics.rover.pose
        dynamic = box_segments(physics.obstacle_boxes()) if physics.obstacle_bodies else None
        return self.lidar.scan(x, y, theta, dynamic)

    def observe(self, physics: WorldPhysics, visited: np.ndarray) -> np.ndarray:
        layout = self.layout
        x, y, theta = physics.rover.pose
        raw = self.lidar_ranges(physics)
        self.last_ranges = raw  # kept for privileged users (the heuristic): no second scan
        if layout.lidar_sectors is not None:
            ranges = np.minimum.reduceat(raw[self._order], self._bounds) / layout.lidar_range_m
        else:
            ranges = raw / layout.lidar_range_m  # every range is in [0, range_m]: no clipping needed
        parts = [ranges, np.array(compass(theta))]
        if layout.goal_mode == "beacons":
            parts.append(beacons(x, y, theta, self.world.targets, visited))
        else:
            parts.append(np.array(goal_vector(x, y, theta, next_goal(x, y, self.world, visited))))
        parts.append(np.array([hazard_level(x, y, self.world.hazards)]))
        return np.concatenate(parts)
