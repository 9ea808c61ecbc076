"""pymunk space for a world: static walls and debris, kinematic patrolling obstacles, the rover.

All static geometry is zero-radius segments, exactly the segments the fast LIDAR intersects, so
the pymunk reference ray cast and the vectorised one see the same world. Moving obstacles are
kinematic boxes that follow their schedule and pause while the rover is in their way, like a
patrol robot with a bumper: a kinematic body would otherwise shove the rover along the
hallway, which no real cart does.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from sim.rover import DriveLimits, Rover, _cp
from sim.worlds.world import World

SUBSTEP_S = 0.025  # physics step; 2.5 cm of travel at full speed, a tenth of the body width
OBSTACLE_STANDOFF_M = 0.05  # a patrolling box stops this far short of the rover


def substep_plan(duration: float) -> tuple[int, float]:
    """(substeps, h) of a control period: as many equal substeps of at most ``SUBSTEP_S``."""
    substeps = max(1, math.ceil(duration / SUBSTEP_S - 1e-9))
    return substeps, duration / substeps


def _would_touch(bb: pymunk.BB, x: float, y: float, half_w: float, half_h: float) -> bool:
    """Does the box centred at (x, y) overlap the rover's bounding box?"""
    return bb.left < x + half_w and bb.right > x - half_w and bb.bottom < y + half_h and bb.top > y - half_h


