"""Soak: a long lockstep run (default 100k steps, back-to-back episodes against one firmware
process) with faults enabled. Passes when the firmware's RSS stays flat, every reply that was due
arrived (no frame lost that the fault plan did not drop), and every reply matched the model.

    python -m hil.soak [--steps 100000] [--bus can] [--fault SPEC]     # behind `make soak`
"""

from __future__ import annotations

import argparse
import json
import sys

DEFAULT_FAULTS = ["drop:0.01,dup:0.01,corrupt:0.01"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", nargs="?", default=None, help="champion (default: the first in champions/)")
    ap.add_argument("--bus", choices=("can", "mavlink"), default="can")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--fault", action="append", default=None)
    ap.add_argument(
        "--rss-growth-kib", type=int, default=256, help="allowed RSS growth, first to last sample"
    )
    args = ap.parse_args(argv)
    from pathlib import Path

    from hil.sitl import SitlOptions, controller_from_source, run_sitl

    source = args.source or next(iter(sorted(Path("champions").glob("*.pkl"))), None)
    if source is None:
        print("no champion: pass PATH or put one in champions/", file=sys.stderr)
        return 2
    ctrl = controller_from_source(source)
    r = run_sitl(
        ctrl, SitlOptions(bus=args.bus, steps=args.steps, episodes=10**9, faults=args.fault or DEFAULT_FAULTS)
    )
    rss = r["firmware_rss_kib"]
    growth = (rss[-1] - rss[0]) if len(rss) >= 2 else 0
    ok = (
        r["error"] is None
        and not r["firmware_crashed"]
        and r["reply_timeouts"] == 0
        and r["mismatched_steps"] == 0
        and r["steps"] == args.steps
        and growth <= args.rss_growth_kib
    )
    print(
        json.dumps(
            {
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
            },
            indent=2,
        )
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
