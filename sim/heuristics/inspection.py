"""The inspection heuristic: greedy to the nearest checkpoint's bearing, Bug2 round equipment, home.

The goal vector points at the nearest unvisited checkpoint, then home; Bug2 round equipment,
fences and shut gates, with the distance closed on a saturated (bearing-only) goal integrated
from its own motion. A beacon layout gives no bearing beyond 5 m: it sweeps lanes like the
rescue heuristic (``sim.heuristics.rescue``), then heads home by dead reckoning.
"""

from __future__ import annotations

import math

from sim.heuristics.angles import wrap
from sim.heuristics.rescue import ReactiveSpiralSearch


def lawnmower_waypoints(forward: float, spacing: float = 12.0, half_width: float = 60.0, lanes: int = 16,
                        step: float = 12.0) -> list[tuple[float, float]]:
    """Points every ``step`` along lanes across ``forward`` (+-``half_width``), ``spacing`` apart ahead."""
    fx, fy = math.cos(forward), math.sin(forward)
    sx, sy = -fy, fx  # across, to the left
    pts: list[tuple[float, float]] = []
    n = max(1, int(round(half_width / step)))
    for lane in range(lanes):
        ahead = lane * spacing
        offsets = [k * half_width / n for k in range(-n, n + 1)]
        if lane % 2:
            offsets.reverse()
        if lane == 0:
            offsets = [o for o in offsets if o >= 0.0] + list(reversed([o for o in offsets if o < 0.0]))
        for o in offsets:
            pts.append((ahead * fx + o * sx, ahead * fy + o * sy))
    return pts


class ReactiveCheckpointSearch(ReactiveSpiralSearch):
    """Inspection: greedy to the nearest checkpoint bearing, bug-style round equipment, then home.

    Reads: the observation (LIDAR, compass, the goal vector or the checkpoint beacon pairs, tilt)
    and its own odometry, free-space map and the distance it has closed on the current goal
    (``_vector_goal``). With beacons (no bearing beyond 5 m) it sweeps lanes from its gate.
    """

    scenario = "inspection"
    surface_scale = 0.8  # gravel (0.7) with concrete roads (1.0): the drive's average on a plant

    def _reset_scenario(self) -> None:
        super()._reset_scenario()
        # the rover starts at the plant's edge (its gate), facing in: lanes across, stepping inwards
        self._waypoints = None
        self._vgoal_key: int | None = None
        self._vclosed = 0.0
        self._vprev_bearing: float | None = None

    def _sweep(self) -> tuple[float, float]:
        if self._waypoints is None:
            self._waypoints = lawnmower_waypoints(self.home_heading, spacing=self.lane_m, step=self.lane_m)
        return super()._sweep()

    def _should_home(self) -> bool:
        if self.decoder.beacons is None:
            return False  # the goal vector itself points home once every checkpoint is done
        return bool(self.tracker.visited.all()) or self.max_time_s - self.t < self._time_to_home()

    # -- goal-vector layouts: greedy to the bearing, Bug2 with the distance closed measured ------
    virtual_range_m = 100.0  # a saturated goal is put this far out, minus the distance closed on it
    vector_follow_limit_s = 90.0  # fences run 200 m with openings only at the roads: follow long

    def _vector_goal(self) -> tuple[float, float]:
        """Towards the goal vector's target, Bug2-style, with progress measured, not guessed.

        Beyond 10 m the vector is saturated: it gives the bearing, not the distance. The rate at
        which the distance falls is still known exactly: the speed driven times the cosine of the
        angle between the motion and the bearing. Integrated per goal, that is the distance closed
        since the goal appeared; the goal handed to ``navigate`` is ``virtual_range_m`` minus it,
        along the bearing, so the stall test and the boundary-following leave rule ("closer than
        where following began, and the way to it free") compare real progress. Inside 10 m the
        vector gives the goal's position itself. A jump of the implied goal (a checkpoint visited,
        or another became the nearest) starts a new goal key, so the progress bookkeeping restarts.
        """
        fwd, left = self.goal_vec
        norm = math.hypot(fwd, left)
        bearing = self.heading + math.atan2(left, fwd) if norm > 1e-9 else self.heading
        if self.vector_jump or self._vgoal_key is None:
            self._vgoal_key = (self._vgoal_key or 0) + 1
            self._vclosed = 0.0
        elif self._moving_dir is not None and self._vprev_bearing is not None:
            step = self._last_step
            self._vclosed += step * math.cos(wrap(self._moving_dir - self._vprev_bearing))
        self._vprev_bearing = bearing
        x, y = self.odo.x, self.odo.y
        if norm < 0.97:
            goal = self.goal_point
        else:
            r = max(10.0, self.virtual_range_m - self._vclosed)
            goal = (x + r * math.cos(bearing), y + r * math.sin(bearing))
        self.follow_limit_s = self.vector_follow_limit_s
        return self.navigate(goal, key=("vector", self._vgoal_key))

