"""2-D LIDAR: 720 rays over 360 degrees, ranges normalised to [0, 1], optional sector pooling.

Two implementations that must agree (tests check 1 mm on every ray):

* ``FastLidar`` — the one the env uses. Vectorised numpy ray casting against the world's
  segment list. Each segment is only tested against the rays inside the angle it subtends from
  the rover (plus one ray either side), and segments farther than the range are dropped, so a
  scan costs one to three thousand ray-segment tests instead of rays x segments: about 75 us
  for 720 rays on the indoor floors (``python -m sim.speed``).
* ``pymunk_scan`` — the reference: one ``space.segment_query_first`` per ray, about 2 ms a
  scan (25-30x slower), far too slow for evolution but independent of the fast code.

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
        self.range_m2 = self.range_m * self.range_m
        self.step = 2.0 * math.pi / self.rays
        self.inv_step = 1.0 / self.step
        self.rel_angles = np.arange(self.rays) * self.step
        self.cos = np.cos(self.rel_angles)
        self.sin = np.sin(self.rel_angles)

    def scan(self, x: float, y: float, theta: float, dynamic_segments: np.ndarray | None = None) -> np.ndarray:
        """Distances in metres along every ray (``range_m`` where nothing is hit).

        A scan is one to three thousand ray-segment pairs, so the cost is numpy call overhead:
        the code favours few calls over few flops.
        """
        segs = self.static if dynamic_segments is None or len(dynamic_segments) == 0 else np.concatenate(
            (self.static, dynamic_segments), axis=0)
        # endpoints in the rover frame (x forward, y left): ray directions are then a fixed table
        c, s = math.cos(theta), math.sin(theta)
        px = segs[:, 0] - x
        py = segs[:, 1] - y
        qx = segs[:, 2] - x
        qy = segs[:, 3] - y
        ax = c * px + s * py
        ay = c * py - s * px
        bx = c * qx + s * qy
        by = c * qy - s * qx
        ex = bx - ax
        ey = by - ay
        # drop segments wholly out of range (closest point farther than the range)
        t = np.minimum(np.maximum(-(ax * ex + ay * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        cx = ax + t * ex
        cy = ay + t * ey
        near = np.flatnonzero(cx * cx + cy * cy < self.range_m2)
        out = np.full(self.rays, self.range_m)
        if near.size == 0:
            return out
        ax, ay, ex, ey = ax[near], ay[near], ex[near], ey[near]
        # angular interval each segment subtends, in units of ray index
        n = self.rays
        ia = np.arctan2(ay, ax) * self.inv_step
        ib = np.arctan2(by[near], bx[near]) * self.inv_step
        diff = np.mod(ib - ia + 0.5 * n, n) - 0.5 * n
        lo = np.where(diff >= 0.0, ia, ib)
        k0 = np.floor(lo).astype(np.int64)
        counts = np.ceil(lo + np.abs(diff)).astype(np.int64) - k0 + 1
        total = int(counts.sum())
        seg = np.repeat(np.arange(near.size), counts)
        first = np.cumsum(counts) - counts
        ray = np.repeat(k0 - first, counts)
        ray += np.arange(total)
        ray %= n
        dx = self.cos[ray]
        dy = self.sin[ray]
        sex = ex[seg]
        sey = ey[seg]
        den = dx * sey - dy * sex
        # ray: t * d; segment: a + u * e;  t = (a x e) / (d x e),  u = (a x d) / (d x e)
        axe = (ax * ey - ay * ex)[seg]
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = axe / den
            uu = (ax[seg] * dy - ay[seg] * dx) / den
        hit = (uu >= 0.0) & (uu <= 1.0) & (tt >= 0.0)
        np.minimum.at(out, ray[hit], tt[hit])
        return out


# edge k of a box as (ax, ay, bx, by) = centre + sign * half-size, counter-clockwise
_BOX_SIGNS = np.array([[-1, -1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, -1, -1]], dtype=np.float64)


def box_segments(boxes: np.ndarray) -> np.ndarray:
    """Edges of axis-aligned boxes given as rows (cx, cy, half_w, half_h)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    centre = boxes[:, [0, 1, 0, 1]]
    half = boxes[:, [2, 3, 2, 3]]
    return (centre[:, None, :] + _BOX_SIGNS[None, :, :] * half[:, None, :]).reshape(-1, 4)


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


def sector_index(rays: int, sectors: int) -> tuple[np.ndarray, np.ndarray]:
    """(ray order, sector starts) for ``np.minimum.reduceat``: sector 0 centred on the heading."""
    half = int(round(rays / (2.0 * sectors)))
    order = (np.arange(rays) - half) % rays
    bounds = np.round(np.arange(sectors) * (rays / sectors)).astype(np.int64)
    return order, bounds


def pool_sectors(distances: np.ndarray, sectors: int) -> np.ndarray:
    """Minimum over ``sectors`` equal sectors, sector 0 centred on the heading, counter-clockwise."""
    order, bounds = sector_index(distances.shape[-1], sectors)
    return np.minimum.reduceat(distances[..., order], bounds, axis=-1)
