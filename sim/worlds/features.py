"""Outdoor and industrial features: terrain slopes, drifting plumes, scheduled gates, surfaces.

Every feature is a closed-form function of position and (for the moving ones) of time, for the
same reason the indoor patrol box is: physics, sensors, planners and plots can all ask "what is
here, at time t" without simulating anything, and a seed fully determines the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.layout import TILT_FULL_SCALE_DEG
from sim.worlds.world import Rect

# traction: speed scale = surface factor x slope factor, never below MIN_TRACTION so every
# slope stays passable (solvability is a free-space question only)
UPHILL_LOSS = 1.6  # speed lost per unit of rise/run climbing (a 0.25 grade: -40 %)
DOWNHILL_LOSS = 0.8  # descending is slowed too (the rover brakes), half as much
CROSS_SLOPE_LOSS = 0.6  # side slopes make the wheels slip
MIN_TRACTION = 0.3
TILT_FULL_SCALE_RAD = math.radians(TILT_FULL_SCALE_DEG)


@dataclass
class Terrain:
    """Ground height as a sum of Gaussian bumps: hills (amp > 0) and craters (amp < 0).

    A smooth closed form gives an exact gradient everywhere, which is what the slope sensors
    and the traction model need; the ground is never a wall (rubble and ruins are).
    """

    cx: np.ndarray
    cy: np.ndarray
    amp: np.ndarray
    sigma: np.ndarray

    def __post_init__(self) -> None:
        self.cx = np.asarray(self.cx, dtype=np.float64)
        self.cy = np.asarray(self.cy, dtype=np.float64)
        self.amp = np.asarray(self.amp, dtype=np.float64)
        self.sigma = np.asarray(self.sigma, dtype=np.float64)
        self._inv2s2 = 0.5 / (self.sigma * self.sigma)
        self._k = -self.amp / (self.sigma * self.sigma)  # d/dx of amp * exp(...) is k (x - cx) exp(...)
        self._hills = list(zip(self.cx.tolist(), self.cy.tolist(), self._inv2s2.tolist(), self._k.tolist(), strict=True))

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Height in metres (vectorised over any shape of x, y)."""
        x = np.asarray(x, dtype=np.float64)[..., None]
        y = np.asarray(y, dtype=np.float64)[..., None]
        r2 = (x - self.cx) ** 2 + (y - self.cy) ** 2
        return np.sum(self.amp * np.exp(-r2 * self._inv2s2), axis=-1)

    def gradient(self, x: float, y: float) -> tuple[float, float]:
        """(dh/dx, dh/dy) at one point: rise per metre east and north.

        Plain floats, summed hill by hill in order, on purpose: the env calls this every step, and
        numpy's ``dot`` (BLAS, a kernel per CPU) and SIMD ``exp`` round differently on different
        CPUs, which moved episodes by an ulp from one machine to the next. ``math.exp`` and a
        sequential sum give the same bits wherever the same libm runs.
        """
        gx = gy = 0.0
        for cx, cy, inv2s2, k in self._hills:
            dx = x - cx
            dy = y - cy
            w = k * math.exp(-(dx * dx + dy * dy) * inv2s2)
            gx += w * dx
            gy += w * dy
        return gx, gy

    def slopes(self, x: float, y: float, theta: float) -> tuple[float, float]:
        """(along, across) grades in the rover frame: rise per metre ahead and to the left."""
        gx, gy = self.gradient(x, y)
        c, s = math.cos(theta), math.sin(theta)
        return (c * gx + s * gy, -s * gx + c * gy)


def tilt_inputs(along: float, across: float) -> tuple[float, float]:
    """(pitch, roll) inputs: slope angles over 30 degrees, clipped to [-1, 1]."""
    pitch = math.atan(along) / TILT_FULL_SCALE_RAD
    roll = math.atan(across) / TILT_FULL_SCALE_RAD
    return (min(max(pitch, -1.0), 1.0), min(max(roll, -1.0), 1.0))


def slope_traction(along: float, across: float) -> float:
    """Speed scale from the slope alone (1 on the flat)."""
    loss = UPHILL_LOSS * max(along, 0.0) + DOWNHILL_LOSS * max(-along, 0.0) + CROSS_SLOPE_LOSS * abs(across)
    return max(MIN_TRACTION, 1.0 - loss)


