"""argparse value types with bounds: an impossible argument is refused when it is parsed.

Why: a negative step count that is silently clamped, or a port that wraps to another one, runs
something the user did not ask for. Each type raises `argparse.ArgumentTypeError`, which the CLI
prints as one line with exit status 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["bounded_int", "bounded_float", "positive_int", "nonnegative_int"]


def bounded_int(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An int type accepting only [low, high] (either end open when None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if (low is not None and value < low) or (high is not None and value > high):
            if high is None:
                raise argparse.ArgumentTypeError(f"must be at least {low}, got {value}")
            if low is None:
                raise argparse.ArgumentTypeError(f"must be at most {high}, got {value}")
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def bounded_float(low: float | None = None, high: float | None = None, low_open: bool = False) -> Callable[[str], float]:
    """A finite float type accepting only [low, high] ((low, high] with `low_open`)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if low is not None and (value < low or (low_open and value == low)):
            raise argparse.ArgumentTypeError(f"{value:g} must be {'>' if low_open else '>='} {low:g}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{value:g} must be <= {high:g}")
        return value

    parse.__name__ = "number"
    return parse


positive_int = bounded_int(1)
nonnegative_int = bounded_int(0)
