"""The indoor planner: the research's greedy "nearest unvisited target room, then home", privileged.

It cheats on purpose (privileged map knowledge) so the results table has an upper-ish
reference row: it reads the floor plan, plans on a 0.25 m grid that avoids debris and fire and
prefers the middle of corridors, and follows the plan with a pursuit controller. It also knows
where the patrolling obstacle will be and waits rather than cross in front of it.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from sim.worlds.grid import RESOLUTION_M, OccupancyGrid, distance_field, world_grid
from sim.worlds.world import Rect, World

PLAN_CLEARANCE_M = 0.42
WALL_COMFORT_M = 0.8  # cells closer than this to a wall cost more, keeping paths centred
LOOKAHEAD_CELLS = 4
FRONT_CONE_RAD = math.radians(50.0)
SLOW_SPEED = 0.25  # a hit below 0.5 m/s is a collision, not a severe one
WAIT_HORIZON_S = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5)
SIGHT_CLEARANCE_M = 0.32
RECOVERY_S = 2.5
STAGNATION_WARNING_S = 1.0
MAX_WAIT_S = 2.0  # never wait long enough to be ended as stuck (5 s)


class GreedyRoomHeuristic:
    """``policy(obs) -> action`` for ``RoverIndoor-v0`` that plans on the env's world directly."""

    # tuning the field-scenario subclasses override (open ground, scattered rubble)
    front_cone_rad: float = FRONT_CONE_RAD  # obstacles in this cone ahead slow the rover
    unstick_speed: float = SLOW_SPEED  # ground speed kept when about to be ended as stuck
    plan_clearances: tuple[float, ...] = (PLAN_CLEARANCE_M, 0.36)  # tried in turn until all is reachable
    # when about to be ended as stuck, also steer away from where the rover was 5 s ago, if that
    # way is open (a U-turn round a pile can bring it back to the same spot within the window)
    unstick_away: bool = False
    stagnation_warning_s: float = STAGNATION_WARNING_S

    def __init__(self, env: gym.Env, speed: float = 0.8, resolution: float = RESOLUTION_M,
                 bounded_fields: bool = False) -> None:
        """``resolution`` is the planning grid's (large outdoor maps plan on a coarser one);
        ``bounded_fields`` stops each Dijkstra once the rover's cell is settled (plus slack),
        which keeps re-planning cheap on large maps; the indoor defaults plan the full floor.
        """
        self.env = env
        self.speed = float(speed)
        self.resolution = float(resolution)
        self.bounded_fields = bool(bounded_fields)
        self.world: World | None = None
        self._goal_key: tuple[bool, ...] | None = None
        self._field: np.ndarray | None = None
        self._front: np.ndarray | None = None
        self._rays = 0
        self._physics: object | None = None

    def reset(self) -> None:
        """Start an episode on the env's current world (run_episode calls it after env.reset)."""
        base = self.env.unwrapped
        if self.world is not base.world:
            self._plan_world(base.world)
        self._physics = base.physics
        self._goal_key = None
        self._field = None
        self._waiting_since: float | None = None
        self._ignore_until = 0.0
        self._recover_until = -10.0
        self._recover_heading = 0.0

    def _plan_world(self, world: World) -> None:
        """Grids and costs that depend only on the floor plan (kept while the world repeats)."""
        self.world = world
        grid = None
        for clearance in self.plan_clearances:
            grid = self._make_grid(clearance)
            if self._all_reachable(grid):
                break
        self.grid = grid
        comfort = self._make_grid(WALL_COMFORT_M).free
        cost = np.where(comfort, 1.0, 3.0)
        for obstacle in self.world.obstacles:
            lane = Rect(min(obstacle.a[0], obstacle.b[0]) - obstacle.half_w - 0.5,
                        min(obstacle.a[1], obstacle.b[1]) - obstacle.half_h - 0.5,
                        max(obstacle.a[0], obstacle.b[0]) + obstacle.half_w + 0.5,
                        max(obstacle.a[1], obstacle.b[1]) + obstacle.half_h + 0.5)
            rows, cols = grid.cells_in(lane)
            cost[rows, cols] += 4.0
        self.cost = cost
        # straight-line shortcuts are allowed through cells the body clears with a small margin
        # (always on the fine grid: a coarse planning grid would let sight lines clip corners)
        self.sight_grid = self._make_grid(SIGHT_CLEARANCE_M, RESOLUTION_M)
        self.sight = self.sight_grid.free

    def _make_grid(self, clearance: float, resolution: float | None = None) -> OccupancyGrid:
        """Free space for planning: static geometry, fire, and whatever ``_blocked_rects`` adds."""
        grid = world_grid(self.world, clearance, block_fire=True,
                          resolution=self.resolution if resolution is None else resolution)
        for rect in self._blocked_rects():
            grid.block_rect(rect.x0 - clearance, rect.y0 - clearance, rect.x1 + clearance, rect.y1 + clearance)
        return grid

    def _blocked_rects(self) -> list[Rect]:
        """Extra solid rectangles to plan around (scenario subclasses: closed gates)."""
        return []

    def _all_reachable(self, grid: OccupancyGrid) -> bool:
        start = grid.nearest_free(*grid.cell(self.world.start[0], self.world.start[1]))
        reach = grid.flood(start)
        return all(reach[grid.cells_in(zone.shrunk(0.5))].any() for zone in self.world.targets)

    def _goal_zones(self, base: gym.Env) -> tuple[object, list[Rect]]:
        """(key, zones): the zones to head for now; the field is recomputed when the key changes."""
        visited = base.visited
        key = tuple(bool(v) for v in visited)
        zones = [z.shrunk(0.6) for z, done in zip(self.world.targets, visited, strict=True) if not done]
        if not zones:
            zone = self.world.start_zone
            zones = [Rect(zone.x0 + 0.5, zone.y0 + 0.4, zone.x1 - 0.4, zone.y1 - 0.4)]
        return key, zones

    def _goal_field(self, base: gym.Env, row: int, col: int) -> np.ndarray:
        key, zones = self._goal_zones(base)
        stale = (self.bounded_fields and self._field is not None
                 and not np.isfinite(self._field[row, col]) and self.grid.free[row, col])
        if key != self._goal_key or stale:
            sources = []
            for zone in zones:
                rows, cols = self.grid.cells_in(zone)
                rr, cc = np.nonzero(self.grid.free[rows, cols])
                sources.extend(zip((rr + rows.start).tolist(), (cc + cols.start).tolist(), strict=True))
            if not sources:  # a zone smaller than a planning cell: its nearest free cell
                for zone in zones:
                    sources.append(self.grid.nearest_free(*self.grid.cell(*zone.centre)))
            if self.bounded_fields:
                self._field = distance_field(self.grid.free, self.cost, sources,
                                             stop_at=self.grid.nearest_free(row, col))
            else:
                self._field = distance_field(self.grid.free, self.cost, sources)
            self._goal_key = key
        return self._field

    def _lookahead(self, field: np.ndarray, row: int, col: int, x: float, y: float) -> tuple[int, int]:
        """Farthest cell down the field, within LOOKAHEAD_CELLS, in straight sight of the rover."""
        chain = self._descent(field, row, col)
        for cell in reversed(chain):
            if self._in_sight(x, y, *self.grid.centre(*cell)):
                return cell
        return chain[min(1, len(chain) - 1)]

    def _in_sight(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.08) + 1)
        for k in range(n + 1):
            f = k / n
            r, c = self.sight_grid.cell(x0 + f * (x1 - x0), y0 + f * (y1 - y0))
            if not self.sight[r, c]:
                return False
        return True

    def _descent(self, field: np.ndarray, row: int, col: int) -> list[tuple[int, int]]:
        rows, cols = field.shape
        chain = [(row, col)]
        for _ in range(LOOKAHEAD_CELLS):
            best, best_val = (row, col), field[row, col]
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    nr, nc = row + dr, col + dc
                    if (dr or dc) and 0 <= nr < rows and 0 <= nc < cols and field[nr, nc] < best_val:
                        best, best_val = (nr, nc), field[nr, nc]
            if best == (row, col):
                break
            row, col = best
            chain.append(best)
        return chain

    def _obstacle_ahead(self, x: float, y: float, heading: float, clocks: list[float]) -> bool:
        for obstacle, clock in zip(self.world.obstacles, clocks, strict=True):
            for dt in WAIT_HORIZON_S:
                ox, oy = obstacle.position(clock + dt)
                reach = self.speed * dt
                rx, ry = x + reach * math.cos(heading), y + reach * math.sin(heading)
                if max(abs(ox - rx) - obstacle.half_w, abs(oy - ry) - obstacle.half_h) < 0.45:
                    return True
        return False

    def _safe_speed(self, base: gym.Env) -> float:
        """Slow down when anything is close ahead (reads the raw LIDAR, whatever the layout)."""
        ranges = base.sensors.last_ranges
        if self._front is None or self._front.size == 0 or len(ranges) != self._rays:
            self._rays = len(ranges)
            angles = np.arange(self._rays) * (2.0 * math.pi / self._rays)
            angles = (angles + math.pi) % (2.0 * math.pi) - math.pi
            self._front = np.nonzero(np.abs(angles) <= self.front_cone_rad)[0]
            self._cos = np.cos(angles[self._front])
        ahead = float(np.min(ranges[self._front] * self._cos)) - 0.25
        return max(SLOW_SPEED, min(self.speed, 0.9 * (ahead - 0.15)))

    def _away(self, base: gym.Env, x: float, y: float, theta: float, v: float, omega: float
              ) -> tuple[float, float]:
        """Steer away from the start of the stagnation window when that direction is open."""
        x0, y0 = base.stagnation.history[0]
        if math.hypot(x - x0, y - y0) < 1e-6:
            return v, omega
        bearing = math.atan2(y - y0, x - x0)
        ranges = base.sensors.last_ranges
        n = len(ranges)
        k = int(round(((bearing - theta) % (2.0 * math.pi)) / (2.0 * math.pi) * n)) % n
        span = max(1, n // 24)
        if float(np.min(np.take(ranges, range(k - span, k + span + 1), mode="wrap"))) < 1.5:
            return v, omega
        error = (bearing - theta + math.pi) % (2.0 * math.pi) - math.pi
        return (max(v, self.unstick_speed) if abs(error) < 0.9 else 0.15,
                max(-1.0, min(1.0, 2.5 * error / (0.5 * math.pi))))

    def _about_to_stagnate(self, base: gym.Env, x: float, y: float) -> bool:
        """True when, a second from now, the env would see under 0.5 m of travel in 5 s."""
        detector = base.stagnation
        history = detector.history
        warning = max(1, int(round(self.stagnation_warning_s / base.control_dt)))
        if detector.steps_since_goal < detector.window - warning or not history:
            return False
        x0, y0 = history[min(warning, len(history) - 1)]
        return math.hypot(x - x0, y - y0) < detector.min_displacement + 0.15

    def _open_heading(self, base: gym.Env, bearing: float) -> float:
        """World heading of the open direction (over 1.2 m free) closest to ``bearing``."""
        ranges = base.sensors.lidar_ranges(base.physics)
        theta = base.physics.rover.pose[2]
        angles = theta + np.arange(len(ranges)) * (2.0 * math.pi / len(ranges))
        open_ = ranges > 1.2
        if not open_.any():
            return float(angles[int(np.argmax(ranges))])
        off = np.abs((angles - bearing + math.pi) % (2.0 * math.pi) - math.pi)
        off[~open_] = np.inf
        return float(angles[int(np.argmin(off))])

    def _recover(self, base: gym.Env, theta: float) -> np.ndarray:
        error = (self._recover_heading - theta + math.pi) % (2.0 * math.pi) - math.pi
        omega = max(-1.0, min(1.0, 2.5 * error / (0.5 * math.pi)))
        v = 0.3 if abs(error) < 0.25 else 0.0
        return self._command(base, v, omega)

    @staticmethod
    def _command(base: gym.Env, v: float, omega: float) -> np.ndarray:
        """Normalised action for a wanted ground speed ``v``.

        The field scenarios scale the set-point by the ground's traction (``base.traction``), so
        the command is divided by it (capped at full throttle); indoors traction is 1.
        """
        traction = getattr(base, "traction", 1.0)
        if traction != 1.0:
            return np.array([min(1.0, v / (base.limits.v_max * traction)), omega])
        return np.array([v / base.limits.v_max, omega])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        base = self.env.unwrapped
        if self._physics is not base.physics:  # the env was reset without telling us
            self.reset()
        x, y, theta = base.physics.rover.pose
        row, col = self.grid.cell(x, y)
        field = self._goal_field(base, row, col)
        if not np.isfinite(field[row, col]):
            finite = np.isfinite(field)
            rr, cc = np.nonzero(finite)
            if rr.size == 0:
                return np.zeros(2)
            k = int(np.argmin((rr - row) ** 2 + (cc - col) ** 2))
            row, col = int(rr[k]), int(cc[k])
        tr, tc = self._lookahead(field, row, col, x, y)
        tx, ty = self.grid.centre(tr, tc)
        bearing = math.atan2(ty - y, tx - x)
        now = base.physics.time
        if base.physics.rover.monitor.touching and now >= self._recover_until + 1.0:
            # scraping something: turn towards open space near the wanted bearing, then drive out
            self._recover_until = now + RECOVERY_S
            self._recover_heading = self._open_heading(base, bearing)
        if now < self._recover_until:
            return self._recover(base, theta)
        error = (bearing - theta + math.pi) % (2.0 * math.pi) - math.pi
        omega = max(-1.0, min(1.0, 2.5 * error / (0.5 * math.pi)))
        if abs(error) > 0.7:
            v = 0.0
        else:
            v = self.speed * max(0.0, math.cos(error)) ** 2
        if v > 0.0:
            v = min(v, self._safe_speed(base))
        if self._about_to_stagnate(base, x, y):
            v = max(v, self.unstick_speed)  # keep moving, even on a wide turn: being ended as stuck is worse
            if self.unstick_away:
                v, omega = self._away(base, x, y, theta, v, omega)
        elif v > 0.0 and self._should_wait(base, x, y, theta, now):
            v = 0.0
        return self._command(base, v, omega)

    def _should_wait(self, base: gym.Env, x: float, y: float, theta: float, now: float) -> bool:
        """Let the patrolling box pass, but never for more than MAX_WAIT_S at a time."""
        if now < self._ignore_until or not self._obstacle_ahead(x, y, theta, base.physics.obstacle_clocks):
            self._waiting_since = None
            return False
        if self._waiting_since is None:
            self._waiting_since = now
        if now - self._waiting_since < MAX_WAIT_S:
            return True
        self._ignore_until = now + 3.0  # waited long enough: go, and do not wait again right away
        self._waiting_since = None
        return False

