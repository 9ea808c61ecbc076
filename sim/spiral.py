"""The square spiral both rescue baselines sweep along.

One generator for the planner (`sim.planners.rescue`, map frame, clipped to the map) and the
sensor-only heuristic (`sim.heuristics.rescue`, odometry frame, unbounded): the sweep pattern is
the research's, and two copies of it could drift apart. It lives outside both packages because
both use it, and a heuristic must import nothing of a planner's.
"""

from __future__ import annotations

# east, north, west, south: exact unit vectors, so straight legs stay exactly on the axes
_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def square_spiral(spacing: float, step: float, legs: int, origin: tuple[float, float] = (0.0, 0.0)
                  ) -> list[tuple[float, float]]:
    """Points every ``step`` along ``legs`` legs of a square spiral out of ``origin`` (not included).

    Legs go east, north, west, south with lengths 1, 1, 2, 2, 3, 3, ... times ``spacing``, so
    neighbouring lanes are ``spacing`` apart.
    """
    pts: list[tuple[float, float]] = []
    x, y = origin
    for k in range(legs):
        dx, dy = _DIRECTIONS[k % 4]
        length = (k // 2 + 1) * spacing
        n = max(1, int(round(length / step)))
        for i in range(1, n + 1):
            pts.append((x + dx * length * i / n, y + dy * length * i / n))
        x, y = x + dx * length, y + dy * length
    return pts
