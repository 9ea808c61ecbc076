"""Benchmark 5: end-to-end seconds per generation, pop 100, 3000-step episodes, 2 workers (target <= 60 s).

``python bench/bench_generation.py [--quick] [--workers 2] [--generations 2] [--native {both,on,off}] [--lockstep]``

Runs ``toolkit.evolve.run_evolution`` (the code ``toolkit evolve`` runs: neat-python
reproduction, ``GenomeEvaluator`` process pool, episode seeds, checkpoints) in a temporary
directory, one episode per genome (the research's 100 episodes per generation), 300 s episodes
at 0.1 s control = at most 3000 steps, for the full 720-ray LIDAR (730 inputs, full_direct) and
for 16 pooled sectors (29 inputs). ``toolkit.neat_speedups`` is installed (same offspring;
``--no-speedups`` measures neat-python's own bookkeeping).

Network evaluation: ``--native both`` (default) runs every case twice in this process, first
with ``ROVER_NATIVE_NET=0`` (neat-python's ``activate`` in every episode step: "before"; not
``ROVER_NATIVE=0``, which would also turn off ``sim.native``'s LIDAR kernel) and then
with the exact native interpreter ``toolkit.native_net`` that ``NetworkPolicy`` uses by
default ("after"); the pool workers inherit the setting. Because the interpreter is bit-exact
the two runs must evolve the same populations: the benchmark checks that every generation's
fitness statistics and the champion's genome are identical.

``--lockstep`` adds a third run of every case, native networks evaluated by
``GenomeEvaluator(lockstep=True)`` (``toolkit.lockstep``: each worker steps its chunk of genomes
together, one env per genome, all networks in one C call per step), and checks that it evolves the
same populations and champion as the per-genome runs. Its line gives the measured seconds per
generation only (its per-step network cost is not that of the per-genome path, so the
projection below is not computed for it).

Episodes of young genomes end early (stagnation, collisions), so a measured generation is
cheaper than one of a late run where rovers drive for the full 300 s. The benchmark therefore
also prints the *full-length projection*: the measured generation plus the missing steps
(100 x 3000 minus those taken) at the per-step cost of policy + env, measured afterwards in this
process on the run's champion (CPU time, one core) and divided by the workers -- the figure to
compare with the target. Per-episode costs (reset, network build) are already in the measured
part and are not scaled. Wall time
(what a user waits) on this shared 2-core machine. Baseline in the same run: the per-step cost
with the LIDAR replaced by one pymunk query per ray (200 steps of the same champion), projected
the same way. The research's ~96 s per generation on 16 cores is printed only as a reference line.
"""

from __future__ import annotations

import argparse
import os
import pickle
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_S = 60.0
RESEARCH_S = 96.0  # 300 generations in ~8 h on 16 cores
MAX_STEPS = 3000


FITNESS_COLUMNS = ("best_fitness", "mean_fitness", "stdev_fitness", "num_species", "best_genome_key",
                   "champion_fitness", "validation_fitness", "env_steps")


