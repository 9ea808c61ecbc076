"""What a sensor-only heuristic remembers: all of it built from the observation vector.

* ``ObservationDecoder``: reads an observation by the layout's input names (LIDAR sectors or
  rays pooled to sectors, compass, beacon pairs or goal vector, tilt, hazard);
* ``DeadReckoning``: the pose in the odometry frame, the compass heading integrated with the
  speed commanded;
* ``Breadcrumbs``: the cells driven through, and the shortest way back over them;
* ``FreeSpaceMap``: a short-memory map of free space carved from the LIDAR sectors;
* ``TargetTracker``: bearings, estimated positions and inferred visits from the beacons.

None of them ever sees the env; ``sim.heuristics.base.Sensing`` feeds them each step.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from sim.heuristics.angles import DIRECTIONS, TWO_PI, wrap, wrap_array
from sim.layout import TILT_FULL_SCALE_DEG, SensorLayout
from sim.lidar import sector_index
from sim.sensors import BEACON_RADIUS_M
from sim.worlds.features import slope_traction

RAY_POOL_SECTORS = 72  # a full-ray layout is pooled to 5 degree sectors (min range)
BREADCRUMB_CELL_M = 0.5
MAP_RES_M = 0.1
MAP_CARVE_M = 4.0  # carving radius (the toroidal window is 4x as wide: stale cells are forgotten before aliasing)
MAP_MEMORY_S = 3.0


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
        self.angles = wrap_array(np.arange(self.sectors) * self.width)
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
