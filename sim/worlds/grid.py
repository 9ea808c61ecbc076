"""Fine occupancy grid of a world: solvability checks for the generator, paths for the heuristic.

Walls are rasterised with the rover's clearance added, so a free cell is a place the rover's
centre can be without touching anything static. Fire zones can be treated as blocked to ask
"is the task solvable without walking through fire".
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable

import numpy as np

from sim.worlds.world import Rect, World

RESOLUTION_M = 0.25
ROVER_CLEARANCE_M = 0.35  # a bit over the 0.29 m half-diagonal of the 0.5 x 0.3 m body


class OccupancyGrid:
    """Boolean free-space grid (rows = y, cols = x) with cell centres at (i + 0.5) * resolution."""

    def __init__(self, width: float, height: float, resolution: float = RESOLUTION_M) -> None:
        self.resolution = resolution
        self.cols = int(np.ceil(width / resolution))
        self.rows = int(np.ceil(height / resolution))
        self.free = np.ones((self.rows, self.cols), dtype=bool)

    def _index_range(self, lo: float, hi: float, n: int) -> tuple[int, int]:
        """Cells whose centre lies in [lo, hi]."""
        r = self.resolution
        i0 = max(int(np.ceil(lo / r - 0.5)), 0)
        i1 = min(int(np.floor(hi / r - 0.5)), n - 1)
        return i0, i1 + 1

    def block_rect(self, x0: float, y0: float, x1: float, y1: float) -> None:
        c0, c1 = self._index_range(x0, x1, self.cols)
        r0, r1 = self._index_range(y0, y1, self.rows)
        if c0 < c1 and r0 < r1:
            self.free[r0:r1, c0:c1] = False

    def block_segments(self, segments: np.ndarray, clearance: float) -> None:
        """Block every cell within ``clearance`` of a segment (boxes around axis-aligned ones)."""
        for ax, ay, bx, by in np.asarray(segments, dtype=np.float64):
            if ax == bx or ay == by:
                self.block_rect(min(ax, bx) - clearance, min(ay, by) - clearance,
                                max(ax, bx) + clearance, max(ay, by) + clearance)
            else:
                self._block_general_segment(ax, ay, bx, by, clearance)

    def _block_general_segment(self, ax: float, ay: float, bx: float, by: float, clearance: float) -> None:
        # only cells inside the segment's bounding box grown by the clearance can be that close:
        # the same result as testing the whole grid, at a cost that does not grow with the map
        c0, c1 = self._index_range(min(ax, bx) - clearance, max(ax, bx) + clearance, self.cols)
        r0, r1 = self._index_range(min(ay, by) - clearance, max(ay, by) + clearance, self.rows)
        if c0 >= c1 or r0 >= r1:
            return
        xs = (np.arange(c0, c1) + 0.5) * self.resolution
        ys = (np.arange(r0, r1) + 0.5) * self.resolution
        px, py = np.meshgrid(xs, ys)
        ex, ey = bx - ax, by - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        dist = np.hypot(px - (ax + t * ex), py - (ay + t * ey))
        self.free[r0:r1, c0:c1] &= dist > clearance

    def cell(self, x: float, y: float) -> tuple[int, int]:
        r = self.resolution
        row = min(max(int(y / r), 0), self.rows - 1)
        col = min(max(int(x / r), 0), self.cols - 1)
        return row, col

    def centre(self, row: int, col: int) -> tuple[float, float]:
        return ((col + 0.5) * self.resolution, (row + 0.5) * self.resolution)

    def cells_in(self, rect: Rect) -> tuple[slice, slice]:
        c0, c1 = self._index_range(rect.x0, rect.x1, self.cols)
        r0, r1 = self._index_range(rect.y0, rect.y1, self.rows)
        return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))

    def nearest_free(self, row: int, col: int) -> tuple[int, int]:
        """The free cell closest to (row, col): the rover may stand a little inside a margin."""
        if self.free[row, col]:
            return row, col
        rows, cols = np.nonzero(self.free)
        k = int(np.argmin((rows - row) ** 2 + (cols - col) ** 2))
        return int(rows[k]), int(cols[k])

    def flood(self, seed: tuple[int, int]) -> np.ndarray:
        """Cells 4-connected to ``seed`` through free space.

        Alternates "fill every horizontal run touched" and "fill every vertical run touched";
        that converges in about as many rounds as the paths have turns, instead of one round
        per cell of path length.
        """
        reach = np.zeros_like(self.free)
        if not self.free[seed]:
            return reach
        rows_ids = _run_ids(self.free)
        cols_ids = np.ascontiguousarray(_run_ids(self.free.T).T)
        reach[seed] = True
        count = 1
        while True:
            for ids in (rows_ids, cols_ids):
                touched = np.zeros(int(ids.max()) + 1, dtype=bool)
                touched[ids[reach]] = True
                touched[0] = False  # id 0 marks blocked cells
                reach = touched[ids]
            new_count = int(np.count_nonzero(reach))
            if new_count == count:
                return reach
            count = new_count


def _run_ids(free: np.ndarray) -> np.ndarray:
    """Label each horizontal run of free cells with a unique id > 0 (0 for blocked cells)."""
    starts = free.copy()
    starts[:, 1:] &= ~free[:, :-1]
    return np.cumsum(starts.ravel()).reshape(free.shape) * free


_NEIGHBOURS = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
               (-1, -1, 2 ** 0.5), (-1, 1, 2 ** 0.5), (1, -1, 2 ** 0.5), (1, 1, 2 ** 0.5)]


def distance_field(free: np.ndarray, cost: np.ndarray, sources: Iterable[tuple[int, int]],
                   stop_at: tuple[int, int] | None = None, slack: float = 1.25,
                   margin: float = 40.0) -> np.ndarray:
    """Multi-source Dijkstra over 8-connected free cells; ``cost`` scales each cell's step length.

    Diagonal steps are allowed only when both adjacent straight cells are free, so a path never
    cuts a wall corner. With ``stop_at`` the search ends once every cell closer than
    ``slack * d(stop_at) + margin`` (in cells) is settled: enough for a rover at ``stop_at`` to
    descend the field, at a fraction of the cost on a large map (other cells stay inf).
    """
    rows, cols = free.shape
    dist = np.full(rows * cols, np.inf)
    free_flat = free.ravel().tolist()
    cost_flat = cost.ravel().tolist()
    heap: list[tuple[float, int]] = []
    for row, col in sources:
        idx = row * cols + col
        if free_flat[idx] and dist[idx] != 0.0:
            dist[idx] = 0.0
            heap.append((0.0, idx))
    heapq.heapify(heap)
    dist_list = dist.tolist()
    moves = [(dr * cols + dc, dr, dc, step) for dr, dc, step in _NEIGHBOURS]
    stop_idx = None if stop_at is None else stop_at[0] * cols + stop_at[1]
    limit = np.inf
    while heap:
        d, idx = heapq.heappop(heap)
        if d > dist_list[idx]:
            continue
        if d > limit:
            break
        if idx == stop_idx:
            limit = slack * d + margin
        row, col = divmod(idx, cols)
        for offset, dr, dc, step in moves:
            nr, nc = row + dr, col + dc
            if nr < 0 or nr >= rows or nc < 0 or nc >= cols:
                continue
            nidx = idx + offset
            if not free_flat[nidx]:
                continue
            if dr and dc and not (free_flat[idx + dr * cols] and free_flat[idx + dc]):
                continue
            nd = d + step * 0.5 * (cost_flat[idx] + cost_flat[nidx])
            if nd < dist_list[nidx]:
                dist_list[nidx] = nd
                heapq.heappush(heap, (nd, nidx))
    return np.array(dist_list).reshape(rows, cols)


def world_grid(world: World, clearance: float = ROVER_CLEARANCE_M, block_fire: bool = False,
               resolution: float = RESOLUTION_M) -> OccupancyGrid:
    """Free space of a world for the rover's centre, optionally with fire zones blocked."""
    grid = OccupancyGrid(world.width, world.height, resolution)
    grid.block_segments(world.static_segments(), clearance)
    for rect in world.debris:  # solid, not just its outline
        grid.block_rect(rect.x0 - clearance, rect.y0 - clearance, rect.x1 + clearance, rect.y1 + clearance)
    if block_fire:
        for zone in world.hazards:
            grid.block_rect(zone.x0 - 0.1, zone.y0 - 0.1, zone.x1 + 0.1, zone.y1 + 0.1)
    return grid
