"""Local navigation of the sensor-only heuristics: free-heading choice, steering, boundary following.

Towards a goal in the odometry frame (``Navigation.navigate``): among the 72 candidate headings,
those whose swept corridor (the body's width, preferably with a margin) the free-space map shows
free for a look-ahead distance, the one closest to the goal bearing (with hysteresis); speed
falls with the free distance ahead, never meeting anything at 0.5 m/s (a severe impact ends the
episode). Big turns go on an arc where there is room: turning on the spot and driving back nets
no displacement, which the env ends as stuck.

When that stalls (no 0.5 m of progress in ``STALL_S``), bug-style boundary following
(``BoundaryFollowing``): keep a wall on one side at a set distance (left/right-hand rule) until
the goal is closer than where following began and its direction is free, or the obstacle has
been gone round (then the other side next time); the side flips, with a doubled time limit,
when it takes too long.

Both are mixins of ``sim.heuristics.base.ReactiveBaseline``, which provides what they read each
step: ``heading``, ``odo`` (the odometry pose), ``t``, ``free`` / ``roomy`` (free travel along
each heading for the body's and the preferred corridor), ``ranges``, ``map`` and the tuning
class attributes (``cruise_speed``, ``look_m``, ``body_m``, ``stop_margin_m``, ...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.heuristics.angles import DIRECTIONS, dir_index, wrap, wrap_array

STALL_S = 7.0  # no 0.5 m of progress towards the goal in this long: follow the boundary
FOLLOW_LIMIT_S = 25.0  # first boundary-following leg; doubled on every side flip
WALL_LOST_RADIUS_M = 1.0
WALL_LOST_GIVE_UP_S = 4.0  # boundary following in open ground with no boundary for this long: stop


class Navigation:
    """Heading choice and steering towards a goal; hands over to boundary following on a stall."""

    def _reset_navigation(self) -> None:
        self._choice = 0.0  # last chosen heading (world)
        self._arc_side = 0.0  # a big turn in progress, to this side (0: none)
        self._goal_key: object = None
        self._dir_key: object = None
        self._dir_goal = (0.0, 0.0)
        self._best = math.inf
        self._best_t = 0.0

    def _steer(self, target: float, speed: float) -> tuple[float, float]:
        """(v m/s, omega rad/s) to turn onto world heading ``target`` and drive at most ``speed``."""
        e = wrap(target - self.heading)
        omega = max(-1.0, min(1.0, 2.5 * e / (0.5 * math.pi))) * self.omega_max
        ahead = min(self.map.free_along(self.odo.x, self.odo.y, self.t, self.heading, self.body_m, 3.0),
                    float(self.ranges[0]) - 0.05)
        if abs(e) > 0.75:
            # a big turn: on an arc when there is room (turning on the spot and driving back nets
            # no displacement, which the env ends as stuck), else on the spot
            left = float(self.free[dir_index(self.heading + 0.5 * math.pi)])
            right = float(self.free[dir_index(self.heading - 0.5 * math.pi)])
            side = 1.0 if e > 0.0 else -1.0
            if abs(e) > 2.6:  # turning back: towards the roomier side
                side = 1.0 if left >= right else -1.0
            if self._arc_side != 0.0 and abs(e) > 1.2:
                side = self._arc_side  # keep turning the way it started (e wobbles about +-180 deg)
            self._arc_side = side
            room = left if side > 0.0 else right
            radius = min(1.0, (room - 0.6) / 2.0)  # as wide as the room on that side allows
            if ahead >= 0.8 and radius >= 0.2:
                v = min(self.cruise_speed, radius * self.omega_max)
                omega = side * v / radius
            else:
                v, omega = 0.0, side * self.omega_max
        else:
            self._arc_side = 0.0
            v = speed * math.cos(e) ** 2
            if abs(e) > 0.2:  # turning: slow down if something is close on that side (the body swings into it)
                side = 1.0 if e > 0.0 else -1.0
                near = min(float(self.free[dir_index(self.heading + side * math.radians(a))]) for a in (30, 60, 90))
                if near < 0.8:
                    v = min(v, 0.3)
        v = min(v, max(0.0, (ahead - self.stop_margin_m) / self.speed_slope_m) * self.cruise_speed)
        if ahead < 0.9:
            v = min(v, 0.3)  # never meet anything at severe-impact speed (0.5 m/s)
        return v, omega

    def _select(self, bearing: float, need: float, window: float | None = None) -> float | None:
        """Free world heading closest to ``bearing`` (with hysteresis); None when none is free.

        A heading with the preferred clearance free for ``need`` wins over one only the body fits.
        """
        off_goal = np.abs(wrap_array(DIRECTIONS - bearing))
        allowed = np.ones(len(DIRECTIONS), dtype=bool) if window is None else off_goal <= window
        for free in (self.roomy, self.free):
            ok = allowed & (free >= need)
            if ok.any():
                break
        else:
            return None
        cost = off_goal + 0.1 * np.abs(wrap_array(DIRECTIONS - self.heading))
        cost = np.where(ok, cost, np.inf)
        best = int(np.argmin(cost))
        prev = dir_index(self._choice)
        if ok[prev] and cost[prev] <= cost[best] + 0.15:
            best = prev
        return float(DIRECTIONS[best])


    def navigate(self, goal: tuple[float, float], speed: float | None = None, key: object = None,
                 window: float | None = None, centre: bool = False, bug: bool = True) -> tuple[float, float]:
        """(v, omega) towards ``goal`` (odometry frame): free-heading choice, bug-style escape.

        ``bug=False`` (a look-ahead point on the breadcrumb trail, which moves on as the rover
        does) never starts boundary following.
        """
        speed = self.cruise_speed if speed is None else speed
        gx, gy = goal
        dist = math.hypot(gx - self.odo.x, gy - self.odo.y)
        bearing = math.atan2(gy - self.odo.y, gx - self.odo.x) if dist > 1e-9 else self.heading
        if key != self._goal_key:
            self._goal_key = key
            self._best, self._best_t = dist, self.t
            self._new_goal_following()
        if dist < self._best - 0.5:
            self._best, self._best_t = dist, self.t
        need = min(self.look_m, max(0.6, dist))
        if self._follow is not None:
            self._follow_progress(dist, bearing, need)
        if self._follow is None and bug and self.t - self._best_t > STALL_S and dist > 1.0:
            self._start_following(dist, bearing, need)
        if self._follow is not None:
            return self._follow_step(dist, speed)
        direction = self._select(bearing, need, window)
        if direction is None:
            direction = self._select(bearing, min(need, 0.8))
        if direction is None:
            direction = float(DIRECTIONS[int(np.argmax(self.free))])
        if centre:
            direction += self._centring()
        self._choice = direction
        cap = speed if dist > 1.5 else min(speed, 0.25 + 0.5 * dist)
        return self._steer(direction, cap)

    def navigate_dir(self, direction: float, key: object, **kw: Any) -> tuple[float, float]:
        """``navigate`` along a world direction: towards a far point fixed when ``key`` first appears."""
        if key != self._dir_key:
            self._dir_key = key
            self._dir_goal = (self.odo.x + 200.0 * math.cos(direction), self.odo.y + 200.0 * math.sin(direction))
        return self.navigate(self._dir_goal, key=key, **kw)

    def _centring(self) -> float:
        """Heading correction (rad) towards the middle between the walls either side."""
        left = min(float(self.free[dir_index(self.heading + math.radians(a))]) for a in (80.0, 90.0, 100.0))
        right = min(float(self.free[dir_index(self.heading - math.radians(a))]) for a in (80.0, 90.0, 100.0))
        if max(left, right) > 3.0:
            return 0.0
        return max(-0.3, min(0.3, 0.4 * (left - right)))


class BoundaryFollowing:
    """Bug-style escape: follow a wall round whatever stalls the way to the goal, then leave it.

    ``_follow`` is the leg in progress (None: not following): the side, the goal distance where
    it began (``hit``), when and where it began, its time limit and the path driven along it.
    """

    def _reset_following(self) -> None:
        self._follow: dict[str, Any] | None = None
        self._follow_limit = FOLLOW_LIMIT_S
        self._next_side = 0.0
        self._wf: dict[str, Any] | None = None

    def _new_goal_following(self) -> None:
        """A new goal: no leg in progress, the first leg's time limit, no side preferred."""
        self._follow = None
        self._follow_limit = self.follow_limit_s
        self._next_side = 0.0

    def _follow_progress(self, dist: float, bearing: float, need: float) -> None:
        """Leave the boundary when past the obstacle or round it; flip sides when a leg runs long."""
        f = self._follow
        direct_ok = self.free[dir_index(bearing)] >= min(need, 1.5)
        f["path"] += abs(self.odo.travelled - f["odo"])
        f["odo"] = self.odo.travelled
        looped = f["path"] > 8.0 and math.hypot(self.odo.x - f["at"][0], self.odo.y - f["at"][1]) < 1.5
        if (dist < f["hit"] - 0.7 and direct_ok) or dist < 0.8 or looped:
            # left the obstacle closer to the goal, or went all the way round it (then no more
            # following for a while, and the other side next time)
            if looped:
                self._next_side = -f["side"]
            self._follow = None
            self._best, self._best_t = dist, self.t + (STALL_S if looped else 0.0)
        elif self.t - f["since"] > f["limit"]:
            f["side"] = -f["side"]
            f["since"] = self.t
            f["limit"] *= 2.0

    def _start_following(self, dist: float, bearing: float, need: float) -> None:
        """Begin a leg on the side away from the free heading nearest the goal (or the side owed)."""
        choice = self._select(bearing, need)
        side = -1.0 if (choice is not None and wrap(choice - bearing) > 0.0) else 1.0
        if self._next_side:
            side, self._next_side = self._next_side, 0.0
        self._follow = {"side": side, "hit": dist, "since": self.t, "limit": self._follow_limit,
                        "at": (self.odo.x, self.odo.y), "path": 0.0, "odo": self.odo.travelled}
        self._follow_limit *= 2.0

    def _follow_step(self, dist: float, speed: float) -> tuple[float, float]:
        """(v, omega) along the boundary; open ground with no wall for a while ends the leg."""
        out = self.wall_follow(self._follow["side"], speed=min(speed, 0.6))
        wf = self._wf
        if wf["lost_at"] is not None and self.t - wf["lost_t"] > WALL_LOST_GIVE_UP_S:
            self._follow = None  # nothing to follow round: head for the goal again
            self._best, self._best_t = dist, self.t
        return out

    def wall_follow(self, side: float, distance: float = 0.65, speed: float = 0.5) -> tuple[float, float]:
        """(v, omega) keeping a wall on ``side`` (+1 left, -1 right) at ``distance`` (left/right-hand rule).

        Wall ahead: turn away on the spot. Wall lost (a doorway, the end of a wall): carry on
        for the jamb to clear, then turn in. Otherwise steer to hold the distance.
        """
        def free_at(deg: float) -> float:
            return float(self.free[dir_index(self.heading + side * math.radians(deg))])

        ahead = min(free_at(0.0), free_at(10.0), free_at(-10.0))
        beside = min(free_at(80.0), free_at(90.0), free_at(100.0))
        diagonal = free_at(45.0)
        wf = self._wf
        if wf is None or wf["side"] != side:
            wf = self._wf = {"side": side, "lost_at": None, "lost_t": 0.0}
        if ahead < distance + 0.35:
            wf["lost_at"] = None
            self._choice = self.heading - side * math.radians(60.0)
            return 0.0, -side * self.omega_max
        if beside > distance + 1.2 and diagonal > distance + 1.5:
            if wf["lost_at"] is None:
                wf["lost_at"], wf["lost_t"] = (self.odo.x, self.odo.y), self.t
            lx, ly = wf["lost_at"]
            self._choice = self.heading
            if math.hypot(self.odo.x - lx, self.odo.y - ly) < 0.45:  # let the jamb clear first
                return self._steer(self.heading, speed)
            v = min(speed, max(0.0, (ahead - self.stop_margin_m) / self.speed_slope_m) * self.cruise_speed)
            return v, side * max(v, 0.2) / WALL_LOST_RADIUS_M  # round the end of the wall on a 1 m arc
        wf["lost_at"] = None
        error = max(-1.0, min(1.0, beside - distance))
        self._choice = self.heading + side * math.radians(35.0) * error
        return self._steer(self._choice, speed)
