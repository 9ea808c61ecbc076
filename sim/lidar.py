"""2-D LIDAR: 720 rays over 360 degrees, ranges normalised to [0, 1], optional sector pooling.

Two implementations that must agree (tests check 1 mm on every ray):

* ``FastLidar`` — the one the env uses. By default its scans run in a small compiled C kernel
  (``sim/native/lidar_kernel.c``, built on first use by ``sim/native/build.py``) that performs
  the numpy caster's floating-point operations one by one in the same order, so it returns the
  same bits (tests/sim/test_sim_lidar_native.py compares them); it exists because the numpy
  caster below is bound by numpy call overhead (~65 us a scan, the kernel ~10 us).
  ``ROVER_NATIVE=0``, ``FastLidar(..., native=False)`` or a machine without a C compiler (one
  warning) use the numpy caster: vectorised ray casting against the world's segment list. Each segment is only tested against the rays inside the angle it subtends from
  the rover (plus one ray either side), and segments that cannot be within range of the rover's
  grid cell are never looked at (a per-world table of 1 m cells, each built on the first scan
  from it and cached), so a scan costs one to three thousand ray-segment tests instead of
  rays x segments. A scan is a fixed number of numpy calls on small arrays, so the code is
  written for few calls, not few flops. ``rays_needed``
  computes only the rays a pruned controller reads (a dense rays x segments test, cheaper still
  when they are few); ``scan_many`` batches poses. See docs/performance.md, section 4.
* ``pymunk_scan`` — the reference: one ``space.segment_query_first`` per ray, about 2 ms a
  scan, far too slow for evolution but independent of the fast code.

Ray 0 points along the heading; ray k is k * 360/rays degrees counter-clockwise from it.

Exactness: every range the fast caster returns is computed with the same floating-point
operations, in the same order, as the first numpy version of this module (rotation into the
rover frame, ``t = (a x e) / (d x e)``, the same hit test), so observations are bit-identical to
it; the speed-ups only change *which* ray-segment pairs are looked at, and only ever drop pairs
that cannot hit within range. The native kernel repeats those operations in scalar C (no FMA
contraction, no fast-math); its ray windows use libm's ``atan2`` where numpy may use a SIMD
``arctan2`` that differs in the last bit, which can only move a window edge across the spare
ray that cannot be hit. The kernel's argument and output buffers are per caster, behind a lock,
so threads sharing a caster cannot corrupt each other's scans.
"""

from __future__ import annotations

import ctypes
import math
import struct
import threading
import warnings

import numpy as np
import pymunk

from sim import native as _native
from sim.rover import SENSOR_FILTER

# Rows (ay, -ax, by, -bx) of a segment block, from rows (ax, ay, bx, by): the second half of the
# rotation into the rover frame (see ``FastLidar._rotate``); negation is exact.
_SWAP = np.array([1, 0, 3, 2])
_SWAP_SIGN = np.array([[1.0], [-1.0], [1.0], [-1.0]])
# Box edges straight into an (8, 4K) block (``FastLidar._box_block``): row r, column 4k + e is
# sign_c * centre + sign_h * half of box k, i.e. +-(centre +- half), which rounds exactly as
# ``box_segments`` (centre + sign * half) and its negation. _ROWS8 names the coordinate
# (ax, ay, bx, by) behind each of the 8 rows, _NEG8 the rows that are negated.
_EDGE = np.array([[-1, -1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, -1, -1]], dtype=np.float64)
_ROWS8 = np.array([0, 1, 2, 3, 1, 0, 3, 2])  # coordinate of (ax, ay, bx, by) behind each row
_NEG8 = np.array([1.0, 1.0, 1.0, 1.0, 1.0, -1.0, 1.0, -1.0])
_CACHE_LIMIT = 64
# Up to this many needed rays, each is tested against every segment of the cell (no windows to
# build); beyond it the windowed caster is cheaper (measured on the indoor floors).
_DENSE_MAX_RAYS = 96  # static grids kept per process (one per floor, like the env's world cache)


