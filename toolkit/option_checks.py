"""Rule tables for commands' numeric options, so every bad value is refused the same way.

Why a table rather than hand-written ifs: each error then names the flag the user typed, the rule
it broke and the value given, and a new option costs one line. `toolkit finetune` and `toolkit
baseline sac` validate through `check_rules`; `toolkit evolve`'s run spec (toolkit.spec) declares
its bounds with the same `KINDS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from toolkit.errors import ToolkitError

# (option attribute, flag, check, what the check demands)
Rule = tuple[str, str, Callable[[Any], bool], str]

KINDS: dict[str, Callable[[Any], bool]] = {
    "at least 1": lambda v: v >= 1,
    "at least 2": lambda v: v >= 2,
    "positive": lambda v: v > 0,
    "finite and positive": lambda v: math.isfinite(v) and v > 0,
    "non-negative": lambda v: v >= 0,
    "finite and non-negative": lambda v: math.isfinite(v) and v >= 0,
    "0 (off) or positive": lambda v: v >= 0,
    "0 (all rays) or positive": lambda v: v >= 0,
    "a probability in [0, 1]": lambda v: 0.0 <= v <= 1.0,
    "in [0, 1]": lambda v: 0.0 <= v <= 1.0,
}


def flag_of(attr: str) -> str:
    """The command-line flag of an options attribute (``max_time_s`` is ``--max-time``)."""
    return _FLAGS.get(attr) or "--" + attr.replace("_", "-")


_FLAGS = {"max_time_s": "--max-time", "lidar_range_m": "--lidar-range"}  # attributes with a unit suffix


def rules(kind: str, *attrs: str, optional: bool = False) -> tuple[Rule, ...]:
    """One rule per attribute, all of one `kind` (a key of the table above); `optional` lets None pass."""
    ok = KINDS[kind]
    check = (lambda v: v is None or ok(v)) if optional else ok
    return tuple((a, flag_of(a), check, kind) for a in attrs)


def check_rules(opts: Any, table: Iterable[Rule]) -> None:
    """Raise `ToolkitError` naming the first option of `opts` that breaks its rule."""
    for attr, flag, ok, must in table:
        value = getattr(opts, attr)
        if not ok(value):
            raise ToolkitError(f"{flag} must be {must}, got {value}")
