"""The rescue planner: an outward square spiral sweep from the base (the research's sweep), privileged.

Survivor positions are *not* known in advance: the sweep's lanes are 10 m apart, twice the 5 m
beacon range, so every point of open ground comes within beacon range of some lane. When a
survivor's beacon lights (the privileged equivalent: the rover is within 5 m of it) the rover
goes to it, then resumes the sweep. Map knowledge is privileged (rubble, ruins and slopes are
planned around on a 0.5 m grid); the plumes are not avoided, they drift too fast to plan for.

It heads home once all four survivors are found, or once three are and the time left is
barely enough to get back (the return bonus), or when the spiral runs out.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from sim.planners.field import FieldPlanner
from sim.sensors import BEACON_RADIUS_M
from sim.spiral import square_spiral
from sim.worlds.grid import distance_field
from sim.worlds.world import Rect, World

LANE_SPACING_M = 10.0  # twice the beacon range: the sweep misses no open ground
WAYPOINT_STEP_M = 10.0
WAYPOINT_REACHED_M = 4.0  # well inside the 5 m beacon range; closer invites dead ends
WAYPOINT_HALF_M = 0.75
MAP_MARGIN_M = 3.0
SNAP_LIMIT_M = 4.0  # a waypoint inside rubble moves to open ground this close, or is dropped
RETURN_SPEED = 0.55  # m/s assumed on the way home (slopes, detours) ...
RETURN_DETOUR = 1.4  # ... over a path this much longer than the straight line
RETURN_RESERVE_S = 30.0
DETOUR_RATIO = 1.5  # a waypoint whose path is this much longer than the straight line ...
DETOUR_EXTRA_M = 8.0  # ... plus this is behind a ruin or a pile: skipped (U-turns get a rover
MAX_SKIPS = 2  # ended as stuck); at most this many in a row
WAYPOINT_PATIENCE_S = 25.0  # plus the straight-line time at 0.5 m/s, then skip the waypoint


def spiral_points(cx: float, cy: float, width: float, height: float,
                  spacing: float = LANE_SPACING_M, step: float = WAYPOINT_STEP_M,
                  margin: float = MAP_MARGIN_M) -> list[tuple[float, float]]:
    """Points every ``step`` along a square spiral out of (cx, cy), only those on the map.

    The spiral stops once a whole ring lies off the map.
    """
    reach = math.hypot(max(cx, width - cx), max(cy, height - cy))
    legs = 0
    while (legs // 2) * spacing <= 2.0 * reach + spacing:
        legs += 1
    on_map = [(px, py) for px, py in square_spiral(spacing, step, legs, (cx, cy))
              if margin <= px <= width - margin and margin <= py <= height - margin]
    return [(cx, cy), *on_map]


class SpiralSweepHeuristic(FieldPlanner):
    """``policy(obs) -> action`` for ``RoverRescue-v0``: sweep outwards, detour to lit beacons."""

    def __init__(self, env: gym.Env, speed: float = 1.0) -> None:
        super().__init__(env, speed=speed)
        self._waypoints: list[tuple[float, float]] = []

    def _plan_world(self, world: World) -> None:
        super()._plan_world(world)
        grid = self.grid
        reach = grid.flood(grid.nearest_free(*grid.cell(world.start[0], world.start[1])))
        rr, cc = np.nonzero(reach)
        points = []
        limit = (SNAP_LIMIT_M / grid.resolution) ** 2
        for px, py in spiral_points(world.start[0], world.start[1], world.width, world.height):
            row, col = grid.cell(px, py)
            if not reach[row, col]:
                d2 = (rr - row) ** 2 + (cc - col) ** 2
                k = int(np.argmin(d2))
                if d2[k] > limit:
                    continue
                row, col = int(rr[k]), int(cc[k])
            point = grid.centre(row, col)
            if points and math.hypot(point[0] - points[-1][0], point[1] - points[-1][1]) < WAYPOINT_STEP_M / 2:
                continue  # snapped onto (or next to) the previous one: nothing new to sweep
            points.append(point)
        self._waypoints = points
        self._unit_cost = np.ones(grid.free.shape)

    def _detour(self, x: float, y: float, wx: float, wy: float) -> bool:
        """Is the waypoint much farther by path than in a straight line (cheap when in sight)?"""
        if self._in_sight(x, y, wx, wy):
            return False
        grid = self.grid
        start = grid.nearest_free(*grid.cell(x, y))
        field = distance_field(grid.free, self._unit_cost, [grid.nearest_free(*grid.cell(wx, wy))],
                               stop_at=start, slack=1.0, margin=0.0)
        straight = math.hypot(wx - x, wy - y)
        return field[start] * grid.resolution > DETOUR_RATIO * straight + DETOUR_EXTRA_M

    def reset(self) -> None:
        super().reset()
        self._wp = 0
        self._wp_since = 0.0
        self._homing = False
        self._chasing: int | None = None

    def _goal_zones(self, base: gym.Env) -> tuple[object, list[Rect]]:
        x, y, _ = base.physics.rover.pose
        world = self.world
        found = int(base.visited.sum())
        now = base.sim_time
        home = world.start_zone
        if not self._homing:
            left = base.max_time_s - now
            needed = RETURN_DETOUR * math.hypot(x - world.start[0], y - world.start[1]) / RETURN_SPEED
            if found == len(world.targets) or (found >= 3 and left < needed + RETURN_RESERVE_S):
                self._homing = True
        if not self._homing:
            if self._chasing is not None and base.visited[self._chasing]:
                self._chasing = None
                self._wp_since = now  # the sweep resumes: fresh patience for its waypoint
            if self._chasing is None:
                for i, zone in enumerate(world.targets):  # a lit beacon: go to that survivor
                    if not base.visited[i] and zone.distance(x, y) <= BEACON_RADIUS_M:
                        self._chasing = i  # and stay on it (no flip-flop at the beacon's edge)
                        break
            if self._chasing is not None:
                return ("survivor", self._chasing), [world.targets[self._chasing].shrunk(0.3)]
            while self._wp < len(self._waypoints):
                wx, wy = self._waypoints[self._wp]
                patience = WAYPOINT_PATIENCE_S + 2.0 * math.hypot(wx - x, wy - y)
                if math.hypot(wx - x, wy - y) > WAYPOINT_REACHED_M and now - self._wp_since < patience:
                    break
                self._wp += 1
                self._wp_since = now
                skips = 0
                while (skips < MAX_SKIPS and self._wp + 1 < len(self._waypoints)
                       and self._detour(x, y, *self._waypoints[self._wp])):
                    self._wp += 1
                    skips += 1
            if self._wp < len(self._waypoints):
                wx, wy = self._waypoints[self._wp]
                h = WAYPOINT_HALF_M
                return ("waypoint", self._wp), [Rect(wx - h, wy - h, wx + h, wy + h)]
            self._homing = True
        return ("home",), [Rect(home.x0 + 0.6, home.y0 + 0.6, home.x1 - 0.6, home.y1 - 0.6)]