def run_case(label: str, sectors: int, pop: int, generations: int, workers: int, native: bool,
             lockstep: bool = False) -> dict[str, Any]:
    from toolkit.evolve import EvolveOptions, run_evolution

    # ROVER_NATIVE_NET, not ROVER_NATIVE: the latter would also turn off sim.native's LIDAR kernel
    os.environ["ROVER_NATIVE_NET"] = "1" if native else "0"  # read by NetworkPolicy here and in forked workers
    with tempfile.TemporaryDirectory(prefix="bench_gen_") as tmp:
        opts = EvolveOptions(out=Path(tmp) / "run", scenario="indoor", generations=generations, pop=pop, seed=7,
                             workers=workers, episodes=1, lidar_sectors=sectors, goal_mode="beacons",
                             max_time_s=MAX_STEPS * 0.1, control_dt=0.1, checkpoint_every=1000, progress=False)
        t0 = time.perf_counter()
        if lockstep:
            import functools

            from toolkit.evaluators import GenomeEvaluator

            result = run_evolution(opts, make_evaluator=functools.partial(GenomeEvaluator, lockstep=True))
        else:
            result = run_evolution(opts)
        total = time.perf_counter() - t0
        if lockstep:
            return _lockstep_summary(label, result, total, workers)
        cost = _per_step_cost(result.champion, opts)
        cost_base = _per_step_cost(result.champion, opts, steps=200, pymunk_lidar=True)
    policy_step = cost["native" if native else "neat"]
    per_step = cost["env"] + policy_step
    per_step_base = cost_base["env"] + policy_step
    rows = result.rows
    gen_s = sum(float(r["generation_seconds"]) for r in rows) / len(rows)
    eval_s = sum(float(r["eval_seconds"]) for r in rows) / len(rows)
    steps = sum(float(r["env_steps"]) for r in rows) / len(rows)
    rate = steps / eval_s if eval_s > 0 else 0.0
    projection = gen_s + max(0.0, pop * MAX_STEPS - steps) * per_step / workers
    # same generation with the pymunk per-ray LIDAR: every step pays the difference
    baseline = projection + pop * MAX_STEPS * (per_step_base - per_step) / workers
    tag = "native interpreter" if native else "neat-python activate"
    print(f"{label}, {tag}: {len(rows)} generation(s), run {total:.1f} s incl. start-up")
    print(f"  measured   {gen_s:7.1f} s/generation (evaluation {eval_s:.1f} s, {steps:,.0f} env steps, "
          f"{rate:,.0f} steps/s over {workers} workers; bookkeeping {gen_s - eval_s:.1f} s)")
    print(f"  projected  {projection:7.1f} s/generation if all {pop} episodes ran {MAX_STEPS} steps   "
          f"target <= {TARGET_S:.0f} s: {'met' if projection <= TARGET_S else 'NOT met'}"
          f"  (policy + env step {per_step * 1e6:.0f} us CPU, of which policy {policy_step * 1e6:.0f} us; "
          f"same steps: neat {cost['neat'] * 1e6:.0f} us, native {cost['native'] * 1e6:.0f} us)")
    print(f"  baseline   {baseline:7.1f} s/generation projected the same way with the pymunk per-ray LIDAR "
          f"(step {per_step_base * 1e6:.0f} us CPU, measured in this run): {baseline / projection:.1f}x")
    print(f"  reference  research ~{RESEARCH_S:.0f} s/generation on 16 cores: measured {RESEARCH_S / gen_s:.1f}x, "
          f"projected {RESEARCH_S / projection:.1f}x (on 2 cores)")
    fitness = [tuple(r[c] for c in FITNESS_COLUMNS) for r in rows]
    champion = pickle.dumps(result.champion.genome, protocol=4)
    return {"generation_s": gen_s, "eval_s": eval_s, "projection_s": projection, "steps_per_s": rate, "per_step_s": per_step,
            "missing_steps": max(0.0, pop * MAX_STEPS - steps), "workers": workers,
            "policy_s": policy_step, "fitness": fitness, "champion": champion, "cost": cost}


def _generation_figures(rows: list[dict[str, Any]]) -> tuple[float, float, float]:
    gen_s = sum(float(r["generation_seconds"]) for r in rows) / len(rows)
    eval_s = sum(float(r["eval_seconds"]) for r in rows) / len(rows)
    steps = sum(float(r["env_steps"]) for r in rows) / len(rows)
    return gen_s, eval_s, steps


def _lockstep_summary(label: str, result: Any, total: float, workers: int) -> dict[str, Any]:
    rows = result.rows
    gen_s, eval_s, steps = _generation_figures(rows)
    rate = steps / eval_s if eval_s > 0 else 0.0
    print(f"{label}, native interpreter, lockstep chunks: {len(rows)} generation(s), run {total:.1f} s incl. start-up")
    print(f"  measured   {gen_s:7.1f} s/generation (evaluation {eval_s:.1f} s, {steps:,.0f} env steps, "
          f"{rate:,.0f} steps/s over {workers} workers; bookkeeping {gen_s - eval_s:.1f} s)")
    return {"generation_s": gen_s, "eval_s": eval_s, "steps_per_s": rate,
            "fitness": [tuple(r[c] for c in FITNESS_COLUMNS) for r in rows],
            "champion": pickle.dumps(result.champion.genome, protocol=4)}


