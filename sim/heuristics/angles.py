"""Angles and the candidate headings every sensor-only heuristic chooses among.

The free-space map measures free travel along these 72 headings and the navigation picks one of
them, so both share this one table (5 degrees apart, world frame) and its index function.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
DIRECTIONS = np.radians(np.arange(-180.0, 180.0, 5.0))  # candidate headings, world frame
STEP_RAD = math.radians(5.0)


def wrap(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def wrap_array(angles: np.ndarray) -> np.ndarray:
    """``wrap`` for an array of angles."""
    return (angles + math.pi) % TWO_PI - math.pi


def dir_index(angle: float) -> int:
    """Index into ``DIRECTIONS`` of the candidate heading nearest ``angle``."""
    return int(round((wrap(angle) + math.pi) / STEP_RAD)) % len(DIRECTIONS)
