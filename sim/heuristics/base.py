"""Sensor-only rule-based baselines: the research's comparison row for the NEAT champions.

The planners of ``sim.heuristic*`` read the floor plan, plan paths on a grid and know the patrol
schedule: a privileged upper bound, not the research's heuristics. The controllers here see
**only the observation vector the NEAT network gets**, decoded by input name with the env's
``SensorLayout`` (LIDAR sectors or rays, compass, target beacons or the goal vector, tilt,
hazard), plus memory they build themselves:

* dead reckoning: the compass heading integrated with the speed they commanded, scaled by the
  drive's slope response (from the tilt inputs; ``sim.worlds.features.slope_traction`` is the
  rover's calibration, not the map) and zeroed when the LIDAR proves the rover stood still;
* a short-memory free-space map in the odometry frame: a sector reports the *minimum* range over
  its wedge, so the whole wedge is free up to that range; wedges carved over the last seconds
  show a 1.4 m doorway through 22.5 degree sectors, which one scan cannot;
* a breadcrumb trail (cells driven through): the way back out of a room, or home indoors, is a
  breadth-first path over ground known to be passable;
* target bearings from the beacons: a beacon's left/right bit flips when the heading crosses the
  bearing, so the compass heading at a flip *is* the bearing. A beacon that goes dark while the
  rover was closing in on it was visited (it cannot leave the 5 m range while getting closer);
  one that goes dark otherwise is remembered, position estimated, and revisited later;
* timers: their own mission clock (steps x control period), patience per waypoint.

From the env they take only what a controller is configured with before it starts: the sensor
layout, the control period, the drive limits and the mission time limit, read once in
``__init__``. No reference to the env is kept, so they cannot read the world, the pose or the
visit flags even by accident (``tests/sim/test_sim_reactive_baselines.py`` runs them on an env
stand-in that has nothing else).

Shared behaviour (``ReactiveBaseline``):

* local navigation: among 72 headings, those whose swept corridor (the body's width, preferably
  with a margin) the free-space map shows free for a look-ahead distance, the one closest to the
  goal bearing (with hysteresis); speed falls with the free distance ahead, never meeting
  anything at 0.5 m/s (a severe impact ends the episode);
* bug-style boundary following when that stalls: keep a wall on one side at a set distance
  (left/right-hand rule) until the goal is closer than where following began and its direction
  is free, or the obstacle has been gone round (then the other side next time); the side flips,
  with a doubled time limit, when it takes too long;
* turning back on an arc or as a three-point turn, never on the spot: turning on the spot and
  driving back nets no displacement, and the env ends an episode that moves under 0.5 m in 5 s;
  a stagnation guard drives out a metre when the last seconds came close to that;
* a hazard rule: the level falls off linearly over 3 m outside a fire or plume, so its gradient,
  fitted over the last metres driven, points at the hazard; above a threshold the wanted heading
  is turned to slide along the level's contour (away from it when very close).

Scenario logic:

* ``ReactiveRoomSearch`` (indoor): drive the hallway, centred, away from the exit; at an opening
  on a side where a target is lit, turn towards it until the beacon flips and go in only if that
  bearing points through the opening; once the target is visited, back along the breadcrumbs to
  the hallway; turn back at the hallway's end; at the same dead end a second time with targets
  still missing, follow walls through the rooms to get round it (debris can close the hallway;
  side doors between rooms keep the floor solvable); home along the breadcrumbs after all five.
  With ``goal_mode="vector"`` the same routine, the goal's bearing read from the vector.
* ``ReactiveSpiralSearch`` (rescue): outward concentric square rings round the base in the
  odometry frame, from 24 m half-side (no survivor is within 25 m of the base), lanes 12 m apart
  (twice the beacon range plus a survivor's size), diverting to a survivor whose beacon lights;
  sweep points given up against something far out mark the area's edge; home (towards the
  odometry origin) after three, or four when time allows; with fewer than three it searches to
  the end. With the goal vector it goes greedily where the vector points instead of sweeping.
* ``ReactiveCheckpointSearch`` (inspection): greedy to the nearest checkpoint bearing: the goal
  vector points at the nearest unvisited checkpoint, then home; Bug2 round equipment, fences and
  shut gates, with the distance closed on a saturated (bearing-only) goal integrated from its own
  motion. A beacon layout gives no bearing beyond 5 m: it sweeps like the rescue
  controller, then heads home by dead reckoning.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from sim.layout import TILT_FULL_SCALE_DEG, SensorLayout, coerce_layout
from sim.lidar import sector_index
from sim.sensors import BEACON_RADIUS_M, GOAL_VECTOR_SCALE_M, HEAT_FALLOFF_M
from sim.spiral import square_spiral
from sim.worlds.features import slope_traction

TWO_PI = 2.0 * math.pi
RAY_POOL_SECTORS = 72  # a full-ray layout is pooled to 5 degree sectors (min range)
DIRECTIONS = np.radians(np.arange(-180.0, 180.0, 5.0))  # candidate headings, world frame
STEP_RAD = math.radians(5.0)
STALL_S = 7.0  # no 0.5 m of progress towards the goal in this long: follow the boundary
FOLLOW_LIMIT_S = 25.0  # first boundary-following leg; doubled on every side flip
STAGNATION_GUARD_S = 3.0  # under 0.6 m moved in this long: drive out (the env ends at 0.5 m / 5 s) ...
STAGNATION_WINDOW_S = 4.2  # ... or under STAGNATION_WINDOW_M in this long (loops, U-turns): the env
STAGNATION_WINDOW_M = 0.95  # looks 5 s back, so this leaves 0.8 s to drive out of the 0.5 m disc
BREADCRUMB_CELL_M = 0.5
MAP_RES_M = 0.1
MAP_CARVE_M = 4.0  # carving radius (the toroidal window is 4x as wide: stale cells are forgotten before aliasing)
MAP_MEMORY_S = 3.0
WALL_LOST_RADIUS_M = 1.0
WALL_LOST_GIVE_UP_S = 4.0  # boundary following in open ground with no boundary for this long: stop


def wrap(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def _wrap_array(angles: np.ndarray) -> np.ndarray:
    return (angles + math.pi) % TWO_PI - math.pi


def _dir_index(angle: float) -> int:
    return int(round((wrap(angle) + math.pi) / STEP_RAD)) % len(DIRECTIONS)


class ObservationDecoder:
    """Reads an observation by the layout's input names: nothing but the vector itself."""

    def __init__(self, layout: SensorLayout) -> None:
        self.layout = layout
        index = {name: i for i, name in enumerate(layout.names)}
        self.lidar_width = layout.lidar_width
        self.range_m = float(layout.lidar_range_m)
        if layout.lidar_sectors is None:
            self.sectors = RAY_POOL_SECTORS
            self._order, self._bounds = sector_index(layout.lidar_rays, RAY_POOL_SECTORS)
        else:
            self.sectors = int(layout.lidar_sectors)
            self._order = self._bounds = None
        self.width = TWO_PI / self.sectors
        self.half = 0.5 * self.width
        self.angles = _wrap_array(np.arange(self.sectors) * self.width)
        self.i_sin, self.i_cos = index["heading_sin"], index["heading_cos"]
        self.i_hazard = index["hazard"]
        self.i_pitch = index.get("tilt_pitch")
        self.i_roll = index.get("tilt_roll")
        self.beacons: np.ndarray | None = None
        self.goal: tuple[int, int] | None = None
        if layout.pooled_beacons:  # its one pair cannot tell the targets apart, which the tracker needs
            raise ValueError(f"layout {layout.name!r} pools its beacons; the reactive heuristics track each "
                             "target by its own pair: run them on sim.layout.per_target_twin(layout)")
        if layout.goal_mode == "beacons":
            self.beacons = np.array([[index[f"target{i}_left"], index[f"target{i}_right"]]
                                     for i in range(layout.num_targets)], dtype=np.intp)
        else:
            self.goal = (index["goal_dx"], index["goal_dy"])

    def ranges(self, obs: np.ndarray) -> np.ndarray:
        """Sector ranges in metres (a ray layout pooled to ``RAY_POOL_SECTORS`` sectors)."""
        lidar = self.layout.decode_lidar(obs[: self.lidar_width])
        if self._order is None:
            return lidar.astype(np.float64, copy=True)
        return np.minimum.reduceat(lidar[self._order], self._bounds)

    def heading(self, obs: np.ndarray) -> float:
        return math.atan2(float(obs[self.i_sin]), float(obs[self.i_cos]))

    def slope_speed_scale(self, obs: np.ndarray) -> float:
        """The drive's known response to the slope under it (tilt inputs; 1 without them)."""
        if self.i_pitch is None:
            return 1.0
        full = math.radians(TILT_FULL_SCALE_DEG)
        along = math.tan(float(obs[self.i_pitch]) * full)
        across = math.tan(float(obs[self.i_roll]) * full)
        return slope_traction(along, across)


