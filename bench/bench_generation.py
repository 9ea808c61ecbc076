"""Benchmark 5: end-to-end seconds per generation, pop 100, 3000-step episodes, 2 workers (target <= 60 s).

``python bench/bench_generation.py [--quick] [--workers 2] [--generations 2] [--proposed]``

Runs ``toolkit.evolve.run_evolution`` (the code ``toolkit evolve`` runs: neat-python
reproduction, ``GenomeEvaluator`` process pool, episode seeds, checkpoints) in a temporary
directory, one episode per genome (the research's 100 episodes per generation), 300 s episodes
at 0.1 s control = at most 3000 steps, for the full 720-ray LIDAR (730 inputs, full_direct) and
for 16 pooled sectors (29 inputs). ``toolkit.neat_speedups`` is installed (same offspring;
``--no-speedups`` measures neat-python's own bookkeeping).

Episodes of young genomes end early (stagnation, collisions), so a measured generation is
cheaper than one of a late run where rovers drive for the full 300 s. The benchmark therefore
also prints the *full-length projection*: the measured generation plus the missing steps
(100 x 3000 minus those taken) at the per-step cost of policy + env, measured afterwards in this
process on the run's champion (CPU time, one core) and divided by the workers -- the figure to
compare with the target. Per-episode costs (reset, network build) are already in the measured
part and are not scaled. Wall time
(what a user waits) on this shared 2-core machine. Baseline in the same run: the per-step cost
with the LIDAR replaced by one pymunk query per ray (200 steps of the same champion), projected
the same way. ``--proposed`` times the run with two one-line changes to files this benchmark
does not own patched in (see ``_install_proposed``). The research's ~96 s per generation on 16
cores is printed only as a reference line.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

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
        per_step = _per_step_cost(result.champion, opts)
        per_step_base = _per_step_cost(result.champion, opts, steps=200, pymunk_lidar=True)
    rows = result.rows
    gen_s = sum(float(r["generation_seconds"]) for r in rows) / len(rows)
    eval_s = sum(float(r["eval_seconds"]) for r in rows) / len(rows)
    steps = sum(float(r["env_steps"]) for r in rows) / len(rows)
    rate = steps / eval_s if eval_s > 0 else 0.0
    projection = gen_s + max(0.0, pop * MAX_STEPS - steps) * per_step / workers
    # same generation with the pymunk per-ray LIDAR: every step pays the difference
    baseline = projection + pop * MAX_STEPS * (per_step_base - per_step) / workers
    print(f"{label}: {len(rows)} generation(s), run {total:.1f} s incl. start-up")
    print(f"  measured   {gen_s:7.1f} s/generation (evaluation {eval_s:.1f} s, {steps:,.0f} env steps, "
          f"{rate:,.0f} steps/s over {workers} workers; bookkeeping {gen_s - eval_s:.1f} s)")
    print(f"  projected  {projection:7.1f} s/generation if all {pop} episodes ran {MAX_STEPS} steps   "
          f"target <= {TARGET_S:.0f} s: {'met' if projection <= TARGET_S else 'NOT met'}"
          f"  (policy + env step {per_step * 1e6:.0f} us CPU)")
    print(f"  baseline   {baseline:7.1f} s/generation projected the same way with the pymunk per-ray LIDAR "
          f"(step {per_step_base * 1e6:.0f} us CPU, measured in this run): {baseline / projection:.1f}x")
    print(f"  reference  research ~{RESEARCH_S:.0f} s/generation on 16 cores: measured {RESEARCH_S / gen_s:.1f}x, "
          f"projected {RESEARCH_S / projection:.1f}x (on 2 cores)")
    return {"generation_s": gen_s, "projection_s": projection, "steps_per_s": rate}


class _PymunkLidar:
    """Baseline: stands in for ``FastLidar`` in the env's ``SensorSuite``, one pymunk query per ray."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def scan(self, x: float, y: float, theta: float, dynamic_segments: object = None,
             rays_needed: object = None, dynamic_boxes: object = None) -> Any:
        from sim.lidar import pymunk_scan

        layout = self.env.layout
        return pymunk_scan(self.env.physics.space, x, y, theta, layout.lidar_rays, layout.lidar_range_m)


def _per_step_cost(champion: Any, opts: Any, steps: int = 1500, pymunk_lidar: bool = False) -> float:
    """CPU seconds of one ``policy(obs)`` + ``env.step`` of the champion, resets excluded."""
    from toolkit.evaluators import EnvSpec, NetworkPolicy
    from toolkit.neat_config import config_from_text

    spec = EnvSpec(opts.scenario, champion.layout, max_time_s=float(opts.max_time_s), control_dt=float(opts.control_dt))
    env = spec.make()
    base = env.unwrapped
    policy = NetworkPolicy(champion.genome, config_from_text(champion.config_text))

    def reset(seed: int) -> Any:
        obs, _ = env.reset(seed=seed)
        policy.reset()
        if pymunk_lidar:
            base.sensors.lidar = _PymunkLidar(base)
        return obs

    obs = reset(1)
    spent, episode = 0.0, 1
    for _ in range(steps):
        t0 = time.process_time()
        obs, _r, terminated, truncated, _info = env.step(policy(obs))
        spent += time.process_time() - t0
        if terminated or truncated:
            episode += 1
            obs = reset(episode)
    env.close()
    return spent / steps


def _install_proposed() -> None:
    """Bench-only stand-ins for two one-line changes in files this benchmark does not own.

    ``sim/envs/indoor.py`` evaluates ``layout.tilt`` every step (it builds the tuple of all 730
    input names); ``toolkit/evaluators.py`` converts the observation with
    ``[float(x) for x in obs]`` where ``obs.tolist()`` gives the same floats. Patched here in
    the parent before the pool forks, so the workers inherit them.
    """
    import numpy as np

    from sim.layout import SensorLayout
    from toolkit import evaluators

    compute = SensorLayout.tilt.fget
    cache: dict[int, tuple[object, bool]] = {}

    def tilt(layout: SensorLayout) -> bool:
        hit = cache.get(id(layout))
        if hit is None or hit[0] is not layout:
            hit = cache[id(layout)] = (layout, bool(compute(layout)))
        return hit[1]

    def call(policy: Any, obs: Any) -> Any:
        out = policy.net.activate(np.asarray(obs, dtype=np.float64).tolist())
        return np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0)

    SensorLayout.tilt = property(tilt)  # type: ignore[method-assign]
    evaluators.NetworkPolicy.__call__ = call  # type: ignore[method-assign]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one generation per layout")
    parser.add_argument("--pop", type=int, default=100)
    parser.add_argument("--generations", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-speedups", action="store_true", help="neat-python's own reproduction/speciation")
    parser.add_argument("--only", choices=("rays", "sectors"), default=None)
    parser.add_argument("--proposed", action="store_true",
                        help="with layout.tilt cached and obs.tolist() in NetworkPolicy (see _install_proposed)")
    args = parser.parse_args(argv)
    generations = args.generations or (1 if args.quick else 2)
    if not args.no_speedups:
        from toolkit import neat_speedups

        neat_speedups.install()
    if args.proposed:
        _install_proposed()
        print("proposed changes installed: layout.tilt cached, NetworkPolicy uses obs.tolist()")
    cases = [("720-ray LIDAR (730 inputs)", 0, "rays"), ("16 pooled sectors (29 inputs)", 16, "sectors")]
    for label, sectors, key in cases:
        if args.only in (None, key):
            run_case(label, sectors, args.pop, generations, args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
