"""Top-down RGB picture of a world with plain numpy (no display, no matplotlib state)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from sim.rover import ROVER_LENGTH_M, ROVER_WIDTH_M
from sim.worlds.world import Rect, World

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PIXELS_PER_M = 10

COLOURS = {
    "floor": (245, 245, 240),
    "target": (150, 220, 150),
    "visited": (60, 160, 60),
    "fire": (250, 140, 90),
    "start": (150, 180, 250),
    "debris": (140, 100, 60),
    "wall": (30, 30, 30),
    "obstacle": (120, 120, 140),
    "rover": (200, 30, 30),
    "trail": (230, 90, 90),
    "gravel": (215, 205, 185),
    "concrete": (235, 235, 235),
}


class _Canvas:
    def __init__(self, width_m: float, height_m: float, scale: int) -> None:
        self.scale = scale
        self.h = int(math.ceil(height_m * scale))
        self.w = int(math.ceil(width_m * scale))
        self.img = np.empty((self.h, self.w, 3), dtype=np.uint8)
        self.img[:] = COLOURS["floor"]

    def _px(self, x: float, y: float) -> tuple[int, int]:
        return int(x * self.scale), self.h - 1 - int(y * self.scale)

    def rect(self, r: Rect, colour: tuple[int, int, int]) -> None:
        c0, r1 = self._px(r.x0, r.y0)
        c1, r0 = self._px(r.x1, r.y1)
        self.img[max(r0, 0):max(r1 + 1, 0), max(c0, 0):max(c1 + 1, 0)] = colour

    def line(self, x0: float, y0: float, x1: float, y1: float, colour: tuple[int, int, int],
             thick: int = 1) -> None:
        n = int(max(abs(x1 - x0), abs(y1 - y0)) * self.scale * 2) + 2
        xs = np.linspace(x0, x1, n) * self.scale
        ys = self.h - 1 - np.linspace(y0, y1, n) * self.scale
        for dx in range(-(thick // 2), thick - thick // 2):
            cols = np.clip(xs.astype(int) + dx, 0, self.w - 1)
            rows = np.clip(ys.astype(int), 0, self.h - 1)
            self.img[rows, cols] = colour
            rows = np.clip(ys.astype(int) + dx, 0, self.h - 1)
            self.img[rows, np.clip(xs.astype(int), 0, self.w - 1)] = colour

    def oriented_box(self, x: float, y: float, theta: float, length: float, width: float,
                     colour: tuple[int, int, int]) -> None:
        reach = 0.5 * math.hypot(length, width)
        c0, r1 = self._px(x - reach, y - reach)
        c1, r0 = self._px(x + reach, y + reach)
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, self.h - 1), min(c1, self.w - 1)
        if r0 > r1 or c0 > c1:
            return
        cols, rows = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
        px = (cols + 0.5) / self.scale - x
        py = (self.h - 1 - rows + 0.5) / self.scale - y
        along = px * math.cos(theta) + py * math.sin(theta)
        across = -px * math.sin(theta) + py * math.cos(theta)
        mask = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
        self.img[rows[mask], cols[mask]] = colour


def _ground(canvas: _Canvas, world: World) -> None:
    """Surfaces (roads over gravel) and terrain shading: darker is lower ground."""
    if world.surfaces:
        canvas.img[:] = COLOURS["gravel"]
        for surface in world.surfaces:
            canvas.rect(surface.rect, COLOURS.get(surface.kind, COLOURS["floor"]))
    if world.terrain is not None:
        s = canvas.scale
        xs = (np.arange(canvas.w) + 0.5) / s
        ys = (canvas.h - 1 - np.arange(canvas.h) + 0.5) / s
        step = max(1, s // 2)  # shading at 2 px/m is plenty
        height = world.terrain.height(*np.meshgrid(xs[::step], ys[::step]))
        height = np.repeat(np.repeat(height, step, axis=0), step, axis=1)[: canvas.h, : canvas.w]
        shade = np.clip(1.0 + 0.06 * height, 0.75, 1.15)
        canvas.img[:] = np.clip(canvas.img * shade[..., None], 0, 255).astype(np.uint8)


def _disc(canvas: _Canvas, cx: float, cy: float, r: float, colour: tuple[int, int, int]) -> None:
    s = canvas.scale
    c0, r1 = canvas._px(cx - r, cy - r)
    c1, r0 = canvas._px(cx + r, cy + r)
    r0, c0 = max(r0, 0), max(c0, 0)
    r1, c1 = min(r1, canvas.h - 1), min(c1, canvas.w - 1)
    if r0 > r1 or c0 > c1:
        return
    cols, rows = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
    inside = ((cols + 0.5) / s - cx) ** 2 + ((canvas.h - 1 - rows + 0.5) / s - cy) ** 2 <= r * r
    canvas.img[rows[inside], cols[inside]] = colour


def render_world(world: World, pose: tuple[float, float, float] | None = None,
                 visited: Sequence[bool] | None = None, obstacles: np.ndarray | None = None,
                 trail: Sequence[tuple[float, float]] | None = None,
                 scale: int = PIXELS_PER_M, time: float = 0.0) -> np.ndarray:
    """(H, W, 3) uint8 image, north up: ground, zones, walls, debris, obstacles, trail and rover.

    ``time`` places the drifting plumes of the field scenarios (the indoor floor has none).
    """
    canvas = _Canvas(world.width, world.height, scale)
    _ground(canvas, world)
    canvas.rect(world.start_zone, COLOURS["start"])
    for i, zone in enumerate(world.targets):
        done = visited is not None and bool(visited[i])
        canvas.rect(zone, COLOURS["visited" if done else "target"])
    for zone in world.hazards:
        canvas.rect(zone, COLOURS["fire"])
    for plume in world.plumes:
        _disc(canvas, *plume.centre(time), plume.radius, COLOURS["fire"])
    for rect in world.debris:
        canvas.rect(rect, COLOURS["debris"])
    for ax, ay, bx, by in world.walls:
        canvas.line(ax, ay, bx, by, COLOURS["wall"], thick=2)
    if obstacles is not None:
        for cx, cy, hw, hh in obstacles:
            canvas.rect(Rect(cx - hw, cy - hh, cx + hw, cy + hh), COLOURS["obstacle"])
    if trail is not None and len(trail) > 1:
        pts = np.asarray(trail, dtype=np.float64)
        cols = np.clip((pts[:, 0] * scale).astype(int), 0, canvas.w - 1)
        rows = np.clip(canvas.h - 1 - (pts[:, 1] * scale).astype(int), 0, canvas.h - 1)
        canvas.img[rows, cols] = COLOURS["trail"]
    if pose is not None:
        x, y, theta = pose
        canvas.oriented_box(x, y, theta, ROVER_LENGTH_M, ROVER_WIDTH_M, COLOURS["rover"])
        canvas.line(x, y, x + 0.5 * math.cos(theta), y + 0.5 * math.sin(theta), COLOURS["wall"])
    return canvas.img


def draw_world(ax: Axes, world: World, trajectory: np.ndarray | None = None,
               visited: Sequence[bool] | None = None) -> None:
    """Draw a world (and optionally an (N, >=2) trajectory) on a matplotlib Axes, metres as units.

    For evaluation plots; matplotlib is imported by the caller's choice of Axes, not here.
    """
    from matplotlib.patches import Rectangle

    def box(rect: Rect, colour: tuple[int, int, int], **kwargs: object) -> None:
        ax.add_patch(Rectangle((rect.x0, rect.y0), rect.x1 - rect.x0, rect.y1 - rect.y0,
                               facecolor=np.array(colour) / 255.0, edgecolor="none", **kwargs))

    box(world.start_zone, COLOURS["start"])
    for i, zone in enumerate(world.targets):
        done = visited is not None and bool(visited[i])
        box(zone, COLOURS["visited" if done else "target"])
    for zone in world.hazards:
        box(zone, COLOURS["fire"])
    for rect in world.debris:
        box(rect, COLOURS["debris"])
    for ax_, ay_, bx_, by_ in world.walls:
        ax.plot([ax_, bx_], [ay_, by_], color="black", linewidth=1.5)
    for obstacle in world.obstacles:
        (x0, y0), (x1, y1) = obstacle.a, obstacle.b
        ax.plot([x0, x1], [y0, y1], color=np.array(COLOURS["obstacle"]) / 255.0, linestyle=":", linewidth=1)
    if trajectory is not None and len(trajectory):
        traj = np.asarray(trajectory)
        ax.plot(traj[:, 0], traj[:, 1], color=np.array(COLOURS["rover"]) / 255.0, linewidth=1)
    ax.set_xlim(0.0, world.width)
    ax.set_ylim(0.0, world.height)
    ax.set_aspect("equal")