class DeadReckoning:
    """Pose in the odometry frame (origin = where the episode started, axes = the compass's)."""

    def __init__(self) -> None:
        self.x = self.y = 0.0
        self.heading = 0.0
        self.travelled = 0.0

    def start(self, heading: float) -> None:
        self.x = self.y = 0.0
        self.heading = heading
        self.travelled = 0.0

    def advance(self, heading: float, distance: float) -> None:
        """Move ``distance`` along the chord between the last heading and ``heading``."""
        mid = self.heading + 0.5 * wrap(heading - self.heading)
        self.x += distance * math.cos(mid)
        self.y += distance * math.sin(mid)
        self.heading = heading
        self.travelled += abs(distance)


class Breadcrumbs:
    """Cells the rover has driven through; the shortest way back over them (8-connected BFS)."""

    def __init__(self, cell: float = BREADCRUMB_CELL_M) -> None:
        self.cell = cell
        self.cells: set[tuple[int, int]] = set()
        self._last: tuple[int, int] | None = None

    def key(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self.cell), math.floor(y / self.cell))

    def centre(self, key: tuple[int, int]) -> tuple[float, float]:
        return ((key[0] + 0.5) * self.cell, (key[1] + 0.5) * self.cell)

    def add(self, x: float, y: float) -> None:
        k = self.key(x, y)
        if k == self._last:
            return
        if self._last is not None:  # fill a jump so the trail stays connected
            (i0, j0), (i1, j1) = self._last, k
            n = max(abs(i1 - i0), abs(j1 - j0))
            for s in range(1, n):
                self.cells.add((i0 + round((i1 - i0) * s / n), j0 + round((j1 - j0) * s / n)))
        self.cells.add(k)
        self._last = k

    def _nearest(self, x: float, y: float) -> tuple[int, int] | None:
        k = self.key(x, y)
        if k in self.cells:
            return k
        if not self.cells:
            return None
        return min(self.cells, key=lambda c: (c[0] - k[0]) ** 2 + (c[1] - k[1]) ** 2)

    def path(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]]:
        """Cell centres from ``start`` to ``goal`` over the trail (empty if there is no trail)."""
        a, b = self._nearest(*start), self._nearest(*goal)
        if a is None or b is None:
            return []
        parent: dict[tuple[int, int], tuple[int, int] | None] = {a: None}
        queue = deque([a])
        while queue:
            c = queue.popleft()
            if c == b:
                break
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    n = (c[0] + di, c[1] + dj)
                    if (di or dj) and n in self.cells and n not in parent:
                        parent[n] = c
                        queue.append(n)
        if b not in parent:
            return []
        out = []
        node: tuple[int, int] | None = b
        while node is not None:
            out.append(self.centre(node))
            node = parent[node]
        out.reverse()
        return out