class _StaticGrid:
    """Per-floor table: for each square cell, the static segments that can be within range.

    A segment is kept for a cell unless its distance from the cell centre minus the cell's
    half-diagonal is at least the range (plus a millimetre): then no point of the cell is
    within range of it, so no ray cast from the cell can hit it before ``range_m`` and dropping
    it cannot change any range. Each cell's segments are kept as one contiguous (8, N) block
    (rows ax, ay, bx, by and ay, -ax, by, -bx) so a scan starts without a gather; cells with the
    same segment set share one block. The table is shared by every ``FastLidar`` on the same
    segments (the env rebuilds its sensors whenever the map changes).

    Cells are built lazily, on the first scan from them, and kept: a rover visits a small part
    of a big map, and building all 40 000 cells of the 200 m plant up front cost seconds at the
    first reset. A cell is built with exactly the arithmetic of the whole-table build
    (``build_all``, or ``lazy=False``), so it holds the same segments either way (tested).
    """

    # cells per vectorised batch of ``build_all`` (bounds the (cells, segments) temporaries)
    _BATCH = 2048

    def __init__(self, static: np.ndarray, range_m: float, cell_m: float, lazy: bool = True) -> None:
        self.static = static
        self.cell_m = float(cell_m)
        self.range_m = float(range_m)
        if len(static):
            self.x0 = float(min(static[:, 0].min(), static[:, 2].min()))
            self.y0 = float(min(static[:, 1].min(), static[:, 3].min()))
            x1 = float(max(static[:, 0].max(), static[:, 2].max()))
            y1 = float(max(static[:, 1].max(), static[:, 3].max()))
        else:
            self.x0 = self.y0 = x1 = y1 = 0.0
        self.nx = max(1, math.ceil((x1 - self.x0) / self.cell_m))
        self.ny = max(1, math.ceil((y1 - self.y0) / self.cell_m))
        self.everything = self._blocks(np.arange(len(static)))
        # per segment, for the cell tests: start, direction, squared length (1 where degenerate)
        s = static
        self._ax, self._ay = s[:, 0], s[:, 1]
        self._ex, self._ey = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]
        length2 = self._ex * self._ex + self._ey * self._ey
        self._safe = np.where(length2 > 0.0, length2, 1.0)
        self._shared: dict[bytes, np.ndarray] = {}
        # None: not built yet (with no segments at all every cell is the empty block)
        self.cells: list[np.ndarray | None] = [None if len(static) else self.everything] * (self.nx * self.ny)
        # for the native kernel: (address, columns, off_grid) of each cell's block once looked up
        # (the blocks live as long as this table, so their addresses stay valid)
        self._refs: list[tuple[int, int, bool] | None] = [None] * (self.nx * self.ny)
        self._everything_ref = (self.everything.ctypes.data, self.everything.shape[1], True)
        if not lazy:
            self.build_all()

    def _blocks(self, keep: np.ndarray) -> np.ndarray:
        block = self.static[keep].T
        return np.ascontiguousarray(np.concatenate((block, block[_SWAP] * _SWAP_SIGN)))

    def blocks(self, x: float, y: float) -> np.ndarray:
        """(8, N) block of the segments that matter around (x, y): rows ax, ay, bx, by and
        ay, -ax, by, -bx (the second four feed the sine half of the rotation)."""
        fi = (x - self.x0) / self.cell_m
        fj = (y - self.y0) / self.cell_m
        if not (0.0 <= fi < self.nx and 0.0 <= fj < self.ny):  # (NaN lands here too)
            return self.everything  # outside the floor's bounding box: no culling
        k = int(fj) * self.nx + int(fi)
        block = self.cells[k]
        if block is None:
            block = self._build(np.array([k]))[0]
        return block

    def __getstate__(self) -> dict:
        # block addresses are only valid in this process, for these very arrays: not pickled/copied
        state = self.__dict__.copy()
        del state["_refs"], state["_everything_ref"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._refs = [None] * (self.nx * self.ny)
        self._everything_ref = (self.everything.ctypes.data, self.everything.shape[1], True)

    def native_block(self, x: float, y: float) -> tuple[int, int, bool]:
        """(address, columns, off_grid) of ``blocks(x, y)``: the same cell, without numpy calls."""
        fi = (x - self.x0) / self.cell_m
        fj = (y - self.y0) / self.cell_m
        if not (0.0 <= fi < self.nx and 0.0 <= fj < self.ny):  # (NaN lands here too)
            return self._everything_ref
        k = int(fj) * self.nx + int(fi)
        ref = self._refs[k]
        if ref is None:
            block = self.cell(k)
            # ``FastLidar`` culls whenever the block is ``everything`` (no static segments at all)
            ref = self._refs[k] = (block.ctypes.data, block.shape[1], block is self.everything)
        return ref

    def cell(self, k: int) -> np.ndarray:
        """Block of cell ``k`` (row-major, ``nx`` cells a row), built now if it was not yet."""
        block = self.cells[k]
        return self._build(np.array([k]))[0] if block is None else block

    def build_all(self) -> list[np.ndarray]:
        """Build every cell not built yet (the eager table); returns the cells."""
        missing = np.array([k for k, block in enumerate(self.cells) if block is None], dtype=np.intp)
        for lo in range(0, missing.size, self._BATCH):
            self._build(missing[lo:lo + self._BATCH])
        return self.cells

    def _build(self, index: np.ndarray) -> list[np.ndarray]:
        """Build (and keep) the cells of ``index``: one vectorised test of cells x segments."""
        jj, ii = np.divmod(index, self.nx)
        cx = (self.x0 + (ii + 0.5) * self.cell_m)[:, None]
        cy = (self.y0 + (jj + 0.5) * self.cell_m)[:, None]
        ax, ay, ex, ey = self._ax, self._ay, self._ex, self._ey
        t = np.clip(((cx - ax) * ex + (cy - ay) * ey) / self._safe, 0.0, 1.0)
        dist = np.hypot(ax + t * ex - cx, ay + t * ey - cy)
        keep = dist - self.cell_m * math.sqrt(0.5) < self.range_m + 1e-3
        shared = self._shared
        built = []
        for k, row in zip(index.tolist(), keep, strict=True):
            key = np.packbits(row).tobytes()
            block = shared.get(key)
            if block is None:
                block = shared[key] = self._blocks(np.flatnonzero(row))
            self.cells[k] = block
            built.append(block)
        return built


_GRIDS: dict[tuple[bytes, float, float], _StaticGrid] = {}


def _static_grid(static: np.ndarray, range_m: float, cell_m: float) -> _StaticGrid:
    key = (static.tobytes(), float(range_m), float(cell_m))
    grid = _GRIDS.get(key)
    if grid is None:
        if len(_GRIDS) >= _CACHE_LIMIT:
            _GRIDS.pop(next(iter(_GRIDS)))
        grid = _GRIDS[key] = _StaticGrid(static, range_m, cell_m)
    return grid


class FastLidar:
    """Batched ray caster over static segments plus per-scan dynamic segments."""

    def __init__(self, static_segments: np.ndarray, rays: int = 720, range_m: float = 10.0,
                 cell_m: float = 1.0, native: bool | None = None) -> None:
        """``native``: None uses the compiled kernel unless ``ROVER_NATIVE=0`` or it cannot be
        built (then the numpy code, after one warning); False forces numpy; True requires the
        kernel (RuntimeError if it cannot be loaded, unless ``ROVER_NATIVE=0``)."""
        self.rays = int(rays)
        self.range_m = float(range_m)
        self.static = np.ascontiguousarray(static_segments, dtype=np.float64).reshape(-1, 4)
        self.range_m2 = self.range_m * self.range_m
        self.step = 2.0 * math.pi / self.rays
        self.inv_step = 1.0 / self.step
        self.rel_angles = np.arange(self.rays) * self.step
        self.cos = np.cos(self.rel_angles)
        self.sin = np.sin(self.rel_angles)
        # Ray indices of the candidate pairs lie in [-n/2 - 1, n + 1]: shifted by n they index
        # these tripled tables directly, and the three thirds of the output fold with a minimum,
        # which is cheaper than a modulo over every pair.
        n = self.rays
        self._cos3 = np.tile(self.cos, 3)
        self._sin3 = np.tile(self.sin, 3)
        self._arange = np.arange(8 * n)
        self._grid = _static_grid(self.static, self.range_m, cell_m)
        self._v8 = np.empty((8, 1))
        self._cs8 = np.empty((8, 1))
        self._box_tables: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._needed_key: object = None
        self._needed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._kernel: _NativeKernel | None = None
        if native is None or native:
            lib = _kernel_library()  # None when ROVER_NATIVE=0, it cannot be built, or its self-test fails
            if lib is not None:
                self._kernel = _NativeKernel(self, lib)
            elif native and _native.enabled():
                raise RuntimeError("native LIDAR kernel requested but it could not be built or loaded")

    @property
    def native(self) -> bool:
        """Whether scans run in the compiled kernel (the same bits as the numpy code either way)."""
        return self._kernel is not None

    def __getstate__(self) -> dict:
        # the kernel (ctypes library, buffers, lock) stays in this process; a copy or an unpickled
        # caster attaches its own (or uses numpy where the kernel is not available)
        state = self.__dict__.copy()
        state["_kernel"] = self._kernel is not None
        return state

    def __setstate__(self, state: dict) -> None:
        native = state.pop("_kernel")
        self.__dict__.update(state)
        self._kernel = None
        if native:
            lib = _kernel_library()
            if lib is not None:
                self._kernel = _NativeKernel(self, lib)

    # ---- public -------------------------------------------------------------------------------
    def scan(self, x: float, y: float, theta: float, dynamic_segments: np.ndarray | None = None,
             rays_needed: np.ndarray | None = None, dynamic_boxes: np.ndarray | None = None) -> np.ndarray:
        """Distances in metres along every ray (``range_m`` where nothing is hit).

        ``rays_needed`` (indices, or a boolean mask over the rays) restricts the work to those
        rays, for controllers that read only some inputs; the other rays read ``range_m``. The
        rays that are computed have exactly the values of a full scan. ``dynamic_boxes`` (rows
        cx, cy, half_w, half_h) is the same as passing ``box_segments(dynamic_boxes)`` as
        dynamic segments, without building them (the env's patrolling boxes).

        The compiled kernel (``native``) and the numpy code return the same bits.
        """
        if self._kernel is not None:
            return self._kernel.scan(x, y, theta, dynamic_segments, rays_needed, dynamic_boxes)
        return self._scan_numpy(x, y, theta, dynamic_segments, rays_needed, dynamic_boxes)

    def _scan_numpy(self, x: float, y: float, theta: float, dynamic_segments: np.ndarray | None,
                    rays_needed: np.ndarray | None, dynamic_boxes: np.ndarray | None) -> np.ndarray:
        idx = dx = dy = None
        if rays_needed is not None:
            idx, dx, dy = self._rays(rays_needed)
        dense = idx is not None and idx.size <= _DENSE_MAX_RAYS
        F, ia_ib = self._rotate(x, y, theta, dynamic_segments, dynamic_boxes, angles=not dense)
        out = np.full(self.rays, self.range_m)
        if F.shape[1] == 0:
            return out
        if dense:
            return self._dense(F, idx, dx, dy, out)
        return self._windows(F, ia_ib, out, idx)

    def scan_many(self, poses: np.ndarray, dynamic_segments: np.ndarray | None = None) -> np.ndarray:
        """Scans from many poses at once, (P, 3) rows (x, y, theta) -> (P, rays) distances.

        For lock-step evaluation of a population (one rover per genome): a single scan is a
        fixed number of numpy calls on ~1000 ray-segment pairs, so its cost is call overhead;
        batching P scans pays that overhead once. Row p equals ``scan(*poses[p], dyn_p)`` bit for
        bit. ``dynamic_segments`` is (M, 4) shared by every pose, or (P, M, 4), one set per pose
        (each rover's patrolling boxes keep their own schedule).
        """
        if self._kernel is not None:
            return self._kernel.scan_many(poses, dynamic_segments)
        return self._scan_many_numpy(poses, dynamic_segments)

    def _scan_many_numpy(self, poses: np.ndarray, dynamic_segments: np.ndarray | None) -> np.ndarray:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        count = poses.shape[0]
        n = self.rays
        x = poses[:, 0:1]
        y = poses[:, 1:2]
        # math.cos/sin like ``scan``: numpy's vectorised cos may differ from libm in the last bit
        c = np.array([math.cos(t) for t in poses[:, 2]])[:, None]
        s = np.array([math.sin(t) for t in poses[:, 2]])[:, None]
        st = self.static
        if dynamic_segments is not None and np.size(dynamic_segments):
            dyn = np.asarray(dynamic_segments, dtype=np.float64)
            dyn = np.broadcast_to(dyn.reshape(-1, 4)[None], (count, dyn.reshape(-1, 4).shape[0], 4)) \
                if dyn.ndim <= 2 else dyn.reshape(count, -1, 4)
            segs = np.concatenate((np.broadcast_to(st[None], (count,) + st.shape), dyn), axis=1)
        else:
            segs = np.broadcast_to(st[None], (count,) + st.shape)
        px = segs[:, :, 0] - x
        py = segs[:, :, 1] - y
        qx = segs[:, :, 2] - x
        qy = segs[:, :, 3] - y
        ax = c * px + s * py
        ay = c * py - s * px
        bx = c * qx + s * qy
        by = c * qy - s * qx
        ex = bx - ax
        ey = by - ay
        # the original range cull: closest point of the segment farther than the range
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.minimum(np.maximum(-(ax * ex + ay * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        cx = ax + t * ex
        cy = ay + t * ey
        near = np.flatnonzero(cx * cx + cy * cy < self.range_m2)
        out = np.full(count * n, self.range_m)
        if near.size == 0:
            return out.reshape(count, n)
        base = (near // ax.shape[1]) * n  # first output slot of each segment's pose
        ax, ay, bx, by = ax.ravel()[near], ay.ravel()[near], bx.ravel()[near], by.ravel()[near]
        ex, ey = ex.ravel()[near], ey.ravel()[near]
        ia = np.arctan2(ay, ax) * self.inv_step
        ib = np.arctan2(by, bx) * self.inv_step
        diff = np.mod(ib - ia + 0.5 * n, n) - 0.5 * n
        lo = np.where(diff >= 0.0, ia, ib)
        k0 = np.floor(lo).astype(np.intp)
        counts = np.ceil(lo + np.abs(diff)).astype(np.intp) - k0 + 1
        total = int(counts.sum())
        seg = np.repeat(np.arange(near.size), counts)
        first = np.cumsum(counts) - counts
        ray = np.repeat(k0 - first, counts)
        ray += np.arange(total)
        ray %= n
        dx = self.cos[ray]
        dy = self.sin[ray]
        den = dx * ey[seg]
        den -= dy * ex[seg]
        axe = (ax * ey - ay * ex)[seg]
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.divide(axe, den, out=axe)
            num = ax[seg] * dy
            num -= ay[seg] * dx
            uu = np.divide(num, den, out=num)
        hit = uu >= 0.0
        hit &= uu <= 1.0
        hit &= tt >= 0.0
        ray += base[seg]
        np.minimum.at(out, ray[hit], tt[hit])
        return out.reshape(count, n)

    # ---- internals ----------------------------------------------------------------------------
    def _rotate(self, x: float, y: float, theta: float, dynamic: np.ndarray | None,
                boxes: np.ndarray | None = None, angles: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Segments in the rover frame as rows (ax, ay, ex, ey, a x e), plus endpoint angles.

        The arithmetic is the original one: ``ax = c*px + s*py``, ``ay = c*py - s*px`` (written
        as ``+ s*(-px)``, exact), ``e = b - a``, ``a x e = ax*ey - ay*ex``.
        """
        block = self._grid.blocks(x, y)
        off_grid = block is self._grid.everything
        extra = []
        if dynamic is not None and len(dynamic):
            d = np.asarray(dynamic, dtype=np.float64).reshape(-1, 4).T
            extra.append(np.concatenate((d, d[_SWAP] * _SWAP_SIGN)))
        if boxes is not None and len(boxes):
            extra.append(self._box_block(boxes))
        if extra:
            block = np.concatenate([block, *extra], axis=1)
        c, s = math.cos(theta), math.sin(theta)
        v8, cs8 = self._v8, self._cs8  # (8, 1) buffers: no array built from lists per scan
        v8[:, 0] = (x, y, x, y, y, -x, y, -x)
        cs8[:4] = c
        cs8[4:] = s
        r = np.subtract(block, v8)
        r *= cs8
        F = np.empty((5, r.shape[1]))
        np.add(r[:4], r[4:], out=F[:4])  # rows ax, ay, bx, by
        # endpoint angles before b is turned into e = b - a in place
        ia_ib = np.arctan2(F[1:4:2], F[0:4:2]) if angles else None
        F[2:4] -= F[:2]
        np.subtract(F[0] * F[3], F[1] * F[2], out=F[4])
        if off_grid or theta != theta:
            # off the floor's grid (or a NaN heading): the original closest-point range cull, which
            # also drops what non-finite coordinates make of the segments
            ax, ay, ex, ey = F[0], F[1], F[2], F[3]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                t = np.minimum(np.maximum(-(ax * ex + ay * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                cx = ax + t * ex
                cy = ay + t * ey
                near = np.flatnonzero(cx * cx + cy * cy < self.range_m2)
            F = F[:, near]
            if ia_ib is not None:
                ia_ib = ia_ib[:, near]
        if ia_ib is not None:
            ia_ib *= self.inv_step
        return F, ia_ib

    def _box_block(self, boxes: np.ndarray) -> np.ndarray:
        """(8, 4K) block of the edges of K boxes (cx, cy, half_w, half_h), no (K*4, 4) detour."""
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        k = boxes.shape[0]
        tables = self._box_tables.get(k)
        if tables is None:
            # flat index of each block entry's centre and half-size, and their signs
            rows = _ROWS8[:, None, None]
            box = np.arange(k)[None, :, None]
            coord = np.broadcast_to(rows % 2, (8, k, 4))  # 0: x, 1: y
            centre = (4 * box + coord).reshape(8, -1)
            half = (4 * box + 2 + coord).reshape(8, -1)
            sign_h = (_EDGE.T[_ROWS8][:, None, :] * _NEG8[:, None, None]).repeat(k, axis=1).reshape(8, -1)
            sign_c = np.broadcast_to(_NEG8[:, None], (8, 4 * k))
            tables = self._box_tables[k] = (centre, half, np.ascontiguousarray(sign_c), sign_h)
        centre, half, sign_c, sign_h = tables
        flat = boxes.ravel()
        out = flat[centre] * sign_c
        out += flat[half] * sign_h
        return out

    def _rays(self, rays_needed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices, cos, sin) of the needed rays, cached for the last mask seen: the env passes
        the same one every step. The cache compares contents, so a mask edited in place is seen."""
        mask = np.asarray(rays_needed)
        key = (mask.dtype.str, mask.shape, mask.tobytes())
        if key == self._needed_key and self._needed is not None:
            return self._needed
        if mask.dtype == bool:
            if mask.shape != (self.rays,):
                raise ValueError(f"rays_needed mask has shape {mask.shape}, expected ({self.rays},)")
            idx = np.flatnonzero(mask)
        else:
            idx = np.unique(mask.astype(np.intp).ravel() % self.rays)
        self._needed_key = key
        self._needed = (idx, self.cos[idx][:, None], self.sin[idx][:, None])
        mask_u8 = np.zeros(self.rays, dtype=np.uint8)
        mask_u8[idx] = 1
        self._needed_native = (np.ascontiguousarray(idx, dtype=np.int64), mask_u8)  # for the kernel
        return self._needed

    def _dense(self, F: np.ndarray, idx: np.ndarray, dx: np.ndarray, dy: np.ndarray,
               out: np.ndarray) -> np.ndarray:
        """Every needed ray against every segment of the cell: no windows to build."""
        ax, ay, ex, ey, axe = F
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = axe / den
            uu = (ax * dy - ay * dx) / den
        hit = (uu >= 0.0) & (uu <= 1.0) & (tt >= 0.0)
        best = np.where(hit, tt, np.inf).min(axis=1)
        # + 0.0 makes a -0.0 range (a pose on a segment) +0.0: which zero a SIMD min reduction keeps
        # on a tie differs between CPUs, and the kernel must match it bit for bit on every one
        best += 0.0
        out[idx] = np.minimum(best, self.range_m)
        return out

    def _windows(self, F: np.ndarray, ia_ib: np.ndarray, out: np.ndarray,
                 idx: np.ndarray | None) -> np.ndarray:
        """Each segment against the rays inside the angle it subtends, plus one either side."""
        n = self.rays
        ia, ib = ia_ib
        diff = ib - ia
        diff += 0.5 * n
        np.mod(diff, n, out=diff)
        diff -= 0.5 * n
        lo = np.where(diff >= 0.0, ia, ib)
        k0 = np.floor(lo)
        counts_f = np.ceil(np.abs(diff, out=diff).__iadd__(lo))
        counts_f -= k0
        counts_f += 1.0
        counts = counts_f.astype(np.intp)
        first = np.cumsum(counts)
        total = int(first[-1])
        first -= counts
        k0 += n  # shift into the tripled tables
        ray = np.repeat(k0.astype(np.intp) - first, counts)
        ray += self._arange[:total] if total <= self._arange.size else np.arange(total)
        # segment columns repeated window by window: block copies, cheaper than a gather
        ax, ay, ex, ey, axe = np.repeat(F, counts, axis=1)
        if idx is not None:  # keep only the pairs of needed rays
            need3 = np.zeros(3 * n, dtype=bool)
            need3[idx], need3[idx + n], need3[idx + 2 * n] = True, True, True
            keep = need3[ray]
            ray, ax, ay, ex, ey, axe = ray[keep], ax[keep], ay[keep], ex[keep], ey[keep], axe[keep]
        dx = self._cos3[ray]
        dy = self._sin3[ray]
        den = dx * ey
        den -= dy * ex
        # ray: t * d; segment: a + u * e;  t = (a x e) / (d x e),  u = (a x d) / (d x e)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.divide(axe, den, out=axe)
            ax *= dy
            ay *= dx
            ax -= ay
            uu = np.divide(ax, den, out=ax)
        hit = uu >= 0.0
        hit &= uu <= 1.0
        hit &= tt >= 0.0
        out3 = np.full(3 * n, self.range_m)
        np.minimum.at(out3, ray[hit], tt[hit])
        np.minimum(out3[:n], out3[n:2 * n], out=out)
        np.minimum(out, out3[2 * n:], out=out)
        return out


# The kernel's argument block (``rl_args`` in sim/native/lidar_kernel.c): 8-byte fields only,
# pointers as unsigned 64-bit integers. Per scan: x, y, c, s, block, nblock, dyn, ndyn, boxes,
# nbox, flags; per caster: mask, idx, nidx, cos, sin, rays, out, range_m, range_m2, inv_step.
_ARGS_SCAN = struct.Struct("=4dQqQqQqq")
_ARGS_CONST = struct.Struct("=QQqQQqQ3d")
_MODE_DENSE, _MODE_MASKED = 2, 1


_SELF_TESTED: dict[int, tuple[ctypes.CDLL, bool]] = {}
_SELF_TEST_LOCK = threading.Lock()


def _kernel_library() -> ctypes.CDLL | None:
    """The compiled kernel, once it has reproduced the numpy caster's bits here (or None).

    Why a self-test: bit-identity rests on the platform and compiler doing plain IEEE double
    arithmetic (no x87 excess precision, no contraction). Each process checks a few dozen scans
    of a synthetic room, every mode, against the numpy code once (~15 ms) and falls back to
    numpy, with one warning, if any bit differs.
    """
    lib = _native.load("lidar_kernel")
    if lib is None:
        return None
    with _SELF_TEST_LOCK:
        done = _SELF_TESTED.get(id(lib))
        if done is None or done[0] is not lib:
            ok = _self_test(lib)
            if not ok:
                warnings.warn("rover-toolkit: the native LIDAR kernel does not reproduce the numpy caster's "
                              "bits on this platform; using the numpy code", RuntimeWarning, stacklevel=3)
            done = _SELF_TESTED[id(lib)] = (lib, ok)
    return lib if done[1] else None


def _self_test(lib: ctypes.CDLL) -> bool:
    """Native vs numpy, bit for bit, on a synthetic room: full scans, boxes, dynamic segments,
    both ``rays_needed`` modes, off-grid and NaN-heading poses, and ``scan_many``."""
    rng = np.random.default_rng(20260)
    walls = np.array([[0, 0, 12, 0], [12, 0, 12, 9], [12, 9, 0, 9], [0, 9, 0, 0], [3, 2, 7, 6.5],
                      [8.5, 1, 8.5, 5], [2, 7, 5, 7.5]], dtype=np.float64)
    slow = FastLidar(walls, 720, 6.0, native=False)
    fast = FastLidar(walls, 720, 6.0, native=False)
    fast._kernel = _NativeKernel(fast, lib)
    boxes = np.array([[6.0, 7.5, 0.3, 0.4], [10.0, 3.0, 0.5, 0.25]])
    segs = box_segments(boxes[:1])
    poses = np.column_stack([rng.uniform(-1, 13, 16), rng.uniform(-1, 10, 16), rng.uniform(-7, 7, 16)])
    poses = np.concatenate((poses, [[4.0, 4.0, float("nan")], [30.0, 4.0, 0.5]]))
    few, many = np.zeros(720, dtype=bool), rng.random(720) < 0.5  # (masks: dense and windowed modes)
    few[::48] = True
    try:
        with np.errstate(all="ignore"):
            for x, y, theta in poses:
                for kw in ({}, {"dynamic_boxes": boxes}, {"dynamic_segments": segs, "dynamic_boxes": boxes},
                           {"dynamic_boxes": boxes, "rays_needed": few}, {"dynamic_boxes": boxes, "rays_needed": many}):
                    a, b = fast.scan(x, y, theta, **kw), slow.scan(x, y, theta, **kw)
                    if not np.array_equal(a.view(np.int64), b.view(np.int64)):
                        return False
            a, b = fast.scan_many(poses, segs), slow.scan_many(poses, segs)
            return bool(np.array_equal(a.view(np.int64), b.view(np.int64)))
    except (ValueError, MemoryError, RuntimeError):
        return False


def _check(status: int) -> None:
    """The kernel's status as the numpy code's exceptions (0: fine)."""
    if status == -1:
        raise MemoryError("lidar kernel: out of memory")
    if status:
        # where the numpy caster's np.repeat fails on the NaN window of a non-finite segment
        raise ValueError("non-finite segment coordinates (a NaN ray window): the numpy caster "
                         "raises here too")


class _NativeKernel:
    """``FastLidar.scan`` / ``scan_many`` in C (sim/native/lidar_kernel.c), same bits as numpy.

    Why this shape: a ctypes call costs ~0.3 us with a few pointer arguments but ~2 us with
    sixteen mixed ones, and taking an array's address (``.ctypes.data``) ~1 us. So the scan's
    arguments go into one preallocated block with a single ``struct.pack_into``, the cells'
    block addresses are looked up once per cell (``_StaticGrid.native_block``), dynamic segments
    and boxes are copied as bytes into a buffer whose address is known, and the result comes
    back in a fixed buffer, copied out (callers keep scans). A lock keeps threads that share a
    caster from overwriting each other's buffers.
    """

    def __init__(self, lidar: FastLidar, lib: ctypes.CDLL) -> None:
        self.lidar = lidar
        self._scan_fn = lib.rl_scan
        self._scan_fn.argtypes = [ctypes.c_void_p]
        self._scan_fn.restype = ctypes.c_int
        self._many_fn = lib.rl_scan_many
        i64, dbl, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
        self._many_fn.argtypes = [ptr, i64, ptr, i64, ptr, i64, i64, ptr, ptr, i64, dbl, dbl, dbl, ptr]
        self._many_fn.restype = ctypes.c_int
        size = int(lib.rl_args_size())
        if size != _ARGS_SCAN.size + _ARGS_CONST.size:
            raise RuntimeError(f"lidar kernel argument block is {size} bytes, expected "
                               f"{_ARGS_SCAN.size + _ARGS_CONST.size}")
        self._args = ctypes.create_string_buffer(size)
        self._args_addr = ctypes.addressof(self._args)
        n = lidar.rays
        self._out = np.empty(n)
        self._cos = np.ascontiguousarray(lidar.cos, dtype=np.float64)
        self._sin = np.ascontiguousarray(lidar.sin, dtype=np.float64)
        self._extra_cap = 0
        self._grow(64)
        self._needed_for: object = None
        self._lock = threading.Lock()
        self._set_const(0, 0, 0)

    def _grow(self, doubles: int) -> None:
        """Room for ``doubles`` float64 of dynamic segments and boxes (kept alive here)."""
        cap = max(doubles, 2 * self._extra_cap)
        self._extra = np.empty(cap)
        self._extra_addr = self._extra.ctypes.data
        self._extra_bytes = memoryview(self._extra).cast("B")
        self._extra_cap = cap

    def _set_const(self, mask_addr: int, idx_addr: int, nidx: int) -> None:
        lidar = self.lidar
        _ARGS_CONST.pack_into(self._args, _ARGS_SCAN.size, mask_addr, idx_addr, nidx, self._cos.ctypes.data,
                              self._sin.ctypes.data, lidar.rays, self._out.ctypes.data, lidar.range_m,
                              lidar.range_m2, lidar.inv_step)

    def scan(self, x: float, y: float, theta: float, dynamic: np.ndarray | None, rays_needed: np.ndarray | None,
             boxes: np.ndarray | None) -> np.ndarray:
        lidar = self.lidar
        addr, ncols, off_grid = lidar._grid.native_block(x, y)
        c, s = math.cos(theta), math.sin(theta)
        dyn_bytes = box_bytes = b""
        if dynamic is not None and len(dynamic):
            dyn_bytes = np.asarray(dynamic, dtype=np.float64).reshape(-1, 4).tobytes()
        if boxes is not None and len(boxes):
            box_bytes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4).tobytes()
        nd, nb = len(dyn_bytes), len(box_bytes)
        with self._lock:
            mode = 0
            if rays_needed is not None:
                needed = lidar._rays(rays_needed)  # the same cache (and errors) as the numpy path
                mode = _MODE_DENSE if needed[0].size <= _DENSE_MAX_RAYS else _MODE_MASKED
                if self._needed_for is not needed:
                    self._needed_for = needed
                    idx64, mask = lidar._needed_native
                    self._set_const(mask.ctypes.data, idx64.ctypes.data, idx64.size)
            flags = (1 if off_grid or theta != theta else 0) | (mode << 1)
            if nd + nb:
                if nd + nb > 8 * self._extra_cap:
                    self._grow((nd + nb) // 8)
                self._extra_bytes[:nd] = dyn_bytes
                self._extra_bytes[nd:nd + nb] = box_bytes
            base = self._extra_addr
            _ARGS_SCAN.pack_into(self._args, 0, x, y, c, s, addr, ncols, base, nd // 32, base + nd, nb // 32, flags)
            _check(self._scan_fn(self._args_addr))
            return self._out.copy()

    def scan_many(self, poses: np.ndarray, dynamic_segments: np.ndarray | None) -> np.ndarray:
        lidar = self.lidar
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        count = poses.shape[0]
        pcs = np.empty((count, 4))
        pcs[:, :2] = poses[:, :2]
        # math.cos/sin like ``scan``: numpy's vectorised cos may differ from libm in the last bit
        pcs[:, 2] = [math.cos(t) for t in poses[:, 2]]
        pcs[:, 3] = [math.sin(t) for t in poses[:, 2]]
        stride = ndyn = 0
        dyn = np.empty((0, 4))
        if dynamic_segments is not None and np.size(dynamic_segments):
            dyn = np.asarray(dynamic_segments, dtype=np.float64)
            if dyn.ndim <= 2:
                dyn = np.ascontiguousarray(dyn.reshape(-1, 4))
                ndyn = dyn.shape[0]
            else:
                dyn = np.ascontiguousarray(dyn.reshape(count, -1, 4))
                ndyn = dyn.shape[1]
                stride = 4 * ndyn
        out = np.empty((count, lidar.rays))
        static = lidar.static
        if self._many_fn(pcs.ctypes.data, count, static.ctypes.data, static.shape[0], dyn.ctypes.data, ndyn,
                         stride, self._cos.ctypes.data, self._sin.ctypes.data, lidar.rays, lidar.range_m,
                         lidar.range_m2, lidar.inv_step, out.ctypes.data) != 0:
            _check(-2)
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
