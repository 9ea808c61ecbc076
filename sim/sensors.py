"""The non-LIDAR sensors and the assembly of one observation vector in layout order.

Nothing here reveals the rover's global position: the compass gives heading only, the goal
inputs are relative (left/right beacons or a rover-frame vector), the hazard detector reads a
local heat level, and the opt-in on-board home vector is the rover's own dead reckoning, with
its errors (``DeadReckoning``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim.layout import HOME_VECTOR_SCALE_M, ODOMETRY_DRIFT_SD_DEG_S, ODOMETRY_SCALE_SD, SensorLayout
from sim.lidar import FastLidar, sector_index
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


def pool_beacons(lit: np.ndarray) -> np.ndarray:
    """Per-target (left, right) pairs -> one pair: lit on a side when any target is lit there."""
    if lit.size == 0:
        return np.zeros(2)
    return np.array([lit[0::2].max(), lit[1::2].max()])


def beacons(x: float, y: float, theta: float, targets: list[Rect], visited: np.ndarray,
            radius: float = BEACON_RADIUS_M) -> np.ndarray:
    """For each target: (left, right) in {0, 1}, lit when the unvisited target is within ``radius``.

    The bearing is to the nearest point of the target zone; straight ahead lights both.
    """
    out = np.zeros(2 * len(targets))
    c = s = 0.0
    # (runs every step: the visited flags as Python bools once, the closest point inlined,
    # cos/sin only once a target is in range -- the same values as before)
    flags = visited.tolist() if isinstance(visited, np.ndarray) else visited
    r2 = radius * radius
    trig = False
    for i, zone in enumerate(targets):
        if flags[i]:
            continue
        dx = min(max(x, zone.x0), zone.x1) - x  # _closest_point(zone, x, y) - (x, y)
        dy = min(max(y, zone.y0), zone.y1) - y
        if dx * dx + dy * dy > r2:
            continue
        if not trig:
            c, s = math.cos(theta), math.sin(theta)
            trig = True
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


# The dead reckoning's random stream: a SeedSequence of this tag and the episode seed, never the
# env's np_random, so that switching the home vector on changes nothing else in an episode.
ODOMETRY_STREAM = 0x0D0_4E7E
ODOMETRY_CLIP_SD = 3.0  # the per-episode errors are clipped at three standard deviations


def odometry_errors(seed: int) -> tuple[float, float]:
    """(scale error, heading drift in rad/s) of the episode with this seed: deterministic, and
    independent of every other random draw of the episode."""
    rng = np.random.default_rng(np.random.SeedSequence([ODOMETRY_STREAM, int(seed) % 2**64]))
    draws = rng.standard_normal(2)
    scale = min(max(float(draws[0]), -ODOMETRY_CLIP_SD), ODOMETRY_CLIP_SD) * ODOMETRY_SCALE_SD
    drift = min(max(float(draws[1]), -ODOMETRY_CLIP_SD), ODOMETRY_CLIP_SD) * math.radians(ODOMETRY_DRIFT_SD_DEG_S)
    return scale, drift


class DeadReckoning:
    """The rover's own estimate of where it started, integrated from its measured motion.

    The model (docs/contracts.md, "On-board inputs"): each control step the rover measures its
    displacement (the true one: wheel odometry fused with the compass, contacts included), and
    integrates it with two per-episode errors drawn by ``odometry_errors`` from the episode seed:

    * an odometer scale error ``e``: every displacement counts ``1 + e`` times its length;
    * a heading drift ``w`` (rad/s): the displacement of the step ending at time ``t`` is
      integrated in a frame turned by ``b = w t`` (a gyro bias growing with time).

    So the estimate ``p`` (in the odometry frame, start = origin) gains ``(1 + e) R(b) d`` per
    step, and the home vector is ``-p`` in the frame of the believed heading ``theta + b``: a
    constant heading offset would cancel, only the drift over the episode misleads, and the
    error grows with the distance driven and the time taken, as a real rover's does.
    ``errors`` overrides the draw (``(0.0, 0.0)``: exact dead reckoning).
    """

    def __init__(self, seed: int, x: float, y: float, errors: tuple[float, float] | None = None) -> None:
        self.scale_error, self.drift = odometry_errors(seed) if errors is None else errors
        self.gain = 1.0 + self.scale_error
        self.px = self.py = 0.0
        self.bias = 0.0
        self._x, self._y = x, y

    def advance(self, x: float, y: float, t: float) -> None:
        """One control step ended at pose (x, y) and simulated time ``t``."""
        dx, dy = x - self._x, y - self._y
        self._x, self._y = x, y
        self.bias = b = self.drift * t
        c, s = math.cos(b), math.sin(b)
        self.px += self.gain * (c * dx - s * dy)
        self.py += self.gain * (s * dx + c * dy)

    def home_vector(self, theta: float) -> tuple[float, float]:
        """(forward, left) of the start over 10 m in the believed rover frame, norm capped at 1."""
        return goal_vector(self.px, self.py, theta + self.bias, (0.0, 0.0), HOME_VECTOR_SCALE_M)


def hazard_level(x: float, y: float, hazards: list[Rect], falloff: float = HEAT_FALLOFF_M) -> float:
    """1 inside a fire zone, fading linearly to 0 at ``falloff`` metres outside the nearest one."""
    level = 0.0
    for zone in hazards:
        level = max(level, 1.0 - zone.distance(x, y) / falloff)
    return max(0.0, min(1.0, level))


class SensorSuite:
    """Everything the rover senses, concatenated in the layout's order.

    ``used_inputs`` (indices into the observation, e.g. ``codegen``'s pruned ``used_inputs``)
    lets a controller that reads only some LIDAR inputs pay only for those rays: observation
    entries that are used are bit-identical to a full observation; unused LIDAR entries read
    "nothing in range" (1.0 as a range, 0.0 as a proximity). None (the default) computes everything.
    """

    # (x, y, theta, rays_needed, ranges) of a scan cast ahead by the batched engine, or None
    # (a class default too, so a suite unpickled from before the attribute existed has it)
    prescan: tuple | None = None
    # (ranges, visited flags, observation) assembled ahead by the batched engine, or None
    preobs: tuple | None = None

    def __init__(self, layout: SensorLayout, world: World, used_inputs: Sequence[int] | None = None) -> None:
        self.layout = layout
        self.world = world
        self.lidar = FastLidar(world.static_segments(), layout.lidar_rays, layout.lidar_range_m)
        if layout.lidar_sectors is not None:
            self._order, self._bounds = sector_index(layout.lidar_rays, layout.lidar_sectors)
        self.last_ranges: np.ndarray | None = None
        # (x, y, theta, rays_needed, ranges) of a scan cast ahead by the batched engine, or None
        self.prescan: tuple | None = None
        self.rays_needed = None if used_inputs is None else rays_for_inputs(layout, used_inputs)
        self._lidar_width = layout.lidar_rays if layout.lidar_sectors is None else layout.lidar_sectors

    def lidar_ranges(self, physics: WorldPhysics) -> np.ndarray:
        """Raw ranges in metres for every ray (moving obstacles where pymunk has them now)."""
        x, y, theta = physics.rover.pose
        return self._scan(physics, x, y, theta, None)

    def _scan(self, physics: WorldPhysics, x: float, y: float, theta: float,
              rays_needed: np.ndarray | None) -> np.ndarray:
        pre = self.prescan
        if pre is not None:
            # the batched engine (``sim.batch``) casts every rover's scan in one native call and
            # leaves each here; it is used only for the very pose and rays it was cast for
            self.prescan = None
            if pre[0] == x and pre[1] == y and pre[2] == theta and pre[3] is rays_needed:
                return pre[4]
        # the boxes go to the caster as boxes: same ranges as box_segments(...), fewer numpy calls
        boxes = physics.obstacle_boxes() if physics.obstacle_bodies else None
        return self.lidar.scan(x, y, theta, rays_needed=rays_needed, dynamic_boxes=boxes)

    def observe(self, physics: WorldPhysics, visited: np.ndarray) -> np.ndarray:
        layout = self.layout
        x, y, theta = physics.rover.pose
        raw = self._scan(physics, x, y, theta, self.rays_needed)
        self.last_ranges = raw  # kept for privileged users (the heuristic): no second scan
        pre = self.preobs
        if pre is not None:
            # the batched engine (``sim.batch``) assembles every rover's observation in one native
            # call from the very scan above and these visited flags: used only if both match
            self.preobs = None
            if pre[0] is raw and pre[1] == visited.tolist():
                return pre[2]
        # written into one fresh array (callers keep observations): lidar, compass, goal, hazard.
        # Its length is that of those parts, not ``layout.width``: an env may add inputs of its
        # own (the indoor env inserts zero tilt inputs for tilt layouts).
        k = self._lidar_width
        if layout.goal_mode == "beacons":
            goal: np.ndarray | tuple[float, float] = beacons(x, y, theta, self.world.targets, visited)
            if layout.pooled_beacons:
                goal = pool_beacons(goal)
        else:
            goal = goal_vector(x, y, theta, next_goal(x, y, self.world, visited))
        width = len(goal)
        obs = np.empty(k + 3 + width)
        if layout.lidar_sectors is not None:
            layout.encode_lidar(np.minimum.reduceat(raw[self._order], self._bounds), out=obs[:k])
        else:
            layout.encode_lidar(raw, out=obs[:k])  # ranges are in [0, range_m]: no clipping
        obs[k] = math.sin(theta)
        obs[k + 1] = math.cos(theta)
        obs[k + 2:k + 2 + width] = goal
        obs[-1] = hazard_level(x, y, self.world.hazards)
        return obs


class OnboardSensorSuite(SensorSuite):
    """The suite of a layout with on-board inputs: the exteroceptive sensors plus the rover's own
    computer (dead reckoning, mission clock, mission progress), appended after ``hazard``.

    Why a type of its own: the plain suite has no per-episode state, this one carries the odometer
    (``DeadReckoning``), and the batched engine (``sim.batch``) has to know which rovers carry it:
    it appends these inputs itself (the odometer in its lean-mode kernel block, written back on
    sync), bit for bit as ``_onboard_inputs`` here (``tests/sim/test_sim_batch.py``).
    """

    odometry: DeadReckoning | None = None

    def start_episode(self, seed: int, x: float, y: float) -> None:
        """A new episode from pose (x, y): the odometer starts at the origin with the episode's errors."""
        self.odometry = DeadReckoning(seed, x, y) if self.layout.home_vector else None

    def advance(self, x: float, y: float, t: float) -> None:
        """A control step ended at (x, y), simulated time ``t``."""
        if self.odometry is not None:
            self.odometry.advance(x, y, t)

    def onboard_inputs(self, theta: float, clock: float, left: float) -> np.ndarray:
        """The on-board inputs in layout order: home_dx, home_dy, mission_clock, targets_left (those present)."""
        layout = self.layout
        out: list[float] = []
        if layout.home_vector:
            out.extend(self.odometry.home_vector(theta))
        if layout.mission_clock:
            out.append(min(max(clock, 0.0), 1.0))
        if layout.targets_left:
            out.append(min(max(left, 0.0), 1.0))
        return np.array(out)


def make_suite(layout: SensorLayout, world: World) -> SensorSuite:
    """The suite a layout needs: ``OnboardSensorSuite`` when it has on-board inputs, else the plain one."""
    return OnboardSensorSuite(layout, world) if layout.onboard_width else SensorSuite(layout, world)


def rays_for_inputs(layout: SensorLayout, used_inputs: Sequence[int]) -> np.ndarray:
    """Boolean mask of the LIDAR rays that the observation entries ``used_inputs`` depend on.

    A ray input needs its ray; a sector input needs every ray of its sector (it is their minimum).
    """
    used = np.asarray(sorted({int(i) for i in used_inputs}), dtype=np.intp)
    mask = np.zeros(layout.lidar_rays, dtype=bool)
    if layout.lidar_sectors is None:
        mask[used[used < layout.lidar_rays]] = True
        return mask
    order, bounds = sector_index(layout.lidar_rays, layout.lidar_sectors)
    ends = np.append(bounds[1:], layout.lidar_rays)
    for sector in used[used < layout.lidar_sectors]:
        mask[order[bounds[sector]:ends[sector]]] = True
    return mask
