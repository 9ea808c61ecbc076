"""Issue 22's generation benchmark: one generation's evaluation, pop 100 x 5 episodes of 3000 steps, 2 workers.

``python bench/bench_generation_full.py [--pop 100] [--episodes 5] [--workers 2] [--champion PATH] [--skip-reference]``

Why a benchmark of its own: `bench_generation.py` times a run from scratch, whose young genomes
end their episodes after a few dozen steps, and projects full-length episodes at the reference's
per-step cost, so it cannot show what the batched engine does to a late generation. Here the
population is `--pop` copies of a shipped champion, which drives its episodes to the 300 s limit
(or to success), evaluated on `--episodes` training maps by `toolkit.evaluators.GenomeEvaluator`
exactly as `toolkit evolve` does: `--engine batch` (lockstep chunks on `sim.batch.BatchEngine`,
lean mode) and `--engine reference` (one env at a time), both with `--workers`. Wall time of the
evaluation, same maps, same genomes, in the same run; the two must give the same fitness list.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pop", type=int, default=100)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--champion", type=Path, default=ROOT / "champions" / "indoor.pkl")
    p.add_argument("--skip-reference", action="store_true", help="time only the batch engine")
    a = p.parse_args()

    from toolkit.bundle import ChampionBundle
    from toolkit.evaluators import EnvSpec, GenomeEvaluator
    from toolkit.seeds import training_seeds
    from toolkit.spec import scenario_max_time

    bundle = ChampionBundle.load(a.champion)
    control_dt = float(((bundle.spec or {}).get("env") or {}).get("control_dt") or 0.1)
    max_time = scenario_max_time(bundle.scenario)
    spec = EnvSpec(bundle.scenario, bundle.layout, max_time_s=max_time, control_dt=control_dt)
    genomes = []
    for k in range(a.pop):
        g = copy.deepcopy(bundle.genome)
        g.key = k + 1
        genomes.append(g)
    seeds = training_seeds(5, 0, a.episodes)
    print(f"{a.champion.name}: pop {a.pop} x {a.episodes} episodes of up to {max_time / control_dt:.0f} steps, "
          f"{len(bundle.layout['inputs'])} inputs ({bundle.layout['name']}), {a.workers} workers")
    results = {}
    for engine in ("batch",) if a.skip_reference else ("batch", "reference"):
        with GenomeEvaluator(bundle.config_text, spec, seeds_for=lambda g: seeds, workers=a.workers,
                             lockstep=engine == "batch") as ev:
            ev.start()
            t0 = time.perf_counter()
            out = ev.evaluate(genomes, seeds)
            wall = time.perf_counter() - t0
        steps = sum(s for _f, s in out)
        results[engine] = (wall, out)
        print(f"  {engine:9s} {wall:7.1f} s/generation ({steps:,} env steps, {steps / wall:,.0f} steps/s)")
    if "reference" in results:
        same = [f for f, _ in results["batch"][1]] == [f for f, _ in results["reference"][1]]
        print(f"  ratio     {results['reference'][0] / results['batch'][0]:.2f}x, same fitness list: {same}")
        print("  target (issue 22): <= 6 s per generation at pop 100 x 5 x 3000 steps on 2 workers")
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
