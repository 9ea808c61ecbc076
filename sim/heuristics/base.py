"""The shared core of the sensor-only heuristics: sensing, the per-step policy, shared goals.

``ReactiveBaseline`` is assembled from parts a reader can take one at a time:

* ``Sensing`` (here): each observation decoded and folded into the controller's own memory
  (odometry, breadcrumbs, free-space map, beacon tracker, position history; ``sim.heuristics.memory``);
* ``Navigation`` and ``BoundaryFollowing`` (``sim.heuristics.navigation``): free-heading choice
  towards a goal, steering, bug-style wall following when that stalls;
* ``StagnationEscape``, ``HazardReflex``, ``ThreePointTurn`` (``sim.heuristics.reflexes``): what
  overrides the goal for a moment;
* ``ReactiveBaseline`` itself: the configuration read from the env once, the episode reset, the
  order in which the parts act each step (``__call__``), and the goals the scenarios share
  (breadcrumb trail, lit and remembered beacons, home).

Each scenario's subclass (``sim.heuristics.indoor``, ``.rescue``, ``.inspection``) only picks the
goal every step (``_decide``).
"""

from __future__ import annotations

import math
from collections import deque

import gymnasium as gym
import numpy as np

from sim.heuristics.angles import wrap
from sim.heuristics.memory import (
    MAP_CARVE_M,
    Breadcrumbs,
    DeadReckoning,
    FreeSpaceMap,
    ObservationDecoder,
    TargetTracker,
)
from sim.heuristics.navigation import FOLLOW_LIMIT_S, BoundaryFollowing, Navigation
from sim.heuristics.reflexes import STAGNATION_WINDOW_S, HazardReflex, StagnationEscape, ThreePointTurn
from sim.layout import coerce_layout
from sim.sensors import BEACON_RADIUS_M, GOAL_VECTOR_SCALE_M


class Sensing:
    """One observation a step, decoded and folded into the controller's own memory.

    The odometry advances by the speed commanded last step (``_last_v``, set by ``_act``),
    scaled by the drive's slope response and the site's surface, and not at all when the LIDAR
    proves the rover stood still. The beacons feed the tracker; a goal-vector layout's visits are
    inferred from the goal jumping while it was close.
    """

    def _reset_sensing(self) -> None:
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
        self._vec_prev: tuple[float, float, float] | None = None
        self.vector_visits = 0
        self.vector_jump = False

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


class ReactiveBaseline(Sensing, Navigation, BoundaryFollowing, StagnationEscape, HazardReflex,
                       ThreePointTurn):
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
        """Forget the episode: every part's state back to the start (run_episode calls it)."""
        self._reset_sensing()
        self._reset_navigation()
        self._reset_following()
        self._reset_escape()
        self._reset_hazard()
        self._reset_turn()
        self._path: list[tuple[float, float]] = []
        self._path_t = -1.0
        self._searching_home = False
        self._reset_scenario()

    def _reset_scenario(self) -> None:
        """Subclass hook: scenario state."""

    def _act(self, v: float, omega: float) -> np.ndarray:
        """Normalised action; remembers the commanded speed for the odometry."""
        v = max(0.0, min(self.v_max, v))
        self._last_v = v
        return np.array([v / self.v_max, max(-1.0, min(1.0, omega / self.omega_max))])

    # -- the policy -----------------------------------------------------------------------------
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