class FreeSpaceMap:
    """Short-memory free space around the rover, carved from the LIDAR sectors (odometry frame).

    A toroidal window (four carving radii across) holds, per cell, when it was last proven free
    (-inf: never, or a sector's hit may lie in it now). Each scan frees, in every sector, the
    cells of its wedge closer than the sector's range, and un-frees the thin band at that range
    (whatever the sector saw is somewhere on it: this is how something that moved in shows up).
    A cell counts as free for ``MAP_MEMORY_S`` seconds.
    """

    def __init__(self, sectors: int, range_m: float, radius: float = MAP_CARVE_M) -> None:
        self.sectors = sectors
        self.range_m = range_m
        self.radius = min(float(radius), range_m)
        self.cells = int(math.ceil(4.0 * self.radius / MAP_RES_M))
        self.stamp = np.full((self.cells, self.cells), -np.inf)
        r = int(math.ceil(self.radius / MAP_RES_M)) + 1
        di, dj = np.mgrid[-r:r + 1, -r:r + 1]
        keep = np.hypot(di, dj) * MAP_RES_M <= self.radius + MAP_RES_M
        self._di, self._dj = di[keep], dj[keep]
        self._geometry: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def reset(self) -> None:
        self.stamp.fill(-np.inf)

    def carve(self, x: float, y: float, heading: float, ranges: np.ndarray, t: float) -> None:
        ci, cj = math.floor(x / MAP_RES_M), math.floor(y / MAP_RES_M)
        ii, jj = ci + self._di, cj + self._dj
        px = (ii + 0.5) * MAP_RES_M - x
        py = (jj + 0.5) * MAP_RES_M - y
        dist = np.hypot(px, py)
        width = TWO_PI / self.sectors
        rel = (np.arctan2(py, px) - heading + 0.5 * width) % TWO_PI
        sector = np.minimum((rel / width).astype(np.intp), self.sectors - 1)
        reach = np.minimum(ranges[sector], self.radius + 1.0)
        free = dist < reach - 0.05
        hit = ~free & (dist <= reach + 0.15) & (ranges[sector] < self.range_m - 1e-6)
        n = self.cells
        self.stamp[ii[free] % n, jj[free] % n] = t
        self.stamp[ii[hit] % n, jj[hit] % n] = -np.inf

    @staticmethod
    def _along(length: float) -> np.ndarray:
        """Sample distances along a corridor: every cell to 2 m, every other cell beyond."""
        near = np.arange(MAP_RES_M, min(2.0, length) + 1e-9, MAP_RES_M)
        far = np.arange(near[-1] + 2 * MAP_RES_M, length + 1e-9, 2 * MAP_RES_M)
        return np.concatenate((near, far))

    def _corridors(self, narrow: float, wide: float, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        key = (round(narrow, 3), round(wide, 3), round(length, 3))
        if key not in self._geometry:
            along = self._along(length)
            def across(w: float) -> np.ndarray:
                n = max(1, int(round(w / MAP_RES_M)))
                return np.linspace(-w, w, 2 * n + 1)

            lateral = np.unique(np.concatenate((across(narrow), across(wide))))  # one pass for both widths
            inner = np.abs(lateral) <= narrow + 1e-9
            c, s = np.cos(DIRECTIONS)[:, None, None], np.sin(DIRECTIONS)[:, None, None]
            a, lat = along[None, :, None], lateral[None, None, :]
            self._geometry[key] = ((a * c - lat * s) / MAP_RES_M, (a * s + lat * c) / MAP_RES_M, along, inner)
        return self._geometry[key]

    def free_along(self, x: float, y: float, t: float, direction: float, width: float, length: float) -> float:
        """Free travel along one world ``direction`` for a corridor of half-width ``width``."""
        along = self._along(length)
        lateral = np.linspace(-width, width, max(3, int(round(2 * width / MAP_RES_M)) + 1))
        c, s = math.cos(direction), math.sin(direction)
        ox = along[:, None] * c - lateral[None, :] * s
        oy = along[:, None] * s + lateral[None, :] * c
        i = np.floor((x + ox) / MAP_RES_M).astype(np.intp) % self.cells
        j = np.floor((y + oy) / MAP_RES_M).astype(np.intp) % self.cells
        blocked = ~(self.stamp[i, j] >= t - MAP_MEMORY_S).all(axis=1)
        return float(along[int(np.argmax(blocked))] - MAP_RES_M) if blocked.any() else length

    def free_distances(self, x: float, y: float, t: float, narrow: float, wide: float, length: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Free travel along each of ``DIRECTIONS`` for corridors of half-width ``narrow`` and ``wide``."""
        ox, oy, along, inner = self._corridors(narrow, wide, length)
        i = np.floor(x / MAP_RES_M + ox).astype(np.intp) % self.cells
        j = np.floor(y / MAP_RES_M + oy).astype(np.intp) % self.cells
        free = self.stamp[i, j] >= t - MAP_MEMORY_S
        out = []
        for cols in (inner, slice(None)):
            blocked = ~free[:, :, cols].all(axis=2)
            first = np.argmax(blocked, axis=1)
            out.append(np.where(blocked.any(axis=1), along[first] - MAP_RES_M, length))
        return out[0], out[1]


class TargetTracker:
    """What the beacons have told so far: bearings, estimated positions, inferred visits."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.visited = np.zeros(n, dtype=bool)
        self.lit = np.zeros(n, dtype=bool)
        self.side = np.zeros(n)  # +1 left, -1 right, 0 both (the last lit reading)
        self.bearing = np.zeros(n)  # world bearing estimate while lit
        self.estimate: list[tuple[float, float] | None] = [None] * n  # odometry-frame position
        self.remembered = np.zeros(n, dtype=bool)  # lit once, lost, not visited
        self.first_seen = np.full(n, np.inf)
        self.known = np.zeros(n, dtype=bool)  # a flip has given the bearing since it lit
        self.search_dir = np.zeros(n)  # before that: the world direction to look in (the lit side)

    def update(self, beacons: np.ndarray, x: float, y: float, heading: float, prev_heading: float,
               moving_dir: float | None, t: float) -> list[int]:
        """Digest one reading; returns the targets inferred visited at this step."""
        visits = []
        for i in range(self.n):
            left, right = bool(beacons[i, 0] > 0.5), bool(beacons[i, 1] > 0.5)
            now = left or right
            if self.visited[i] and now:  # it lit again: that visit was an inference error
                self.visited[i] = False
            if self.visited[i]:
                continue
            side = 0.0 if (left and right) else (1.0 if left else -1.0)
            if now and not self.lit[i]:
                self._lit(i, side, x, y, heading, t)
            elif now:
                if side == 0.0:
                    self._measure(i, heading, x, y)
                elif self.side[i] != 0.0 and side != self.side[i]:  # the heading line crossed the target
                    turn = wrap(heading - prev_heading)
                    if turn * self.side[i] > 1e-9:  # turning towards the side it was on: it crossed ahead
                        self._measure(i, prev_heading + 0.5 * turn, x, y)
                    elif turn * self.side[i] < -1e-9:  # turning away from it: it crossed behind
                        self._measure(i, prev_heading + 0.5 * turn + math.pi, x, y)
                else:
                    self._track(i, side, x, y, heading)
            elif self.lit[i]:  # went dark
                closing = (moving_dir is not None and self.known[i]
                           and abs(wrap(self.bearing[i] - moving_dir)) < math.radians(70.0))
                if closing:
                    self.visited[i] = True
                    self.remembered[i] = False
                    visits.append(i)
                else:
                    self.remembered[i] = True
            self.lit[i] = now
            if now:
                self.side[i] = side
        return visits

    def _lit(self, i: int, side: float, x: float, y: float, heading: float, t: float) -> None:
        """Just lit: its nearest point is about one beacon range away, somewhere on the lit side."""
        self.remembered[i] = False
        self.first_seen[i] = min(self.first_seen[i], t)
        self.known[i] = side == 0.0
        self.search_dir[i] = heading + side * math.radians(70.0)
        self.bearing[i] = heading if side == 0.0 else heading + side * math.radians(45.0)
        self.estimate[i] = (x + BEACON_RADIUS_M * math.cos(self.bearing[i]),
                            y + BEACON_RADIUS_M * math.sin(self.bearing[i]))

    def _measure(self, i: int, bearing: float, x: float, y: float) -> None:
        """A flip: the bearing is the heading; keep the estimate's distance, move it onto that line."""
        ex, ey = self.estimate[i]
        d = max(1.5, min(BEACON_RADIUS_M, math.hypot(ex - x, ey - y)))
        self.bearing[i] = bearing
        self.known[i] = True
        self.estimate[i] = (x + d * math.cos(bearing), y + d * math.sin(bearing))

    def _track(self, i: int, side: float, x: float, y: float, heading: float) -> None:
        """No flip: the estimate stays put unless it has fallen on the wrong side of the heading."""
        if not self.known[i]:  # only the side is known: a guess 45 degrees off the heading, that side
            self.bearing[i] = heading + side * math.radians(45.0)
            self.estimate[i] = (x + BEACON_RADIUS_M * math.cos(self.bearing[i]),
                                y + BEACON_RADIUS_M * math.sin(self.bearing[i]))
            return
        ex, ey = self.estimate[i]
        bearing = math.atan2(ey - y, ex - x)
        rel = wrap(bearing - heading)
        if side * rel <= math.radians(3.0):
            self._measure(i, heading + side * math.radians(10.0), x, y)
        elif side * rel >= math.radians(177.0):
            self._measure(i, heading + side * math.radians(170.0), x, y)
        else:
            self.bearing[i] = bearing

    def push(self, i: int, x: float, y: float, step: float = 2.0) -> None:
        """Reached the estimate with the beacon still lit: the target is farther along the bearing."""
        b = self.bearing[i]
        self.estimate[i] = (x + step * math.cos(b), y + step * math.sin(b))

    def forget(self, i: int) -> None:
        """A remembered target that did not light where it should have: count it as visited."""
        self.remembered[i] = False
        self.visited[i] = True


class ReactiveBaseline:
    """Shared machinery; each scenario's ``_decide`` picks the goal every step.

    ``__call__(obs) -> action`` and ``reset()``, like the planners; the action is the normalised
    (v, omega) of the env's action space.
    """

    scenario = ""
    cruise_speed = 0.8  # m/s in the open
    look_m = 2.0  # a heading must be free this far (or to the goal) to be taken
    body_m = 0.2  # half-width of the corridor a heading must keep free (the body's is 0.15)
    clearance_m = 0.4  # half-width a heading should keep free (preferred, not required)
    speed_slope_m = 1.2  # speed grows over this much free distance beyond the stopping margin
    stop_margin_m = 0.3
    surface_scale = 1.0  # the drive's average speed on this site's ground (calibration)
    hazard_warn = 0.5  # the hazard reflex acts above this level
    map_radius_m = MAP_CARVE_M
    carve_every = 1  # steps between two carvings of the free-space map
    unstick_fast = 0.45  # m/s the stagnation guard drives out at (0: as fast as _steer allows)
    follow_limit_s = FOLLOW_LIMIT_S  # first boundary-following leg before the side flips

    def __init__(self, env: gym.Env, speed: float | None = None) -> None:
        base = env.unwrapped
        self.layout = coerce_layout(base.layout, getattr(base, "scenario", self.scenario or "indoor"))
        self.dt = float(base.control_dt)
        limits = base.limits
        self.v_max = float(limits.v_max)
        self.omega_max = math.radians(float(limits.omega_max_deg))
        self.max_time_s = float(base.max_time_s)
        if speed is not None:
            self.cruise_speed = float(speed)
        self.decoder = ObservationDecoder(self.layout)
        self.num_targets = self.layout.num_targets
        self.map = FreeSpaceMap(self.decoder.sectors, self.decoder.range_m, self.map_radius_m)
        self.reset()

    # -- episode state ----------------------------------------------------------------------
    def reset(self) -> None:
        self.t = 0.0
        self.odo = DeadReckoning()
        self.crumbs = Breadcrumbs()
        self.map.reset()
        self.tracker = TargetTracker(self.num_targets if self.decoder.beacons is not None else 0)
        self.heading = 0.0
        self.home_heading = 0.0
        self._started = False
        self._carves = 0
        self._last_v = 0.0
        self._speed_scale = 1.0
        self._last_ranges: np.ndarray | None = None
        self._moving_dir: float | None = None
        self._last_step = 0.0
        self._history: deque[tuple[float, float, float]] = deque()
        self._choice = 0.0  # last chosen heading (world)
        self._arc_side = 0.0  # a big turn in progress, to this side (0: none)
        self._goal_key: object = None
        self._dir_key: object = None
        self._dir_goal = (0.0, 0.0)
        self._best = math.inf
        self._best_t = 0.0
        self._follow: dict[str, Any] | None = None
        self._follow_limit = FOLLOW_LIMIT_S
        self._next_side = 0.0
        self._unstick_until = -1.0
        self._unstick_heading = 0.0
        self._unstick_from = (0.0, 0.0)
        self.unsticks = 0
        self._hazard_trail: deque[tuple[float, float]] = deque()  # (odometer, level)
        self._hazard_pts: deque[tuple[float, float, float]] = deque(maxlen=40)
        self._vec_prev: tuple[float, float, float] | None = None
        self.vector_visits = 0
        self.vector_jump = False
        self._path: list[tuple[float, float]] = []
        self._path_t = -1.0
        self._searching_home = False
        self._turn: dict[str, Any] | None = None
        self._wf: dict[str, Any] | None = None
        self._reset_scenario()

    def _reset_scenario(self) -> None:
        """Subclass hook: scenario state."""

    # -- sensing and memory -----------------------------------------------------------------
    def _sense(self, obs: np.ndarray) -> None:
        d = self.decoder
        obs = np.asarray(obs, dtype=np.float64)
        self.ranges = d.ranges(obs)
        heading = d.heading(obs)
        self.hazard = float(obs[d.i_hazard])
        if not self._started:
            self._started = True
            self.odo.start(heading)
            self.home_heading = heading
            self._choice = heading
            prev_heading = heading
        else:
            prev_heading = self.odo.heading
            step = self._last_v * self.dt * self._speed_scale if self._moved(heading) else 0.0
            mid = self.odo.heading + 0.5 * wrap(heading - self.odo.heading)
            self._moving_dir = mid if step > 1e-6 else None
            self._last_step = step
            self.odo.advance(heading, step)
            self.t += self.dt
        self._speed_scale = d.slope_speed_scale(obs) * self.surface_scale
        self._last_ranges = self.ranges
        self.heading = heading
        x, y = self.odo.x, self.odo.y
        self.crumbs.add(x, y)
        self._carves += 1
        if self._carves % self.carve_every == 0 or self._carves == 1:
            self.map.carve(x, y, heading, self.ranges, self.t)
        self.free, self.roomy = self.map.free_distances(x, y, self.t, self.body_m, self.clearance_m,
                                                        self.map.radius - 0.5)
        self._history.append((self.t, x, y))
        while self._history and self._history[0][0] < self.t - STAGNATION_WINDOW_S - 1e-9:
            self._history.popleft()
        self._hazard_trail.append((self.odo.travelled, self.hazard))
        while len(self._hazard_trail) > 2 and self._hazard_trail[1][0] < self.odo.travelled - 0.6:
            self._hazard_trail.popleft()
        self.visits_now: list[int] = []
        if d.beacons is not None:
            self.beacons = obs[d.beacons]
            self.visits_now = self.tracker.update(self.beacons, x, y, heading, prev_heading, self._moving_dir,
                                                  self.t)
        else:
            self.goal_vec = (float(obs[d.goal[0]]), float(obs[d.goal[1]]))
            self._vector_visit()

    def _moved(self, heading: float) -> bool:
        """False when the LIDAR proves the rover stood still (pinned): every near sector unchanged."""
        if self._last_v <= 0.0 or self._last_ranges is None:
            return self._last_v > 0.0
        if abs(wrap(heading - self.odo.heading)) > 1e-9:
            return True
        rmax = self.decoder.range_m - 1e-6
        near = (self.ranges < rmax) & (self._last_ranges < rmax)
        if near.sum() < 3:
            return True
        return bool(np.any(np.abs(self.ranges[near] - self._last_ranges[near]) > 1e-6))

    def _vector_visit(self) -> None:
        """Goal-vector layouts: the goal's implied position jumping while it was close = a visit."""
        fwd, left = self.goal_vec
        gx, gy = self.goal_point
        prev = self._vec_prev
        self.vector_jump = prev is not None and math.hypot(gx - prev[0], gy - prev[1]) > 3.0
        if self.vector_jump and prev[2] < 0.7:
            self.vector_visits += 1
        self._vec_prev = (gx, gy, math.hypot(fwd, left))

    @property
    def goal_point(self) -> tuple[float, float]:
        """Goal-vector layouts: where the goal vector points, odometry frame (10 m out when saturated)."""
        fwd, left = self.goal_vec
        c, s = math.cos(self.heading), math.sin(self.heading)
        k = GOAL_VECTOR_SCALE_M
        return (self.odo.x + k * (c * fwd - s * left), self.odo.y + k * (s * fwd + c * left))

    # -- local navigation -------------------------------------------------------------------
    def _steer(self, target: float, speed: float) -> tuple[float, float]:
        """(v m/s, omega rad/s) to turn onto world heading ``target`` and drive at most ``speed``."""
        e = wrap(target - self.heading)
        omega = max(-1.0, min(1.0, 2.5 * e / (0.5 * math.pi))) * self.omega_max
        ahead = min(self.map.free_along(self.odo.x, self.odo.y, self.t, self.heading, self.body_m, 3.0),
                    float(self.ranges[0]) - 0.05)
        if abs(e) > 0.75:
            # a big turn: on an arc when there is room (turning on the spot and driving back nets
            # no displacement, which the env ends as stuck), else on the spot
            left = float(self.free[_dir_index(self.heading + 0.5 * math.pi)])
            right = float(self.free[_dir_index(self.heading - 0.5 * math.pi)])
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
                near = min(float(self.free[_dir_index(self.heading + side * math.radians(a))]) for a in (30, 60, 90))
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
        off_goal = np.abs(_wrap_array(DIRECTIONS - bearing))
        allowed = np.ones(len(DIRECTIONS), dtype=bool) if window is None else off_goal <= window
        for free in (self.roomy, self.free):
            ok = allowed & (free >= need)
            if ok.any():
                break
        else:
            return None
        cost = off_goal + 0.1 * np.abs(_wrap_array(DIRECTIONS - self.heading))
        cost = np.where(ok, cost, np.inf)
        best = int(np.argmin(cost))
        prev = _dir_index(self._choice)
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
            self._follow = None
            self._follow_limit = self.follow_limit_s
            self._next_side = 0.0
        if dist < self._best - 0.5:
            self._best, self._best_t = dist, self.t
        need = min(self.look_m, max(0.6, dist))
        f = self._follow
        if f is not None:
            direct_ok = self.free[_dir_index(bearing)] >= min(need, 1.5)
            f["path"] += abs(self.odo.travelled - f["odo"])
            f["odo"] = self.odo.travelled
            looped = f["path"] > 8.0 and math.hypot(self.odo.x - f["at"][0], self.odo.y - f["at"][1]) < 1.5
            if (dist < f["hit"] - 0.7 and direct_ok) or dist < 0.8 or looped:
                # left the obstacle closer to the goal, or went all the way round it (then no more
                # following for a while, and the other side next time)
                if looped:
                    self._next_side = -f["side"]
                self._follow = f = None
                self._best, self._best_t = dist, self.t + (STALL_S if looped else 0.0)
            elif self.t - f["since"] > f["limit"]:
                f["side"] = -f["side"]
                f["since"] = self.t
                f["limit"] *= 2.0
        if f is None and bug and self.t - self._best_t > STALL_S and dist > 1.0:
            choice = self._select(bearing, need)
            side = -1.0 if (choice is not None and wrap(choice - bearing) > 0.0) else 1.0
            if self._next_side:
                side, self._next_side = self._next_side, 0.0
            self._follow = f = {"side": side, "hit": dist, "since": self.t, "limit": self._follow_limit,
                                "at": (self.odo.x, self.odo.y), "path": 0.0, "odo": self.odo.travelled}
            self._follow_limit *= 2.0
        if f is not None:
            out = self.wall_follow(f["side"], speed=min(speed, 0.6))
            wf = self._wf
            if wf["lost_at"] is not None and self.t - wf["lost_t"] > WALL_LOST_GIVE_UP_S:
                self._follow = None  # nothing to follow round: head for the goal again
                self._best, self._best_t = dist, self.t
            return out
        else:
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

    def wall_follow(self, side: float, distance: float = 0.65, speed: float = 0.5) -> tuple[float, float]:
        """(v, omega) keeping a wall on ``side`` (+1 left, -1 right) at ``distance`` (left/right-hand rule).

        Wall ahead: turn away on the spot. Wall lost (a doorway, the end of a wall): carry on
        for the jamb to clear, then turn in. Otherwise steer to hold the distance.
        """
        def free_at(deg: float) -> float:
            return float(self.free[_dir_index(self.heading + side * math.radians(deg))])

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

    def _centring(self) -> float:
        """Heading correction (rad) towards the middle between the walls either side."""
        left = min(float(self.free[_dir_index(self.heading + math.radians(a))]) for a in (80.0, 90.0, 100.0))
        right = min(float(self.free[_dir_index(self.heading - math.radians(a))]) for a in (80.0, 90.0, 100.0))
        if max(left, right) > 3.0:
            return 0.0
        return max(-0.3, min(0.3, 0.4 * (left - right)))

    # -- reflexes -------------------------------------------------------------------------------
    def _hazard_slope(self) -> float:
        """Rise of the hazard level per metre over the last half metre driven."""
        (s0, h0), (s1, h1) = self._hazard_trail[0], self._hazard_trail[-1]
        return (h1 - h0) / (s1 - s0) if s1 - s0 > 0.2 else 0.0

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
                off = np.abs(_wrap_array(DIRECTIONS - self.heading))
                if math.hypot(self.odo.x - x1, self.odo.y - y1) > 0.05:
                    away = math.atan2(self.odo.y - y1, self.odo.x - x1)
                    off = off + 0.5 * np.abs(_wrap_array(DIRECTIONS - away))
                if self.hazard > 0.3:
                    g = self._hazard_gradient()
                    if g is not None:
                        off = off + 0.8 * np.abs(_wrap_array(DIRECTIONS - math.atan2(-g[1], -g[0])))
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

    def _act(self, v: float, omega: float) -> np.ndarray:
        """Normalised action; remembers the commanded speed for the odometry."""
        v = max(0.0, min(self.v_max, v))
        self._last_v = v
        return np.array([v / self.v_max, max(-1.0, min(1.0, omega / self.omega_max))])

    # -- the policy -----------------------------------------------------------------------------
    def turn_back(self, heading: float) -> None:
        """Turn onto ``heading`` (about opposite) as a three-point turn: a quarter turn towards the
        roomier side, across the way about 0.8 m, then round. Turning on the spot and driving back
        nets no displacement, which the env ends as stuck; this puts the way back beside the way in.
        """
        left = float(self.free[_dir_index(self.heading + 0.5 * math.pi)])
        right = float(self.free[_dir_index(self.heading - 0.5 * math.pi)])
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

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self._sense(obs)
        guard = self._stagnation_guard()
        if guard is not None:
            self._turn = None
            return self._act(*self._drive_out(guard))
        turning = self._turning()
        if turning is not None:
            return self._act(*turning)
        v, omega = self._decide()
        away = self._hazard_reflex(self._choice)
        if away is not None:
            direction = self._select(away, 0.8, window=math.radians(60.0))
            self._choice = away if direction is None else direction
            return self._act(*self._steer(self._choice, max(v, 0.3)))
        return self._act(v, omega)

    policy = __call__

    def _decide(self) -> tuple[float, float]:  # pragma: no cover - every scenario overrides it
        raise NotImplementedError

    # -- helpers the scenarios share ------------------------------------------------------------
    def _trail_goal(self, goal: tuple[float, float], lookahead: float = 2.0) -> tuple[float, float]:
        """A point a little way down the breadcrumb path to ``goal`` (replanned every 2 s)."""
        if self.t >= self._path_t or not self._path:
            self._path = self.crumbs.path((self.odo.x, self.odo.y), goal)
            self._path_t = self.t + 2.0
        path = self._path
        if not path:
            return goal
        x, y = self.odo.x, self.odo.y
        k = min(range(len(path)), key=lambda i: (path[i][0] - x) ** 2 + (path[i][1] - y) ** 2)
        j = k
        while j + 1 < len(path) and math.hypot(path[j + 1][0] - x, path[j + 1][1] - y) < lookahead:
            j += 1
        self._path = path[k:]
        return path[j]

    def _vector_goal(self) -> tuple[float, float]:
        """Goal-vector layouts: head for where the vector points (greedy, bug-style round things)."""
        return self.navigate(self.goal_point, key="vector")

    def _chase(self) -> tuple[float, float] | None:
        """Go for the nearest lit beacon, else the nearest remembered one; None when there is none."""
        tr = self.tracker
        x, y = self.odo.x, self.odo.y

        def dist(k: int) -> float:
            return math.hypot(tr.estimate[k][0] - x, tr.estimate[k][1] - y)

        lit = [i for i in range(tr.n) if tr.lit[i] and not tr.visited[i]]
        if lit:
            i = min(lit, key=lambda k: (tr.first_seen[k], dist(k)))
            if not tr.known[i]:  # look towards the lit side, along whatever is in the way
                d = tr.search_dir[i]
                goal = (x + BEACON_RADIUS_M * math.cos(d), y + BEACON_RADIUS_M * math.sin(d))
                return self.navigate(goal, speed=0.6, key=("search", i))
            if dist(i) < 0.8:
                tr.push(i, x, y)
            return self.navigate(tr.estimate[i], speed=0.6, key=("target", i))
        remembered = [i for i in range(tr.n) if tr.remembered[i]]
        if remembered:
            i = min(remembered, key=dist)
            if dist(i) < 1.5:
                tr.forget(i)
                return None
            return self.navigate(tr.estimate[i], key=("remembered", i))
        return None

    def _time_to_home(self) -> float:
        """Seconds the way home is expected to take: 1.5 x the straight line at 70 % of cruise speed."""
        return 1.5 * math.hypot(self.odo.x, self.odo.y) / (0.7 * self.cruise_speed) + 20.0

    def _home(self, trail: bool) -> tuple[float, float]:
        """Home: along the breadcrumbs (``trail``) or straight, bug-style; at the origin, circle it."""
        x, y = self.odo.x, self.odo.y
        if math.hypot(x, y) < 1.0 or self._searching_home:
            self._searching_home = True
            k = int(self.t / 5.0)
            r = 0.6 + 0.6 * (k % 5)
            a = self.home_heading + k * 2.4
            return self.navigate((r * math.cos(a), r * math.sin(a)), speed=0.5, key=("home-search", k))
        if trail:
            return self.navigate(self._trail_goal((0.0, 0.0)), key=("home", trail), bug=False)
        return self.navigate((0.0, 0.0), key=("home", trail))


class ReactiveRoomSearch(ReactiveBaseline):
    """Indoor: down the hallway, into rooms whose beacon lights, back out, home along the breadcrumbs.

    Beacons light through walls and a 5 m beacon spans more than one door, so lit targets are
    looked for from the hallway (every room opens onto it): at each opening on a side where a
    target is lit, the rover turns towards that side until the beacon flips, which gives the
    target's bearing, and goes in only if that bearing points into the opening. After the room
    it goes back along its breadcrumbs to where it left the hallway. At a dead end it turns back;
    reaching the same dead end again with targets still missing, it tries to get round it
    through the rooms (``_start_bypass``). Home: the breadcrumbs, then the hallway to its end wall
    (``_home_indoor``), a landmark that odometry drift does not move.

    Reads: the observation (LIDAR sectors or rays, compass, the five beacon pairs or the goal
    vector, hazard) and its own odometry, free-space map, breadcrumbs and beacon history.
    """

    scenario = "indoor"
    cruise_speed = 0.8
    seek_speed = 0.65  # along the hallway while a target is lit (doors are looked for)
    hazard_warn = 0.97  # corridor fires hug a wall: keeping to the middle beats dodging (see _hazard_reflex)
    opening_m = 2.5  # free this far sideways through the wall line: a doorway
    match_rad = math.radians(35.0)  # bearing within this of the opening: the target is through it
    enter_patience_s = 25.0
    home_wall_m = 5.0  # this close to the odometry origin, home is the hallway's end wall
    bypass_patience_s = 100.0

    def _reset_scenario(self) -> None:
        self._explore_dir: float | None = None
        self._reversals = 0
        self._resume: tuple[float, float] | None = None  # hallway point to come back to after a room
        self._target: int | None = None
        self._rejected: list[tuple[float, float, float]] = []  # (x, y, side) openings that were not it
        self._scan: dict[str, Any] | None = None
        self._enter_dir = 0.0
        self._enter_since = 0.0
        n = int(round(4.0 / self.dt))
        self._side_dists: dict[float, deque[float]] = {1.0: deque(maxlen=n), -1.0: deque(maxlen=n)}
        self._bypass: dict[str, Any] | None = None
        self._exit_since: float | None = None
        self._bypassed: list[tuple[float, float]] = []  # dead ends already tried
        self._dead_ends: list[tuple[float, float]] = []  # dead ends turned back at
        self._wall_home: float | None = None  # when the drive to the hallway's end wall began
        self.state = "explore"

    def _decide(self) -> tuple[float, float]:
        if self._explore_dir is None:
            self._explore_dir = self.home_heading
        if self.decoder.beacons is None:
            return self._decide_vector()
        tr = self.tracker
        x, y = self.odo.x, self.odo.y
        if tr.visited.all():
            return self._home_indoor()
        out = None
        if self.state == "bypass":
            out = self._do_bypass()
        elif self.state == "scan":
            out = self._do_scan()
        elif self.state == "enter":
            out = self._do_enter()
        if out is not None:
            return out
        if self.state == "exit":
            if self._exit_since is None:
                self._exit_since = self.t
            near = 0.8 if self.t - self._exit_since < 20.0 else 2.0
            if math.hypot(self._resume[0] - x, self._resume[1] - y) < near:
                self._exit_since = None
                self.state, self._resume = "explore", None
            else:
                return self.navigate(self._trail_goal(self._resume), key=("exit", self._resume), bug=False)
        return self._explore()

    def _home_indoor(self) -> tuple[float, float]:
        """Home: along the breadcrumbs, then down the hallway to its end wall.

        The start zone is the hallway's first ``2.5`` m, the rover started facing along the
        hallway with the end wall behind it: the wall is a landmark that odometry (which drifts a
        metre or two over a mission) is not. Near the odometry origin the rover drives the way
        opposite its starting heading, centred between the walls, until the wall ahead stops it.
        """
        x, y = self.odo.x, self.odo.y
        if self._wall_home is None and math.hypot(x, y) < self.home_wall_m:
            self._wall_home = self.t
        if self._wall_home is not None and self.t - self._wall_home < 40.0 and not self._searching_home:
            self.state = "home-wall"
            if float(self.ranges[0]) < 0.7 and abs(wrap(self.heading - self.home_heading - math.pi)) < 0.4:
                self._searching_home = True  # at the wall and not home: circle the odometry origin
            else:
                return self.navigate_dir(wrap(self.home_heading + math.pi), "home-wall", speed=0.6,
                                         window=math.radians(60.0), centre=True)
        self.state = "home"
        return self._home(trail=True)

    def _decide_vector(self) -> tuple[float, float]:
        """Goal-vector layouts: the same hallway routine, with the goal's bearing given by the sensor.

        The vector points at the nearest unvisited room's centre (then home): drive the hallway
        towards it; at an opening on its side whose direction is within ``match_rad`` of its
        bearing, go in; when the goal jumps (that room is done, or another is now nearer) go back
        to the hallway; at a dead end, the bypass as with beacons.
        """
        x, y = self.odo.x, self.odo.y
        gx, gy = self.goal_point
        axis = self.home_heading
        along = (gx - x) * math.cos(axis) + (gy - y) * math.sin(axis)
        lateral = -(gx - x) * math.sin(axis) + (gy - y) * math.cos(axis)
        if self.vector_jump and self.state == "enter":
            self.state = "exit"
        if self.state == "bypass":
            out = self._do_bypass()
            if out is not None:
                return out
        if self.state == "enter":
            sx, sy = self._resume
            through = (x - sx) * math.cos(self._enter_dir) + (y - sy) * math.sin(self._enter_dir)
            if (self.t - self._enter_since > 8.0 and through < 1.5) or self.t - self._enter_since > 40.0:
                self._rejected.append((sx, sy, 0.0))
                self.state = "exit"
            else:
                return self.navigate((gx, gy), speed=0.6, key=("enter-vector", self._resume))
        if self.state == "exit":
            if self._exit_since is None:
                self._exit_since = self.t
            near = 0.8 if self.t - self._exit_since < 20.0 else 2.0
            if math.hypot(self._resume[0] - x, self._resume[1] - y) >= near:
                return self.navigate(self._trail_goal(self._resume), key=("exit", self._resume), bug=False)
            self._exit_since = None
        self.state = "explore"
        # which way along the hallway: towards the goal (home at the end, which lies on the hallway)
        if abs(along) > 5.0:  # well past it (rooms are ~10 m wide: its door is within about 4 m of it)
            want = axis if along > 0.0 else wrap(axis + math.pi)
            if abs(wrap(want - self._explore_dir)) > 0.5 * math.pi:
                self._explore_dir = want  # (not a dead end: the ordinary arc turn will do)
                self._reversals += 1
        aligned = abs(wrap(self.heading - self._explore_dir)) < math.radians(25.0) and self._in_hallway()
        for side in (1.0, -1.0):
            if aligned:
                self._side_dists[side].append(float(self.free[_dir_index(self._explore_dir + side * 0.5 * math.pi)]))
            else:
                self._side_dists[side].clear()
        # the goal's side of the hallway, relative to the way it is being driven
        goal_side = (1.0 if lateral > 0.0 else -1.0) * (1.0 if abs(wrap(self._explore_dir - axis)) < 0.5 * math.pi else -1.0)
        if aligned and abs(lateral) > 2.5:  # the goal is in a room on that side: its door?
            o = self._opening(goal_side)
            bearing = math.atan2(gy - y, gx - x)
            if o is not None and abs(wrap(bearing - o)) < self.match_rad and not any(
                    ps in (goal_side, 0.0) and math.hypot(px - x, py - y) < 1.5 for px, py, ps in self._rejected):
                self._resume = (x, y)
                self._enter_dir = o
                self._enter_since = self.t
                self.state = "enter"
                return self.navigate((gx, gy), speed=0.6, key=("enter-vector", self._resume))
        if abs(lateral) <= 2.5 and math.hypot(gx - x, gy - y) < 3.0:  # on the hallway and close: go there
            return self.navigate((gx, gy), speed=0.6, key=("vector-goal", round(gx), round(gy)))
        across = max(float(self.free[_dir_index(self._explore_dir + math.radians(a))]) for a in range(-35, 40, 5))
        if abs(wrap(self._explore_dir - self.heading)) < math.radians(30.0) and across < 2.2 \
                and float(self.ranges[0]) < 2.8:
            if self._start_bypass():
                return self._do_bypass()
        speed = self.seek_speed if math.hypot(gx - x, gy - y) < GOAL_VECTOR_SCALE_M else self.cruise_speed
        return self.navigate_dir(self._explore_dir, ("explore", self._reversals), speed=speed,
                                 window=math.radians(60.0), centre=True)

    def _lit_sides(self) -> dict[float, list[int]]:
        """Lit, unvisited targets by side of the hallway (+1 left of the way explored, -1 right)."""
        tr = self.tracker
        flip = 1.0 if abs(wrap(self.heading - self._explore_dir)) < 0.5 * math.pi else -1.0
        sides: dict[float, list[int]] = {}
        for i in range(tr.n):
            if tr.lit[i] and not tr.visited[i] and tr.side[i] != 0.0:
                sides.setdefault(tr.side[i] * flip, []).append(i)
        return sides

    def _in_hallway(self) -> bool:
        """Walls close on both sides across the way being explored (not in a doorway or a room)."""
        side = [min(float(self.roomy[_dir_index(self._explore_dir + s * math.radians(a))]) for a in (80, 90, 100))
                for s in (1.0, -1.0)]
        return side[0] + side[1] < 4.0

    def _explore(self) -> tuple[float, float]:
        self.state = "explore"
        x, y = self.odo.x, self.odo.y
        aligned = abs(wrap(self.heading - self._explore_dir)) < math.radians(25.0) and self._in_hallway()
        sides = self._lit_sides() if aligned else {}
        for side in (1.0, -1.0):
            if aligned:
                self._side_dists[side].append(
                    float(self.free[_dir_index(self._explore_dir + side * 0.5 * math.pi)]))
            else:
                self._side_dists[side].clear()
        for side, targets in sides.items():
            o = self._opening(side)
            if o is None or any(ps in (side, 0.0) and math.hypot(px - x, py - y) < 1.5
                                for px, py, ps in self._rejected):
                continue
            self._resume = (x, y)
            self._scan = {"opening": o, "side": side, "turned": 0.0, "prev": self.heading,
                          "targets": {i: self.tracker.side[i] for i in targets}, "flips": {}}
            self.state = "scan"
            out = self._do_scan()
            if out is not None:
                return out
            self.state = "explore"
        across = max(float(self.free[_dir_index(self._explore_dir + math.radians(a))]) for a in range(-35, 40, 5))
        if abs(wrap(self._explore_dir - self.heading)) < math.radians(30.0) and across < 2.2 \
                and float(self.ranges[0]) < 2.8:
            if self._start_bypass():
                return self._do_bypass()
            self._explore_dir = wrap(self._explore_dir + math.pi)  # the hallway's end: turn back
            self._reversals += 1
            self.turn_back(self._explore_dir)
            out = self._turning()
            if out is not None:
                return out
        speed = self.seek_speed if sides else self.cruise_speed
        return self.navigate_dir(self._explore_dir, ("explore", self._reversals), speed=speed,
                                 window=math.radians(60.0), centre=True)

    def _do_scan(self) -> tuple[float, float] | None:
        """Turn towards the opening's side until the lit targets there flip: is one of them through it?"""
        sc = self._scan
        tr = self.tracker
        sc["turned"] += abs(wrap(self.heading - sc["prev"]))
        sc["prev"] = self.heading
        for i, side in sc["targets"].items():
            if i not in sc["flips"] and tr.lit[i] and (tr.side[i] != side or tr.side[i] == 0.0):
                sc["flips"][i] = self.heading
        match = [i for i, b in sc["flips"].items() if abs(wrap(b - sc["opening"])) < self.match_rad]
        pending = [i for i in sc["targets"] if i not in sc["flips"] and tr.lit[i]]
        if match:
            self._target = match[0]
            self.state = "enter"
            self._enter_dir = sc["opening"]
            self._enter_since = self.t
            return self._do_enter()
        past = sc["side"] * wrap(self.heading - sc["opening"]) > self.match_rad  # turned past the opening
        if not pending or past or sc["turned"] > math.pi or self.hazard > 0.7:
            x, y = self.odo.x, self.odo.y
            self._rejected.append((x, y, sc["side"]))
            self._rejected = [r for r in self._rejected if math.hypot(r[0] - x, r[1] - y) < 30.0]
            self.state = "explore"
            return None
        return 0.0, sc["side"] * self.omega_max

    def _do_enter(self) -> tuple[float, float] | None:
        """Through the opening towards the target; out again when it is visited or this was no way in."""
        i = self._target
        tr = self.tracker
        x, y = self.odo.x, self.odo.y
        if tr.visited[i]:
            self.state = "exit"
            return None
        sx, sy = self._resume
        through = (x - sx) * math.cos(self._enter_dir) + (y - sy) * math.sin(self._enter_dir)
        if (self.t - self._enter_since > 8.0 and through < 1.5) or self.t - self._enter_since > self.enter_patience_s \
                or self.hazard > 0.7:
            self._rejected.append((sx, sy, 0.0))  # not a way in after all (side 0: any target)
            self.state = "exit"
            return None
        if tr.lit[i] and tr.known[i]:
            ex, ey = tr.estimate[i]
            if math.hypot(ex - x, ey - y) < 0.8:
                tr.push(i, x, y)
            goal = tr.estimate[i]
        else:
            d = self._enter_dir
            goal = (x + 3.0 * math.cos(d), y + 3.0 * math.sin(d))
        return self.navigate(goal, speed=0.6, key=("enter", i))

    def _start_bypass(self) -> bool:
        """At a dead end with targets still missing: try to get round it through the rooms.

        Debris can close the hallway; the floor stays solvable through doors between rooms, so
        the rover follows walls (left-hand rule, then right-hand) until it comes out beyond the
        dead end, for a limited time: the second time it reaches that dead end (the first time it
        sweeps the hallway back, in case a door was missed), not at the exit end, once per dead end.
        """
        x, y = self.odo.x, self.odo.y
        done = self.tracker.visited.all() if self.decoder.beacons is not None else self.vector_visits >= self.num_targets
        if done or math.hypot(x, y) < 6.0:
            return False
        if any(math.hypot(px - x, py - y) < 4.0 for px, py in self._bypassed):
            return False
        if not any(math.hypot(px - x, py - y) < 4.0 for px, py in self._dead_ends):
            self._dead_ends.append((x, y))  # first time here: sweep the hallway back first
            return False
        self._bypassed.append((x, y))
        d = self._explore_dir
        goal = (x + 8.0 * math.cos(d), y + 8.0 * math.sin(d))
        self._bypass = {"goal": goal, "end": (x, y), "since": self.t, "dir": d}
        self.state = "bypass"
        self._goal_key = None
        return True

    def _do_bypass(self) -> tuple[float, float] | None:
        b = self._bypass
        x, y = self.odo.x, self.odo.y
        ex, ey = b["end"]
        beyond = (x - ex) * math.cos(b["dir"]) + (y - ey) * math.sin(b["dir"])
        aside = -(x - ex) * math.sin(b["dir"]) + (y - ey) * math.cos(b["dir"])
        if beyond > 1.5 and abs(aside) < 1.0:  # back on the hallway's line beyond the dead end: explore on
            self.state, self._bypass = "explore", None
            return None
        if self.t - b["since"] > self.bypass_patience_s:  # no way round: back to the dead end, turn back
            self._explore_dir = wrap(b["dir"] + math.pi)
            self._reversals += 1
            self._resume = b["end"]
            self.state, self._bypass = "exit", None
            return None
        tr = self.tracker
        lit = [i for i in range(tr.n) if tr.lit[i] and not tr.visited[i]]
        if lit:  # a target lit beside the walls being followed: step in towards it (if open) for a while
            i = lit[0]
            if b.get("target") != i or self.t > b["step_until"] + 6.0:
                d = self.heading + tr.side[i] * math.radians(80.0)
                open_ = self.roomy[_dir_index(d)] >= 2.0
                b["target"], b["step_until"] = i, self.t + (8.0 if open_ else 0.0)
                b["step"] = (x + 2.5 * math.cos(d), y + 2.5 * math.sin(d))
            if self.t < b["step_until"]:
                return self.navigate(b["step"], speed=0.5, key=("bypass-step", i, b["step"]), bug=False)
        side = 1.0 if self.t - b["since"] < 0.5 * self.bypass_patience_s else -1.0
        return self.wall_follow(side)

    def _opening(self, side: float) -> float | None:
        """World direction of a doorway on ``side`` of the hallway, once the rover is abreast of its middle.

        A doorway: free space reaching at least 1 m beyond the wall line on that side (the wall's
        distance is the nearest side reading of the last few seconds).
        """
        dists = self._side_dists[side]
        if len(dists) < dists.maxlen // 3:
            return None  # not yet driven along this wall long enough to know where it is
        wall = min(dists)
        offs = []
        for off in range(50, 135, 5):
            free = self.free[_dir_index(self._explore_dir + side * math.radians(off))]
            if free >= self.opening_m and free * math.sin(math.radians(off)) >= wall + 1.0:
                offs.append(off)
        if not offs:
            return None
        centre = 0.5 * (min(offs) + max(offs))
        if centre < 85.0 and max(offs) < 130:  # still ahead: come abreast of it first
            return None
        return self._explore_dir + side * math.radians(centre)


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
        blocked = self._follow is not None or self.free[_dir_index(math.atan2(wp[1] - y, wp[0] - x))] < 3.0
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