class WorldPhysics:
    """Owns the pymunk space and advances it; obstacle motion is imposed from the world's schedule."""

    def __init__(self, world: World, limits: DriveLimits | None = None,
                 pose: tuple[float, float, float] | None = None) -> None:
        self.world = world
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0
        self.time = 0.0
        static = self.space.static_body
        self.static_shapes = []
        for ax, ay, bx, by in world.static_segments():
            seg = pymunk.Segment(static, (float(ax), float(ay)), (float(bx), float(by)), 0.0)
            seg.friction = 0.3
            seg.elasticity = 0.0
            self.static_shapes.append(seg)
        self.space.add(*self.static_shapes)
        self.obstacle_bodies: list[pymunk.Body] = []
        for obstacle in world.obstacles:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = obstacle.position(0.0)
            body.velocity = obstacle.velocity(0.0)
            shape = pymunk.Poly.create_box(body, (2 * obstacle.half_w, 2 * obstacle.half_h))
            shape.friction = 0.3
            self.space.add(body, shape)
            self.obstacle_bodies.append(body)
        self.rover = Rover(self.space, pose if pose is not None else world.start, limits)
        self._obstacle_pairs = list(zip(world.obstacles, self.obstacle_bodies, strict=True))
        # each obstacle runs on its own schedule clock, which stops while it waits for the rover
        self.obstacle_clocks = [0.0] * len(world.obstacles)
        self._boxes: np.ndarray | None = None
        # per obstacle [t, state(t)] of the last schedule time asked: a substep asks for the state
        # at clock + h, and the next substep for the state at its clock, the same t (the schedule
        # is a pure function of t), so each substep computes one state instead of two
        self._last_state: list[list] = [[None, None] for _ in world.obstacles]
        # chipmunk handles for the hot loop (the calls pymunk's properties make); None: properties
        fast = _cp is not None and self.rover._cbody is not None
        self._cbodies = [getattr(b, "_body", None) for b in self.obstacle_bodies] if fast else None
        self._rover_cshape = getattr(self.rover.shape, "_shape", None) if fast else None
        if self._cbodies is not None and (self._rover_cshape is None or None in self._cbodies):
            self._cbodies = None

    def step(self, action: np.ndarray, duration: float) -> float:
        """Advance ``duration`` seconds under one action; returns the distance travelled.

        The distance is the displacement over the control period: equal to the path length in
        straight runs, and within 0.1 % of it on the tightest turns the drive allows.
        """
        substeps, h = substep_plan(duration)
        self.rover.command(action, h)
        if self._cbodies is None:
            return self._step_properties(h, substeps)
        cp = _cp
        rover_cbody = self.rover._cbody
        start = cp.cpBodyGetPosition(rover_cbody)
        x0, y0 = start.x, start.y
        pairs = self._obstacle_pairs
        space_step = self.space.step
        for _ in range(substeps):
            if pairs:
                self.move_obstacles(h)
            space_step(h)
            self.time += h
        end = cp.cpBodyGetPosition(rover_cbody)
        self._boxes = None
        return math.hypot(end.x - x0, end.y - y0)

    def move_obstacles(self, h: float) -> None:
        """One substep of obstacle motion (chipmunk handles), before ``space.step(h)``.

        A method of its own so that the batched engine (``sim.batch``) moves obstacles with
        exactly this code while it steps the spaces natively.
        """
        cp = _cp
        cbodies = self._cbodies
        clocks = self.obstacle_clocks
        last = self._last_state
        standoff = OBSTACLE_STANDOFF_M
        bb = cp.cpShapeGetBB(self._rover_cshape)
        left, bottom, right, top = bb.l, bb.b, bb.r, bb.t
        for k, (obstacle, _body) in enumerate(self._obstacle_pairs):
            t0 = clocks[k]
            t1 = t0 + h
            memo = last[k]
            x, y, vx, vy = state1 = memo[1] if memo[0] == t1 else obstacle.state(t1)
            half_w = obstacle.half_w + standoff
            half_h = obstacle.half_h + standoff
            cbody = cbodies[k]
            # _would_touch, inlined: does the box at its next position overlap the rover's bb?
            if left < x + half_w and right > x - half_w and bottom < y + half_h and top > y - half_h:
                # a patrol robot with a bumper: it waits while the rover is in its way
                cp.cpBodySetVelocity(cbody, (0.0, 0.0))
                memo[0], memo[1] = t1, state1
                continue
            px, py, _, _ = memo[1] if memo[0] == t0 else obstacle.state(t0)
            memo[0], memo[1] = t1, state1
            cp.cpBodySetPosition(cbody, (px, py))
            cp.cpBodySetVelocity(cbody, (vx, vy))
            clocks[k] = t1

    def _step_properties(self, h: float, substeps: int) -> float:
        """``step`` through pymunk's public properties (a pymunk without its cffi ``lib``)."""
        body = self.rover.body
        x0, y0 = body.position
        pairs = self._obstacle_pairs
        clocks = self.obstacle_clocks
        rover_shape = self.rover.shape
        for _ in range(substeps):
            if pairs:
                rover_bb = rover_shape.bb
            for k, (obstacle, ob_body) in enumerate(pairs):
                x, y, vx, vy = obstacle.state(clocks[k] + h)
                if _would_touch(rover_bb, x, y, obstacle.half_w + OBSTACLE_STANDOFF_M,
                                obstacle.half_h + OBSTACLE_STANDOFF_M):
                    # a patrol robot with a bumper: it waits while the rover is in its way
                    ob_body.velocity = (0.0, 0.0)
                    continue
                px, py, _, _ = obstacle.state(clocks[k])
                ob_body.position = (px, py)
                ob_body.velocity = (vx, vy)
                clocks[k] += h
            self.space.step(h)
            self.time += h
        x1, y1 = body.position
        self._boxes = None
        return math.hypot(x1 - x0, y1 - y0)

    def obstacle_boxes(self) -> np.ndarray:
        """Current (cx, cy, half_w, half_h) of every moving obstacle, as pymunk has them."""
        if self._boxes is None:
            cbodies = self._cbodies
            if cbodies is None or not cbodies:
                out = np.empty((len(self.obstacle_bodies), 4))
                for k, (obstacle, body) in enumerate(self._obstacle_pairs):
                    x, y = body.position
                    out[k] = (x, y, obstacle.half_w, obstacle.half_h)
            else:  # the same float64 values, one array construction instead of a row at a time
                rows = []
                for (obstacle, _body), cbody in zip(self._obstacle_pairs, cbodies, strict=True):
                    p = _cp.cpBodyGetPosition(cbody)
                    rows.append((p.x, p.y, obstacle.half_w, obstacle.half_h))
                out = np.array(rows, dtype=np.float64)
            self._boxes = out
        return self._boxes
