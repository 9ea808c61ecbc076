"""2-D LIDAR: 720 rays over 360 degrees, ranges normalised to [0, 1], optional sector pooling.

Two implementations that must agree (tests check 1 mm on every ray):

* ``FastLidar`` — the one the env uses. Vectorised numpy ray casting against the world's
  segment list. Each segment is only tested against the rays inside the angle it subtends from
  the rover (plus one ray either side), and segments farther than the range are dropped, so a
  scan costs a few thousand ray-segment tests instead of rays x segments.
* ``pymunk_scan`` — the reference: one ``space.segment_query_first`` per ray, about 3-4 ms a
  scan, far too slow for evolution but independent of the fast code.

Ray 0 points along the heading; ray k is k * 360/rays degrees counter-clockwise from it.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from sim.rover import SENSOR_FILTER


class FastLidar:
    """Batched ray caster over static segments plus per-scan dynamic segments."""

    def __init__(self, static_segments: np.ndarray, rays: int = 720, range_m: float = 10.0) -> None:
        self.rays = int(rays)
        self.range_m = float(range_m)
        self.static = np.ascontiguousarray(static_segments, dtype=np.float64).reshape(-1, 4)
        self.step = 2.0 * math.pi / self.rays
        self.rel_angles = np.arange(self.rays) * self.step

    def scan(self, x: float, y: float, theta: float, dynamic_segments: np.ndarray | None = None) -> np.ndarray:
        """Distances in metres along every ray (``range_m`` where nothing is hit)."""
        segs = self.static if dynamic_segments is None or len(dynamic_segments) == 0 else np.concatenate(
            (self.static, dynamic_segments), axis=0)
        ax = segs[:, 0] - x
        ay = segs[:, 1] - y
        ex = segs[:, 2] - segs[:, 0]
        ey = segs[:, 3] - segs[:, 1]
        # drop segments wholly out of range (closest point farther than the range)
        length2 = ex * ex + ey * ey
        t = np.clip(-(ax * ex + ay * ey) / length2, 0.0, 1.0)
        cx = ax + t * ex
        cy = ay + t * ey
        near = cx * cx + cy * cy < self.range_m * self.range_m
        ax, ay, ex, ey = ax[near], ay[near], ex[near], ey[near]
        out = np.full(self.rays, self.range_m)
        if ax.size == 0:
            return out
        # angular interval each segment subtends, in units of ray index (relative to the heading)
        n = self.rays
        ia = (np.arctan2(ay, ax) - theta) / self.step
        ib = (np.arctan2(ay + ey, ax + ex) - theta) / self.step
        diff = np.mod(ib - ia + 0.5 * n, n) - 0.5 * n
        lo = np.where(diff >= 0.0, ia, ib)
        k0 = np.floor(lo).astype(np.int64)
        counts = np.ceil(lo + np.abs(diff)).astype(np.int64) - k0 + 1
        total = int(counts.sum())
        seg = np.repeat(np.arange(ax.size), counts)
        first = np.cumsum(counts) - counts
        ray = np.mod(np.repeat(k0 - first, counts) + np.arange(total), n)
        angles = self.rel_angles[ray] + theta
        dx = np.cos(angles)
        dy = np.sin(angles)
        sex = ex[seg]
        sey = ey[seg]
        sax = ax[seg]
        say = ay[seg]
        den = dx * sey - dy * sex
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (sax * sey - say * sex) / den
            uu = (sax * dy - say * dx) / den
        hit = (tt >= 0.0) & (uu >= 0.0) & (uu <= 1.0)
        np.minimum.at(out, ray[hit], tt[hit])
        return out


def box_segments(boxes: np.ndarray) -> np.ndarray:
    """Edges of axis-aligned boxes given as rows (cx, cy, half_w, half_h)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    cx, cy, hw, hh = boxes.T
    x0, x1, y0, y1 = cx - hw, cx + hw, cy - hh, cy + hh
    edges = np.stack([
        np.stack([x0, y0, x1, y0], axis=1), np.stack([x1, y0, x1, y1], axis=1),
        np.stack([x1, y1, x0, y1], axis=1), np.stack([x0, y1, x0, y0], axis=1),
    ], axis=1)
    return edges.reshape(-1, 4)


def pymunk_scan(space: pymunk.Space, x: float, y: float, theta: float, rays: int = 720,
                range_m: float = 10.0, shape_filter: pymunk.ShapeFilter = SENSOR_FILTER) -> np.ndarray:
    """Reference scan: one pymunk segment query per ray (slow; for tests and benchmarks)."""
    out = np.full(rays, float(range_m))
    step = 2.0 * math.pi / rays
    for k in range(rays):
        angle = theta + k * step
        end = (x + range_m * math.cos(angle), y + range_m * math.sin(angle))
        info = space.segment_query_first((x, y), end, 0.0, shape_filter)
        if info is not None:
            out[k] = info.alpha * range_m
    return out


def pool_sectors(distances: np.ndarray, sectors: int) -> np.ndarray:
    """Minimum over ``sectors`` equal sectors, sector 0 centred on the heading, counter-clockwise."""
    n = distances.shape[-1]
    half = int(round(n / (2.0 * sectors)))
    rolled = np.roll(distances, half, axis=-1)
    bounds = np.round(np.arange(sectors) * (n / sectors)).astype(np.int64)
    return np.minimum.reduceat(rolled, bounds, axis=-1)
