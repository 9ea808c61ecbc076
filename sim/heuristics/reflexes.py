"""Reflexes of the sensor-only heuristics: what overrides the goal for a moment, and why.

* ``StagnationEscape``: the env ends an episode that moves under 0.5 m in 5 s; when the last
  seconds came close to that, drive out a metre, the least turn that opens, away from where the
  rover was and from heat;
* ``HazardReflex``: the hazard level falls off linearly over 3 m outside a fire or plume, so its
  gradient, fitted over the last metres driven, points at the hazard; above a threshold the
  wanted heading is turned to slide along the level's contour (away from it when very close);
* ``ThreePointTurn``: turning back as a three-point turn, never on the spot (turning on the spot
  and driving back nets no displacement, which the env ends as stuck).

Mixins of ``sim.heuristics.base.ReactiveBaseline``, which provides the state they read (``t``,
``heading``, ``odo``, ``free``, ``ranges``, ``map``, ``hazard``, the position history) and the
steering they call (``sim.heuristics.navigation``).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from sim.heuristics.angles import DIRECTIONS, dir_index, wrap, wrap_array
from sim.sensors import HEAT_FALLOFF_M

STAGNATION_GUARD_S = 3.0  # under 0.6 m moved in this long: drive out (the env ends at 0.5 m / 5 s) ...
STAGNATION_WINDOW_S = 4.2  # ... or under STAGNATION_WINDOW_M in this long (loops, U-turns): the env
STAGNATION_WINDOW_M = 0.95  # looks 5 s back, so this leaves 0.8 s to drive out of the 0.5 m disc


class StagnationEscape:
    """Drive out before the env's stuck test (0.5 m in 5 s) ends the episode."""

    def _reset_escape(self) -> None:
        self._unstick_until = -1.0
        self._unstick_heading = 0.0
        self._unstick_from = (0.0, 0.0)
        self.unsticks = 0

    def _stagnation_guard(self) -> float | None:
        """A heading to drive out on when the env is about to end the episode as stuck, else None."""
        if self.t < self._unstick_until:
            ux, uy = self._unstick_from
            if math.hypot(self.odo.x - ux, self.odo.y - uy) < 1.0:
                return self._unstick_heading
            self._unstick_until = -1.0
        hist = self._history
        if hist and self.t - hist[0][0] >= STAGNATION_GUARD_S - 1e-6:
            # the env looks 5 s back: check 3 s back and (loops, U-turns) about 4.5 s back
            _, x0, y0 = next(p for p in hist if p[0] >= self.t - STAGNATION_GUARD_S - 1e-6)
            _, x1, y1 = hist[0]
            if (math.hypot(self.odo.x - x0, self.odo.y - y0) < 0.6
                    or math.hypot(self.odo.x - x1, self.odo.y - y1) < STAGNATION_WINDOW_M):
                # drive out a metre: the least turn that opens at least 1 m, preferably away from
                # where the rover was 4 s ago (the env's 5 s window compares with that point), and
                # away from heat if any
                off = np.abs(wrap_array(DIRECTIONS - self.heading))
                if math.hypot(self.odo.x - x1, self.odo.y - y1) > 0.05:
                    away = math.atan2(self.odo.y - y1, self.odo.x - x1)
                    off = off + 0.5 * np.abs(wrap_array(DIRECTIONS - away))
                if self.hazard > 0.3:
                    g = self._hazard_gradient()
                    if g is not None:
                        off = off + 0.8 * np.abs(wrap_array(DIRECTIONS - math.atan2(-g[1], -g[0])))
                score = np.where(self.free >= 1.0, np.minimum(self.free, 3.0) - 1.2 * off, -10.0 + self.free)
                self._unstick_heading = float(DIRECTIONS[int(np.argmax(score))])
                self._unstick_until = self.t + 4.0
                self._unstick_from = (self.odo.x, self.odo.y)
                self.unsticks += 1
                return self._unstick_heading
        return None

    def _drive_out(self, heading: float) -> tuple[float, float]:
        """(v, omega) for the stagnation guard: turn onto ``heading``, then drive at a set 0.3-0.45 m/s.

        ``_steer`` slows in proportion to the free distance ahead, which in a cluttered pocket
        (a ruin, rubble, a room corner) creeps at under 0.1 m/s: still under the env's 0.5 m in
        5 s. Contact below 0.5 m/s is not a severe impact, so here the speed is held up until
        something is closer than 0.35 m ahead; then the guard picks a new way out next step.
        """
        if self.unstick_fast <= 0.0:
            return self._steer(heading, self.cruise_speed)
        e = wrap(heading - self.heading)
        if abs(e) > 0.35:
            return 0.0, (1.0 if e > 0.0 else -1.0) * self.omega_max
        ahead = min(self.map.free_along(self.odo.x, self.odo.y, self.t, self.heading, self.body_m, 2.0),
                    float(self.ranges[0]) - 0.05)
        if ahead < 0.35:
            self._unstick_until = -1.0  # blocked this way: choose again
            return 0.0, (1.0 if e > 0.0 else -1.0) * self.omega_max
        v = self.unstick_fast if ahead > 0.9 else 0.3
        return v, max(-1.0, min(1.0, 2.5 * e / (0.5 * math.pi))) * self.omega_max


