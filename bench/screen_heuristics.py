"""Screen the sensor-only heuristics on SCREENING maps (never the report maps of `toolkit eval`).

    python bench/screen_heuristics.py SCENARIO [--n N] [--seed S | --start M] [--goal-mode beacons|vector]
                                      [--report]

The maps are ``toolkit.seeds.screening_seeds(S, n)`` (block S, default 0): the very maps of
``toolkit eval --maps screening --seed S``, in the screening space [2**31, 2**31+2**30), disjoint
by construction from training, validation and report maps (``toolkit.seeds``). ``--start M``
runs the raw map seeds ``range(M, M + n)`` instead; they must lie in the screening space, and a
report map seed is refused (one line, exit 2). ``--report`` runs the report block S
(``toolkit.seeds.report_seeds(S, n)``, the final figures, once; a spent block is warned about).
Each episode runs at the task's time limit (``toolkit.spec.scenario_max_time``). One process,
one episode at a time (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from sim.baselines import make_baseline
from sim.episode import run_episode
from sim.layout import make_layout
from sim.scenarios import SCENARIO_NAMES
from toolkit.errors import ToolkitError
from toolkit.evaluators import EnvSpec
from toolkit.seeds import check_seeds, report_seeds, screening_seeds, spent_warning
from toolkit.spec import scenario_max_time
from toolkit.stats import wilson_interval


def outcome(info: dict, success: bool) -> str:
    """A coarse reason the episode ended (the failure taxonomy starts from it)."""
    if success:
        return "success"
    if info.get("severe_collision"):
        return "severe_collision"
    if info.get("stuck"):
        return "stuck"
    if info.get("truncated") or info.get("sim_time", 0) >= 0:
        return "timeout"
    return "other"


def pick_seeds(a: argparse.Namespace) -> list[int]:
    """The episode seeds: a screening block, raw screening seeds (checked), or a report block."""
    if a.report:
        if a.start is not None:
            raise ToolkitError("--report takes its maps from --seed, not --start")
        warning = spent_warning("report", a.seed)
        if warning:
            print(warning, file=sys.stderr)
        return report_seeds(a.seed, a.n)
    if a.start is not None:
        return check_seeds(range(a.start, a.start + a.n), "screening", "--start")
    return screening_seeds(a.seed, a.n)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scenario", choices=SCENARIO_NAMES)
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="block of screening (or, with --report, report) maps")
    p.add_argument("--start", type=int, default=None, help="raw screening map seeds start..start+n-1 instead")
    p.add_argument("--goal-mode", default="beacons")
    p.add_argument("--report", action="store_true")
    p.add_argument("--json", default=None)
    p.add_argument("--max-time", type=float, default=None)
    a = p.parse_args()
    try:
        seeds = pick_seeds(a)
    except ToolkitError as exc:
        print(f"screen_heuristics: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    max_time = a.max_time or scenario_max_time(a.scenario)
    layout = make_layout(a.scenario, goal_mode=a.goal_mode)
    env = EnvSpec(a.scenario, layout.to_dict(), max_time_s=max_time).make()
    policy = make_baseline(env, "heuristic")
    rows = []
    t0 = time.time()
    for s in seeds:
        r = run_episode(env, policy, s)
        why = outcome(r.info, r.success)
        rows.append({"seed": s, "success": r.success, "targets": r.targets_visited, "time": r.time_s,
                     "collisions": r.collisions, "end": why, "state": getattr(policy, "state", ""),
                     "returned": bool(r.info.get("returned", False))})
        print(f"{s} {'OK ' if r.success else '-- '} targets={r.targets_visited}/{r.num_targets} "
              f"t={r.time_s:.0f} coll={r.collisions} end={why} state={rows[-1]['state']}", flush=True)
    k, n = sum(r["success"] for r in rows), len(rows)
    lo, hi = wilson_interval(k, n)
    mean_t = sum(r["targets"] for r in rows) / n
    print(f"{a.scenario} {a.goal_mode}: success {k}/{n} = {k / n:.0%} [{lo:.0%}, {hi:.0%}] "
          f"targets {mean_t:.2f} wall {time.time() - t0:.0f}s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"scenario": a.scenario, "goal_mode": a.goal_mode, "report": a.report,
                       "maps": "report" if a.report else "screening", "rows": rows}, f)


if __name__ == "__main__":
    main()
