"""Success rates with honest uncertainty: Wilson intervals and exact paired tests.

Why these two: a success rate over 50 or 100 maps is a binomial proportion, and at such sizes the
normal-approximation interval is wrong near 0 and 1 (it can leave [0, 1]); Wilson's score interval
is not. Two controllers evaluated on the *same* maps are paired observations: only the maps where
exactly one of them succeeds say anything about which is better, and the exact McNemar test (a
two-sided binomial sign test on those discordant maps) needs no large-sample assumption.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["wilson_interval", "mcnemar_exact", "PairedTest"]

Z95 = 1.959963984540054  # the 97.5% quantile of the standard normal


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (default 95%) for `successes` out of `trials`; (0, 1) when `trials` is 0."""
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    low, high = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        low = 0.0
    if successes == trials:
        high = 1.0
    return low, high


@dataclass(frozen=True)
class PairedTest:
    """An exact McNemar test between controllers A and B on the same maps."""

    a_only: int  # maps A succeeded on and B did not
    b_only: int
    both: int
    neither: int
    p_value: float  # two-sided

    def to_dict(self) -> dict[str, float | int]:
        return {"a_only": self.a_only, "b_only": self.b_only, "both": self.both, "neither": self.neither,
                "p_value": self.p_value}


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> PairedTest:
    """Exact two-sided McNemar test of paired successes `a[i]`, `b[i]` (the same map i)."""
    if len(a) != len(b):
        raise ValueError(f"paired samples differ in length ({len(a)} and {len(b)})")
    a_only = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    b_only = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    both = sum(1 for x, y in zip(a, b, strict=True) if x and y)
    n = a_only + b_only
    if n == 0:
        p = 1.0
    else:
        k = min(a_only, b_only)
        tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
        p = min(1.0, 2 * tail)
    return PairedTest(a_only, b_only, both, len(a) - a_only - b_only - both, p)
