"""Soak: a long lockstep run (default 100k steps, back-to-back episodes against one firmware
process) with faults enabled. Passes when the firmware's RSS stays flat, every reply that was due
arrived (no frame lost that the fault plan did not drop), and every reply matched the model.

    python -m toolkit.soak [PATH] [--steps 100000] [--bus can] [--fault SPEC]   # behind `make soak`

This module is the run and its verdict; loading the champion file is the command layer's
(toolkit/soak.py), since hil does not import the toolkit.
"""

from __future__ import annotations

from typing import Any

DEFAULT_FAULTS = ["drop:0.01,dup:0.01,corrupt:0.01"]


def soak(ctrl: Any, bus: str = "can", steps: int = 100_000, faults: list[str] | None = None,
         rss_growth_kib: int = 256) -> dict[str, Any]:
    """Run the soak against `ctrl` (a `hil.sitl.Controller`); the summary, with `ok`."""
    from hil.sitl import SitlOptions, run_sitl

    r = run_sitl(ctrl, SitlOptions(bus=bus, steps=steps, episodes=10**9, faults=faults or DEFAULT_FAULTS))
    rss = r["firmware_rss_kib"]
    growth = (rss[-1] - rss[0]) if len(rss) >= 2 else 0
    ok = (
        r["error"] is None
        and not r["firmware_crashed"]
        and r["reply_timeouts"] == 0
        and r["mismatched_steps"] == 0
        and r["steps"] == steps
        and growth <= rss_growth_kib
    )
    return {
        "ok": ok,
        "steps": r["steps"],
        "episodes": len(r["episodes"]),
        "steps_per_s": r["steps_per_s"],
        "rss_kib_first_last": [rss[0], rss[-1]] if rss else None,
        "rss_growth_kib": growth,
        "reply_timeouts": r["reply_timeouts"],
        "mismatched_steps": r["mismatched_steps"],
        "fault_counts": r["fault_counts"],
        "firmware_counters": r["firmware_counters"],
    }
