"""Differential-drive rover: a 0.5 m x 0.3 m pymunk body driven as a unicycle.

Why velocity control instead of wheel forces: the research's controllers output (v, omega)
set-points and the rover's motor controllers track them, so the body follows the unicycle
model exactly in free space (tested against the analytic solution). Contacts still come from
pymunk: the commanded velocity is written inside pymunk's velocity update, i.e. *before* the
contact solver runs, so walls stop the rover instead of being tunnelled through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymunk

try:  # pymunk's own cffi bindings: the calls its property setters make, without two Python layers
    from pymunk._chipmunk import lib as _cp
except ImportError:  # pragma: no cover - a pymunk without them: the public properties are used
    _cp = None

ROVER_LENGTH_M = 0.5
ROVER_WIDTH_M = 0.3
ROVER_MASS_KG = 12.0

ROVER_COLLISION_TYPE = 1
ROVER_CATEGORY = 0b10
# what the LIDAR and other rover-mounted queries may hit: everything except the rover itself
SENSOR_FILTER = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ ROVER_CATEGORY)

SEVERE_IMPACT_SPEED = 0.5  # m/s along the contact normal: a hit at half speed or more ends an episode


@dataclass(frozen=True)
class DriveLimits:
    """Scaling of the normalised action (v, omega) in [-1, 1] to physical set-points."""

    v_max: float = 1.0
    omega_max_deg: float = 90.0
    allow_reverse: bool = False

    def scale(self, action: np.ndarray) -> tuple[float, float]:
        """(v in m/s, omega in rad/s) for a normalised action; out-of-range values are clipped."""
        a0, a1 = np.asarray(action, dtype=np.float64).reshape(2).tolist()  # Python floats, same values
        a0 = a0 if math.isfinite(a0) else 0.0  # a NaN set-point would poison the physics
        a1 = a1 if math.isfinite(a1) else 0.0
        a0 = min(max(a0, 0.0 if not self.allow_reverse else -1.0), 1.0)
        a1 = min(max(a1, -1.0), 1.0)
        return a0 * self.v_max, a1 * math.radians(self.omega_max_deg)


@dataclass
class CollisionMonitor:
    """Turns pymunk contact callbacks into collision events with an impact speed.

    A collision is a contact that begins while the rover touches nothing else, or any contact
    whose normal impact speed is severe; scraping along from one wall segment to the next is
    one collision, not many.
    """

    touching: int = 0
    events: list[float] = field(default_factory=list)

    def begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        body_a, body_b = arbiter.bodies
        rel = body_a.velocity - body_b.velocity
        speed = abs(rel.dot(arbiter.normal))
        if self.touching == 0 or speed >= SEVERE_IMPACT_SPEED:
            self.events.append(float(speed))
        self.touching += 1

    def separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.touching = max(0, self.touching - 1)

    def drain(self) -> list[float]:
        events, self.events = self.events, []
        return events


class Rover:
    """The rover body in a space, with its (v, omega) set-point and collision monitor."""

    def __init__(self, space: pymunk.Space, pose: tuple[float, float, float],
                 limits: DriveLimits | None = None) -> None:
        self.limits = limits or DriveLimits()
        moment = pymunk.moment_for_box(ROVER_MASS_KG, (ROVER_LENGTH_M, ROVER_WIDTH_M))
        self.body = pymunk.Body(ROVER_MASS_KG, moment)
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.shape = pymunk.Poly.create_box(self.body, (ROVER_LENGTH_M, ROVER_WIDTH_M))
        self.shape.collision_type = ROVER_COLLISION_TYPE
        self.shape.filter = pymunk.ShapeFilter(categories=ROVER_CATEGORY)
        self.shape.friction = 0.3
        self.shape.elasticity = 0.0
        self.v = 0.0
        self.omega = 0.0
        # the chipmunk body behind ``self.body``: the hot paths (velocity callback every substep,
        # pose) call the same chipmunk functions as pymunk's properties, directly (None: properties)
        self._cbody = getattr(self.body, "_body", None) if _cp is not None else None
        self._chord_key: tuple[float, float, float] | None = None  # (v, omega, dt) of _chord_speed
        self._chord_speed = (0.0, 0.0)
        self.body.velocity_func = self._velocity_update
        space.add(self.body, self.shape)
        self.monitor = CollisionMonitor()
        space.on_collision(ROVER_COLLISION_TYPE, None, begin=self.monitor.begin,
                           separate=self.monitor.separate)

    def _chord_velocity(self, angle: float, dt: float) -> tuple[float, float]:
        """Velocity whose straight step over ``dt`` lands exactly on the unicycle's arc.

        The exact arc over dt is a chord of length v*dt*sinc(omega*dt/2) in the direction
        angle + omega*dt/2, so stepping positions with this velocity reproduces the analytic
        unicycle (up to rounding) at every substep, not just in straight runs and turns.
        """
        v, omega = self.v, self.omega
        key = self._chord_key
        # half and speed are the same every substep of a control period: computed once. The key
        # holds the very float objects v and omega (identity, so -0.0 never passes for 0.0) and
        # a positive dt (equal positive floats have equal bits)
        if key is None or key[0] is not v or key[1] is not omega or key[2] != dt or not dt > 0.0:
            half = 0.5 * omega * dt
            self._chord_speed = (half, v * (math.sin(half) / half if half != 0.0 else 1.0))
            self._chord_key = (v, omega, dt)
        half, speed = self._chord_speed
        mid = angle + half
        return (speed * math.cos(mid), speed * math.sin(mid))

    def _velocity_update(self, body: pymunk.Body, gravity: object, damping: float, dt: float) -> None:
        """pymunk's velocity step: impose the set-point, then let the contact solver correct it."""
        cbody = self._cbody
        if cbody is None:
            body.velocity = self._chord_velocity(body.angle, dt)
            body.angular_velocity = self.omega
            return
        _cp.cpBodySetVelocity(cbody, self._chord_velocity(_cp.cpBodyGetAngle(cbody), dt))
        _cp.cpBodySetAngularVelocity(cbody, self.omega)

    def command(self, action: np.ndarray, substep: float) -> None:
        """Take a normalised action as the set-point for the next control period."""
        self.v, self.omega = self.limits.scale(action)
        if self.monitor.touching == 0:
            # free space: apply the set-point now, so the motion follows the unicycle exactly;
            # in contact, the solver-corrected velocity must not be overwritten
            cbody = self._cbody
            if cbody is None:
                self.body.velocity = self._chord_velocity(self.body.angle, substep)
                self.body.angular_velocity = self.omega
            else:
                _cp.cpBodySetVelocity(cbody, self._chord_velocity(_cp.cpBodyGetAngle(cbody), substep))
                _cp.cpBodySetAngularVelocity(cbody, self.omega)

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, heading) as pymunk has them now (Python floats)."""
        cbody = self._cbody
        if cbody is None:
            x, y = self.body.position
            return (float(x), float(y), float(self.body.angle))
        p = _cp.cpBodyGetPosition(cbody)
        return (p.x, p.y, _cp.cpBodyGetAngle(cbody))
