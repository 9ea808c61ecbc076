"""Shared fixtures of the numerics tests: input sets that cover the special cases every time."""

from __future__ import annotations

import math
import random
import struct

import pytest

SPECIALS64 = [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, -5e-324, 2.2250738585072014e-308,
              1.7976931348623157e308, -1.7976931348623157e308, 709.782712893384, 709.7827128933841,
              -745.1332191019411, -745.1332191019412, -746.0, 1e-300, 1e-7, 1.0, -1.0, 0.5, 60.0, -60.0,
              22.0, 19.1, 2**-27, 2**-28, 0.7853981633974483, 1.5707963267948966, 3.141592653589793,
              math.sqrt(0.5), math.sqrt(2.0)]


def random_doubles(n: int, seed: int) -> list[float]:
    """Activation-range uniforms, log-uniform magnitudes and raw bit patterns."""
    rng = random.Random(seed)
    xs = [rng.uniform(-60.0, 60.0) for _ in range(n)]
    xs += [rng.choice((-1.0, 1.0)) * 10 ** rng.uniform(-12, 4) for _ in range(n // 2)]
    xs += [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(n // 4)]
    return xs


@pytest.fixture(scope="session")
def inputs64() -> list[float]:
    return SPECIALS64 + random_doubles(4000, seed=11)


@pytest.fixture(autouse=True, scope="session")
def _quick_arithmetic_selftest() -> object:
    """verify_mode on a Cortex-M board runs the arithmetic self-test (300,000 operations, cached per
    toolchain under build/); these tests keep it to 5,000 so that a fresh checkout stays fast."""
    import os

    mp = pytest.MonkeyPatch()
    if "ROVER_SELFTEST_COUNT" not in os.environ:
        mp.setenv("ROVER_SELFTEST_COUNT", "5000")
    yield
    mp.undo()