def _warm_up(sectors: int, workers: int) -> None:
    """A tiny untimed run first (imports, worker start-up, native libraries loaded in this process and
    so inherited by the forked workers), so that the first measured mode does not pay for what the
    second then finds ready."""
    from toolkit.evolve import EvolveOptions, run_evolution

    with tempfile.TemporaryDirectory(prefix="bench_gen_warm_") as tmp:
        run_evolution(EvolveOptions(out=Path(tmp) / "run", scenario="indoor", generations=1, pop=4, seed=1,
                                    workers=workers, episodes=1, lidar_sectors=sectors, goal_mode="beacons",
                                    max_time_s=2.0, control_dt=0.1, checkpoint_every=1000, progress=False,
                                    validation_episodes=1, validation_candidates=1))


class _PymunkLidar:
    """Baseline: stands in for ``FastLidar`` in the env's ``SensorSuite``, one pymunk query per ray."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def scan(self, x: float, y: float, theta: float, dynamic_segments: object = None,
             rays_needed: object = None, dynamic_boxes: object = None) -> Any:
        from sim.lidar import pymunk_scan

        layout = self.env.layout
        return pymunk_scan(self.env.physics.space, x, y, theta, layout.lidar_rays, layout.lidar_range_m)


def _per_step_cost(champion: Any, opts: Any, steps: int = 1500, pymunk_lidar: bool = False) -> dict[str, float]:
    """CPU seconds per step of the champion, resets excluded: ``env.step`` alone ("env"), and
    ``policy(obs)`` through neat-python's ``activate`` ("neat") and through the native interpreter
    ("native") -- both policies timed on the same observations in the same steps (their actions
    are checked identical), so neither gets warmer caches or a quieter machine than the other."""
    import numpy as np

    from toolkit.evaluators import EnvSpec, NetworkPolicy
    from toolkit.neat_config import config_from_text

    spec = EnvSpec(opts.scenario, champion.layout, max_time_s=float(opts.max_time_s), control_dt=float(opts.control_dt))
    env = spec.make()
    base = env.unwrapped
    config = config_from_text(champion.config_text)
    saved = os.environ.get("ROVER_NATIVE_NET")
    os.environ["ROVER_NATIVE_NET"] = "1"  # this measurement times both, whatever the run used
    try:
        policies = {"neat": NetworkPolicy(champion.genome, config, native=False),
                    "native": NetworkPolicy(champion.genome, config)}
    finally:
        if saved is not None:
            os.environ["ROVER_NATIVE_NET"] = saved
    if policies["native"].native is None:
        raise RuntimeError("the champion does not run natively")

    def reset(seed: int) -> Any:
        obs, _ = env.reset(seed=seed)
        for policy in policies.values():
            policy.reset()
        if pymunk_lidar:
            base.sensors.lidar = _PymunkLidar(base)
        return obs

    # Two passes over the same episodes, the first untimed: the LIDAR's per-floor cell tables are
    # built lazily and kept, and in evolution all genomes of a generation drive the same maps, so
    # warm tables are what a generation's steps see (and neither mode profits from the other's).
    for _timed in (False, True):  # `spent` of the second pass is returned
        spent = dict.fromkeys(("env", *policies), 0.0)
        obs = reset(1)
        episode = 1
        for step in range(steps):
            actions = []
            for name in (("neat", "native") if step % 2 else ("native", "neat")):
                t0 = time.process_time()
                actions.append(policies[name](obs))
                spent[name] += time.process_time() - t0
            if actions[0].tobytes() != actions[1].tobytes() and not np.isnan(actions[0]).any():
                raise AssertionError(f"native and neat actions differ at step {step}")
            t0 = time.process_time()
            obs, _r, terminated, truncated, _info = env.step(actions[0])
            spent["env"] += time.process_time() - t0
            if terminated or truncated:
                episode += 1
                obs = reset(episode)
    env.close()
    return {k: v / steps for k, v in spent.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one generation per layout")
    parser.add_argument("--pop", type=int, default=100)
    parser.add_argument("--generations", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-speedups", action="store_true", help="neat-python's own reproduction/speciation")
    parser.add_argument("--lockstep", action="store_true",
                        help="also run every case with GenomeEvaluator(lockstep=True) (native networks) and check "
                             "it evolves the same populations")
    parser.add_argument("--only", choices=("rays", "sectors"), default=None)
    parser.add_argument("--native", choices=("both", "on", "off"), default="both",
                        help="network evaluation: neat-python's activate (off), the native interpreter (on), or both "
                             "in turn, checking they evolve the same populations")
    args = parser.parse_args(argv)
    generations = args.generations or (1 if args.quick else 2)
    if not args.no_speedups:
        from toolkit import neat_speedups

        neat_speedups.install()
    if args.native != "off":
        from toolkit import native_net

        if native_net.library() is None:
            print(f"native evaluation unavailable: {native_net.unavailable_reason()}")
            return 1
    modes = {"both": (False, True), "on": (True,), "off": (False,)}[args.native]
    cases = [("720-ray LIDAR (730 inputs)", 0, "rays"), ("16 pooled sectors (29 inputs)", 16, "sectors")]
    status = 0
    saved = os.environ.get("ROVER_NATIVE_NET")
    try:
        for label, sectors, key in cases:
            if args.only not in (None, key):
                continue
            _warm_up(sectors, args.workers)
            res = {native: run_case(label, sectors, args.pop, generations, args.workers, native) for native in modes}
            if args.lockstep:
                lock = run_case(label, sectors, args.pop, generations, args.workers, True, lockstep=True)
                ref = res[modes[-1]]
                same = lock["fitness"] == ref["fitness"] and lock["champion"] == ref["champion"]
                status |= 0 if same else 1
                named = [(name, res[m]) for m, name in ((False, "neat activate"), (True, "per-genome native"))
                         if m in res] + [("lockstep", lock)]
                gens = ", ".join(f"{name} {r['generation_s']:.1f}" for name, r in named)
                evals = ", ".join(f"{name} {r['eval_s']:.1f}" for name, r in named)
                print(f"  => {label}: measured s/generation {gens} (of which evaluation {evals}; consecutive "
                      f"runs: load differs); lockstep same fitness rows and champion: {same}")
            if len(res) == 2:
                off, on = res[False], res[True]
                same = off["fitness"] == on["fitness"] and off["champion"] == on["champion"]
                status |= 0 if same else 1
                cost = on["cost"]  # both policies and the env timed on the same steps (this run's champion)
                proj = {mode: r["generation_s"] + r["missing_steps"] * (cost["env"] + cost[kind]) / r["workers"]
                        for mode, r, kind in (("off", off, "neat"), ("on", on, "native"))}
                print(f"  => {label}: measured {off['generation_s']:.1f} -> {on['generation_s']:.1f} s/generation "
                      f"({off['generation_s'] / on['generation_s']:.2f}x, consecutive runs: load differs); same "
                      f"steps interleaved: policy {cost['neat'] * 1e6:.0f} -> {cost['native'] * 1e6:.0f} us "
                      f"({cost['neat'] / cost['native']:.1f}x), env {cost['env'] * 1e6:.0f} us, policy + env "
                      f"{(cost['env'] + cost['neat']) * 1e6:.0f} -> {(cost['env'] + cost['native']) * 1e6:.0f} us; "
                      f"projected with these step costs {proj['off']:.1f} -> {proj['on']:.1f} s/generation; "
                      f"same fitness rows and champion: {same}")
    finally:
        if saved is None:
            os.environ.pop("ROVER_NATIVE_NET", None)
        else:
            os.environ["ROVER_NATIVE_NET"] = saved
    return status


if __name__ == "__main__":
    raise SystemExit(main())