class HazardReflex:
    """Slide along the contour of a fire's or a plume's level instead of into it."""

    def _reset_hazard(self) -> None:
        self._hazard_trail: deque[tuple[float, float]] = deque()  # (odometer, level)
        self._hazard_pts: deque[tuple[float, float, float]] = deque(maxlen=40)

    def _hazard_slope(self) -> float:
        """Rise of the hazard level per metre over the last half metre driven."""
        (s0, h0), (s1, h1) = self._hazard_trail[0], self._hazard_trail[-1]
        return (h1 - h0) / (s1 - s0) if s1 - s0 > 0.2 else 0.0

    def _hazard_gradient(self) -> tuple[float, float] | None:
        """Least-squares gradient of the hazard level over the recent path (odometry frame), if observable."""
        pts = self._hazard_pts
        if len(pts) < 6:
            return None
        arr = np.asarray(pts)
        xy = arr[:, :2] - arr[:, :2].mean(axis=0)
        cov = xy.T @ xy / len(arr)
        if np.linalg.eigvalsh(cov)[0] < 0.03 ** 2:  # a straight path: the sideways slope is not observable
            return None
        g, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(arr)), xy]), arr[:, 2], rcond=None)
        return float(g[1]), float(g[2])

    def _hazard_reflex(self, intended: float) -> float | None:
        """Near heat or gas: ``intended`` turned to slide along the level's contour, away from the rise.

        The level falls off linearly over ``HEAT_FALLOFF_M`` outside a hazard, so its gradient,
        fitted over the last metres driven, points at the hazard. When the path was too straight
        to tell the sideways slope, the rover weaves a little to measure it. None: no change.
        """
        h = self.hazard
        if h <= 0.05:
            self._hazard_pts.clear()
            return None
        self._hazard_pts.append((self.odo.x, self.odo.y, h))
        if h < self.hazard_warn:
            return None
        g = self._hazard_gradient()
        if g is None:
            if self._hazard_slope() <= 0.0:
                return None  # not getting worse along the way it goes
            weave = 1.0 if int(self.t / 0.8) % 2 == 0 else -1.0
            return intended + weave * math.radians(35.0)
        gx, gy = g
        norm = math.hypot(gx, gy)
        if norm < 0.3 / HEAT_FALLOFF_M:
            return None
        ux, uy = gx / norm, gy / norm
        dx, dy = math.cos(intended), math.sin(intended)
        up = dx * ux + dy * uy
        if up <= 0.0 and h < 0.85:
            return None
        dx, dy = dx - max(up, 0.0) * ux, dy - max(up, 0.0) * uy  # along the contour
        if h >= 0.85:
            dx, dy = dx - 0.7 * ux, dy - 0.7 * uy  # too close: away as well
        if math.hypot(dx, dy) < 1e-6:
            dx, dy = -ux, -uy
        return math.atan2(dy, dx)


class ThreePointTurn:
    """Turn back beside the way in, so the way back is not the same ground (the stuck test)."""

    def _reset_turn(self) -> None:
        self._turn: dict[str, Any] | None = None

    def turn_back(self, heading: float) -> None:
        """Turn onto ``heading`` (about opposite) as a three-point turn: a quarter turn towards the
        roomier side, across the way about 0.8 m, then round. Turning on the spot and driving back
        nets no displacement, which the env ends as stuck; this puts the way back beside the way in.
        """
        left = float(self.free[dir_index(self.heading + 0.5 * math.pi)])
        right = float(self.free[dir_index(self.heading - 0.5 * math.pi)])
        side = 1.0 if left >= right else -1.0
        self._turn = {"phase": 0, "across": self.heading + side * 0.5 * math.pi, "final": heading,
                      "from": (self.odo.x, self.odo.y), "room": max(left, right), "since": self.t}

    def _turning(self) -> tuple[float, float] | None:
        tb = self._turn
        if tb is None:
            return None
        if self.t - tb["since"] > 8.0:
            self._turn = None
            return None
        if tb["phase"] == 0:  # quarter turn
            if abs(wrap(tb["across"] - self.heading)) < 0.15:
                tb["phase"], tb["from"] = 1, (self.odo.x, self.odo.y)
            else:
                return 0.0, max(-1.0, min(1.0, 2.5 * wrap(tb["across"] - self.heading) / (0.5 * math.pi))) \
                    * self.omega_max
        if tb["phase"] == 1:  # across
            fx, fy = tb["from"]
            gone = math.hypot(self.odo.x - fx, self.odo.y - fy)
            ahead = self.map.free_along(self.odo.x, self.odo.y, self.t, self.heading, self.body_m, 2.0)
            if gone < min(0.8, tb["room"] - 0.6) and ahead > 0.5:
                return min(0.5, max(0.15, ahead - 0.4)), 0.0
            tb["phase"] = 2
        e = wrap(tb["final"] - self.heading)  # round onto the way back
        if abs(e) < 0.3:
            self._turn = None
            return None
        return 0.0, (1.0 if e > 0.0 else -1.0) * self.omega_max
