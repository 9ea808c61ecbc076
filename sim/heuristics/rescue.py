"""The rescue heuristic: outward square rings round the base, lit survivor beacons, home after three.

Outward concentric square rings round the base in the odometry frame, from 24 m half-side (no
survivor is within 25 m of the base), lanes 12 m apart (twice the beacon range plus a survivor's
size), diverting to a survivor whose beacon lights; sweep points given up against something far
out mark the area's edge; home (towards the odometry origin) after three, or four when time
allows; with fewer than three it searches to the end. With the goal vector it goes greedily
where the vector points instead of sweeping.
"""

from __future__ import annotations

import math

from sim.heuristics.angles import dir_index
from sim.heuristics.base import ReactiveBaseline
from sim.sensors import BEACON_RADIUS_M
from sim.spiral import square_spiral


def square_rings(first: float, spacing: float, rings: int, step: float) -> list[tuple[float, float]]:
    """Points every ``step`` round concentric squares of half-side ``first``, ``first + spacing``, ...

    Each ring starts and ends at the middle of its east side (odometry frame), counter-clockwise;
    the hop to the next ring is the ``spacing`` eastwards. Neighbouring rings are ``spacing``
    apart, so a sweep width of ``spacing`` leaves no gap between them.
    """
    pts: list[tuple[float, float]] = []
    for k in range(rings):
        r = first + k * spacing
        corners = [(r, 0.0), (r, r), (-r, r), (-r, -r), (r, -r), (r, 0.0)]
        pts.append(corners[0])
        for (x0, y0), (x1, y1) in zip(corners[:-1], corners[1:], strict=True):
            n = max(1, int(round(math.hypot(x1 - x0, y1 - y0) / step)))
            pts.extend((x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n) for i in range(1, n + 1))
    return pts