@dataclass(frozen=True)
class Surface:
    """A patch of ground with its own traction (concrete path 1.0, gravel less)."""

    rect: Rect
    traction: float
    kind: str


@dataclass(frozen=True)
class Plume:
    """Fire smoke or gas: a disc drifting with a constant wind, a closed-form function of time.

    The centre moves along ``origin + s * wind_dir`` with ``s = (phase_m + speed * t) mod length``;
    ``origin`` and the end of the run lie outside the map by more than the radius plus the heat
    falloff, so the wrap-around (a fresh plume upwind) is never seen or felt on the map.
    """

    origin: tuple[float, float]
    direction: tuple[float, float]  # unit vector, down-wind
    speed: float  # m/s, the wind
    length: float  # metres of drift before the plume wraps round
    radius: float
    phase_m: float = 0.0

    def centre(self, t: float) -> tuple[float, float]:
        s = (self.phase_m + self.speed * t) % self.length
        return (self.origin[0] + self.direction[0] * s, self.origin[1] + self.direction[1] * s)

    def distance(self, x: float, y: float, t: float) -> float:
        """Distance from a point to the plume's edge (negative inside)."""
        cx, cy = self.centre(t)
        return math.hypot(x - cx, y - cy) - self.radius

    def band_distance(self, x: float, y: float) -> float:
        """Distance from a point to the line the centre travels: under the radius, it gets gassed."""
        dx, dy = x - self.origin[0], y - self.origin[1]
        return abs(-self.direction[1] * dx + self.direction[0] * dy)


@dataclass(frozen=True)
class ScheduledGate:
    """A sliding barrier closing a passage on a fixed cycle: closed, slide open, open, slide shut.

    It quacks like ``MovingObstacle`` (``half_w``, ``half_h``, ``a``, ``b``, ``speed``, ``state``,
    ``position``, ``velocity``), so the physics moves it as a kinematic box the LIDAR sees, and
    it waits (its clock stops) while the rover stands in the way of its motion, like a door
    with a safety edge. ``a`` is the closed position, ``b`` the open one.
    """

    half_w: float
    half_h: float
    a: tuple[float, float]
    b: tuple[float, float]
    speed: float
    closed_s: float
    open_s: float
    phase_s: float = 0.0
    length: float = field(init=False, repr=False, compare=False)
    unit: tuple[float, float] = field(init=False, repr=False, compare=False)
    period: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        length = float(math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1]))
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "unit", ((self.b[0] - self.a[0]) / length, (self.b[1] - self.a[1]) / length))
        object.__setattr__(self, "period", self.closed_s + self.open_s + 2.0 * length / self.speed)

    def state(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) at schedule time t."""
        travel = self.length / self.speed
        u = (self.phase_s + t) % self.period
        ux, uy = self.unit
        if u < self.closed_s:
            return (self.a[0], self.a[1], 0.0, 0.0)
        u -= self.closed_s
        if u < travel:
            s = self.speed * u
            return (self.a[0] + ux * s, self.a[1] + uy * s, self.speed * ux, self.speed * uy)
        u -= travel
        if u < self.open_s:
            return (self.b[0], self.b[1], 0.0, 0.0)
        s = self.length - self.speed * (u - self.open_s)
        return (self.a[0] + ux * s, self.a[1] + uy * s, -self.speed * ux, -self.speed * uy)

    def position(self, t: float) -> tuple[float, float]:
        x, y, _, _ = self.state(t)
        return (x, y)

    def velocity(self, t: float) -> tuple[float, float]:
        _, _, vx, vy = self.state(t)
        return (vx, vy)

    @property
    def closed_rect(self) -> Rect:
        """Where the barrier stands when the passage is blocked."""
        return Rect(self.a[0] - self.half_w, self.a[1] - self.half_h, self.a[0] + self.half_w, self.a[1] + self.half_h)

    def is_closed(self, t: float) -> bool:
        """Blocked: the barrier still overlaps the passage by more than half its width."""
        x, y = self.position(t)
        return math.hypot(x - self.a[0], y - self.a[1]) < 0.5 * self.length
