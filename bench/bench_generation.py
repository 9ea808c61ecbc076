"""Benchmark 5: end-to-end seconds per generation, pop 100, 3000-step episodes, 2 workers (target <= 60 s).

``python bench/bench_generation.py [--quick] [--workers 2] [--generations 2]``

Runs ``toolkit.evolve.run_evolution`` (the code ``toolkit evolve`` runs: neat-python
reproduction, ``GenomeEvaluator`` process pool, episode seeds, checkpoints) in a temporary
directory, one episode per genome (the research's 100 episodes per generation), 300 s episodes
at 0.1 s control = at most 3000 steps, for the full 720-ray LIDAR (730 inputs, full_direct) and
for 16 pooled sectors (29 inputs). ``toolkit.neat_speedups`` is installed (same offspring;
``--no-speedups`` measures neat-python's own bookkeeping).

Episodes of young genomes end early (stagnation, collisions), so a measured generation is
cheaper than one of a late run where rovers drive for the full 300 s. The benchmark therefore
also prints the *full-length projection*: the evaluation time scaled to 100 x 3000 steps at the
measured steps/s, plus the bookkeeping -- the figure to compare with the target. Wall time
(what a user waits) on this shared 2-core machine; the research's ~96 s per generation on 16
cores is printed only as a reference line.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

TARGET_S = 60.0
RESEARCH_S = 96.0  # 300 generations in ~8 h on 16 cores
MAX_STEPS = 3000


def run_case(label: str, sectors: int, pop: int, generations: int, workers: int) -> dict[str, float]:
    from toolkit.evolve import EvolveOptions, run_evolution

    with tempfile.TemporaryDirectory(prefix="bench_gen_") as tmp:
        opts = EvolveOptions(out=Path(tmp) / "run", scenario="indoor", generations=generations, pop=pop, seed=7,
                             workers=workers, episodes=1, lidar_sectors=sectors, goal_mode="beacons",
                             max_time_s=MAX_STEPS * 0.1, control_dt=0.1, checkpoint_every=1000, progress=False)
        t0 = time.perf_counter()
        result = run_evolution(opts)
        total = time.perf_counter() - t0
    rows = result.rows
    gen_s = sum(float(r["generation_seconds"]) for r in rows) / len(rows)
    eval_s = sum(float(r["eval_seconds"]) for r in rows) / len(rows)
    steps = sum(float(r["env_steps"]) for r in rows) / len(rows)
    rate = steps / eval_s if eval_s > 0 else 0.0
    full_eval = pop * MAX_STEPS / rate if rate > 0 else float("nan")
    projection = full_eval + (gen_s - eval_s)
    print(f"{label}: {len(rows)} generation(s), run {total:.1f} s incl. start-up")
    print(f"  measured   {gen_s:7.1f} s/generation (evaluation {eval_s:.1f} s, {steps:,.0f} env steps, "
          f"{rate:,.0f} steps/s over {workers} workers; bookkeeping {gen_s - eval_s:.1f} s)")
    print(f"  projected  {projection:7.1f} s/generation if all {pop} episodes ran {MAX_STEPS} steps   "
          f"target <= {TARGET_S:.0f} s: {'met' if projection <= TARGET_S else 'NOT met'}")
    print(f"  reference  research ~{RESEARCH_S:.0f} s/generation on 16 cores: measured {RESEARCH_S / gen_s:.1f}x, "
          f"projected {RESEARCH_S / projection:.1f}x (on 2 cores)")
    return {"generation_s": gen_s, "projection_s": projection, "steps_per_s": rate}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one generation per layout")
    parser.add_argument("--pop", type=int, default=100)
    parser.add_argument("--generations", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-speedups", action="store_true", help="neat-python's own reproduction/speciation")
    parser.add_argument("--only", choices=("rays", "sectors"), default=None)
    args = parser.parse_args(argv)
    generations = args.generations or (1 if args.quick else 2)
    if not args.no_speedups:
        from toolkit import neat_speedups

        neat_speedups.install()
    cases = [("720-ray LIDAR (730 inputs)", 0, "rays"), ("16 pooled sectors (29 inputs)", 16, "sectors")]
    for label, sectors, key in cases:
        if args.only in (None, key):
            run_case(label, sectors, args.pop, generations, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
