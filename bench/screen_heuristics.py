"""Screen the sensor-only heuristics on SCREENING maps (never the report maps of `toolkit eval`).

    python bench/screen_heuristics.py SCENARIO [--n N] [--start S] [--goal-mode beacons|vector] [--report]

Screening seeds are ``range(start, start + n)`` with ``start`` 5_000_000 by default: below
``toolkit.seeds.HELDOUT_SEED_BASE`` (2**30), so disjoint from every ``toolkit eval`` report map.
``--report`` runs ``toolkit.seeds.heldout_seeds(1000, n)`` instead (the final figures, once).
Each episode runs at the task's time limit (``sim.fitness.SCENARIO_MAX_TIME_S``). One process,
one episode at a time (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym

import sim  # noqa: F401
from sim.baselines import make_baseline
from sim.episode import run_episode
from sim.fitness import SCENARIO_MAX_TIME_S
from sim.layout import make_layout
from toolkit.seeds import HELDOUT_SEED_BASE, heldout_seeds
from toolkit.stats import wilson_interval

ENV_IDS = {"indoor": "RoverIndoor-v0", "rescue": "RoverRescue-v0", "inspection": "RoverInspection-v0"}
SCREEN_START = 5_000_000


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


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("scenario", choices=sorted(ENV_IDS))
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--start", type=int, default=SCREEN_START)
    p.add_argument("--goal-mode", default="beacons")
    p.add_argument("--report", action="store_true")
    p.add_argument("--json", default=None)
    p.add_argument("--max-time", type=float, default=None)
    a = p.parse_args()
    if a.report:
        seeds = heldout_seeds(1000, a.n)
    else:
        seeds = list(range(a.start, a.start + a.n))
        assert max(seeds) < HELDOUT_SEED_BASE, "screening seeds must stay below the report range"
    max_time = a.max_time or SCENARIO_MAX_TIME_S[a.scenario]
    layout = make_layout(a.scenario, goal_mode=a.goal_mode)
    env = gym.make(ENV_IDS[a.scenario], layout=layout, max_time_s=max_time)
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
            json.dump({"scenario": a.scenario, "goal_mode": a.goal_mode, "report": a.report, "rows": rows}, f)


if __name__ == "__main__":
    main()
