"""Bit-for-bit equality of simulator outputs, shared by the engine and on-board-input tests."""

from __future__ import annotations

import math

import numpy as np


def same_bits(a: object, b: object) -> bool:
    """Equal in every bit and type (floats by ``float.hex``, arrays by bytes, dicts in order)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same_bits(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_bits(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return a.hex() == b.hex() or (math.isnan(a) and math.isnan(b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    return a == b