class ReactiveSpiralSearch(ReactiveBaseline):
    """Rescue: outward square spiral from the base, divert to lit survivor beacons, home after three.

    The spiral is in the odometry frame, on the compass axes, lanes ``lane_m`` apart: twice the
    beacon range plus a survivor's size, so no survivor lies between two lanes unseen. The base
    is somewhere inside the search area, not at a known place: when a waypoint has to be given up
    against something at least ``edge_min_m`` out along a leg, that is taken as the area's edge and
    later waypoints beyond it are pulled inside. The sweep is concentric square rings from
    ``first_ring_m`` out (the mission brief puts every survivor 25 m or more from the base), and
    with fewer than ``needed`` survivors found it searches to the time limit (only the survivors
    found count for success; the return is a bonus).

    Reads: the observation (LIDAR, compass, the survivor beacon pairs or the goal vector, tilt,
    hazard) and its own odometry, free-space map and beacon history; the mission's rules (time
    limit, survivors needed, their least distance from the base), no map.
    """

    scenario = "rescue"
    cruise_speed = 1.0
    look_m = 3.0
    map_radius_m = 6.0
    carve_every = 2  # the 6 m map every 0.2 s (0.2 m driven): half the controller's cost, same free space
    clearance_m = 0.35
    hazard_warn = 0.3
    needed = 3  # survivors for success: then home (all four when the time left allows)
    lane_m = 2.0 * (BEACON_RADIUS_M + 1.0)
    edge_min_m = 25.0
    edge_margin_m = 5.0
    sweep_bug = False  # open ground: no boundary following to sweep points (a blocked one is given up)
    # the sweep's first ring (half-side, m): 0 = the square spiral out of the base; else concentric
    # square rings from this half-side out (the mission brief puts no survivor within 25 m of the
    # base, so lanes closer in would sweep ground that holds none)
    first_ring_m = 2.0 * lane_m
    home_early = False  # True: head home near the time limit even with fewer than ``needed`` found

    def _reset_scenario(self) -> None:
        if self.first_ring_m > 0.0:
            self._waypoints = square_rings(self.first_ring_m, self.lane_m, rings=8, step=self.lane_m)
        else:
            self._waypoints = square_spiral(self.lane_m, self.lane_m, legs=20)
        self._wp = 0
        self._wp_since = 0.0
        self._homing = False
        self._bounds = {"x+": math.inf, "x-": -math.inf, "y+": math.inf, "y-": -math.inf}
        self._given_up: list[tuple[float, float]] = []
        self._trapped = False
        self.state = "sweep"

    def _found(self) -> int:
        if self.decoder.beacons is None:
            return self.vector_visits
        return int(self.tracker.visited.sum())

    def _should_home(self) -> bool:
        found = self._found()
        enough = found >= min(self.needed, self.num_targets)
        if enough and (found >= self.num_targets or self.max_time_s - self.t < self._time_to_home() + 200.0):
            return True
        # fewer than needed: going home cannot make the mission a success (the env counts
        # survivors found within the time limit; the return is a bonus), so search to the end
        return self.home_early and self.max_time_s - self.t < self._time_to_home() and found >= 1

    def _decide(self) -> tuple[float, float]:
        if not self._homing and self._should_home():
            self._homing = True
        if self._homing:
            self.state = "home"
            return self._home(trail=False)
        if self.decoder.beacons is None:
            self.state = "vector"
            return self._vector_goal()
        chase = self._chase()
        if chase is not None:
            self.state = "chase"
            self._wp_since = self.t
            return chase
        self.state = "sweep"
        return self._sweep()

    def _clip(self, point: tuple[float, float]) -> tuple[float, float]:
        b, m = self._bounds, self.edge_margin_m
        return (min(max(point[0], b["x-"] + m), b["x+"] - m), min(max(point[1], b["y-"] + m), b["y+"] - m))

    def _learn_edge(self, wp: tuple[float, float]) -> None:
        """A waypoint given up: if the way to it was blocked far out along a leg, that is the area's edge."""
        x, y = self.odo.x, self.odo.y
        blocked = self._follow is not None or self.free[dir_index(math.atan2(wp[1] - y, wp[0] - x))] < 3.0
        if not blocked:
            return
        dx, dy = wp[0] - x, wp[1] - y
        if abs(dx) >= abs(dy):
            key, coord = ("x+", x) if dx > 0 else ("x-", x)
        else:
            key, coord = ("y+", y) if dy > 0 else ("y-", y)
        if abs(coord) >= self.edge_min_m:
            b = self._bounds
            b[key] = min(b[key], coord + 1.0) if key.endswith("+") else max(b[key], coord - 1.0)

    def _sweep(self) -> tuple[float, float]:
        x, y = self.odo.x, self.odo.y
        while self._wp < len(self._waypoints):
            wx, wy = self._clip(self._waypoints[self._wp])
            d = math.hypot(wx - x, wy - y)
            if d > 3.0 and self.t - self._wp_since < 15.0 + 1.6 * d:
                break
            if d > 3.0:  # given up: an edge of the area, or a trap (two given up close together)?
                self._learn_edge((wx, wy))
                self._given_up.append((x, y))
                last = self._given_up[-2:]
                self._trapped = len(last) == 2 and math.hypot(last[0][0] - last[1][0], last[0][1] - last[1][1]) < 6.0
            else:
                self._trapped = False
            self._wp += 1
            self._wp_since = self.t
            # clipped onto (or next to) the one just done: nothing new to sweep there
            while self._wp < len(self._waypoints) and math.hypot(
                    self._clip(self._waypoints[self._wp])[0] - wx, self._clip(self._waypoints[self._wp])[1] - wy) < 4.0:
                self._wp += 1
        if self._wp >= len(self._waypoints):
            self._homing = True
            return self._home(trail=False)
        # open ground: no boundary following to a sweep point (a blocked one is given up), unless the
        # last two were given up close together: inside a ruin, say, which only following its walls leaves
        return self.navigate(self._clip(self._waypoints[self._wp]), key=("waypoint", self._wp),
                             bug=self.sweep_bug or self._trapped)
