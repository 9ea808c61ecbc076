"""Benchmark 4: seconds of neat-python bookkeeping per generation at 730 inputs, before and after.

Bookkeeping = everything `neat.Population.run` does besides fitness evaluation: `reproduce`
(stagnation, spawn counts, crossover, mutation) and `speciate` (compatibility distances). Both
modes run the same seeded population for the same generations in this one process, with and
without `toolkit.neat_speedups`, and the script checks that they produced byte-identical
populations and species (pickled) before printing the ratio. Target: >= 10x.

Times are process CPU seconds (`time.process_time`): the benchmark machine is shared, and CPU
time of this process is what the speed-up changes; wall seconds are printed beside them.

    python bench/bench_neat_bookkeeping.py [--generations 4] [--inputs 730] [--pop 100] [--seed 1] [--strict]

Exit status 1 if the two runs differ in any byte (always) or, with --strict, if the ratio is
below the target (not by default: on a loaded shared machine a ratio is a measurement, not a bug).
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import neat  # noqa: E402

from toolkit import neat_speedups  # noqa: E402

TARGET = 10.0


def load_config(num_inputs: int, pop: int) -> neat.Config:
    """The shipped indoor config with the 730-input layout width (the toolkit's own renderer)."""
    from toolkit.neat_config import config_from_text, render_config

    return config_from_text(render_config("indoor", num_inputs=num_inputs, pop_size=pop))


def synthetic_fitness(genomes: list[tuple[int, Any]], config: Any) -> None:
    """A cheap fitness that is a pure function of the genome, so both modes see the same values.

    Mixes weights, enabled flags and node count so that selection, crossover order and species
    really depend on the genomes (a constant fitness would hide differences).
    """
    for _, g in genomes:
        s = math.fsum(c.weight for c in g.connections.values() if c.enabled)
        g.fitness = math.sin(s) + 0.01 * len(g.nodes) - 0.001 * len(g.connections)


def run_mode(
    fast: bool, config_factory: Any, generations: int, seed: int
) -> tuple[list[float], list[float], bytes]:
    """Per-generation (cpu, wall) bookkeeping seconds and the pickled final state of one run."""
    cpu: list[float] = []
    wall: list[float] = []
    with neat_speedups.installed(fast):
        config = config_factory()
        pop = neat.Population(config, seed=seed)
        acc = {"cpu": 0.0, "wall": 0.0}

        def timed(fn: Any) -> Any:
            def inner(*args: Any, **kwargs: Any) -> Any:
                c0, w0 = time.process_time(), time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    acc["cpu"] += time.process_time() - c0
                    acc["wall"] += time.perf_counter() - w0

            return inner

        # Instance attributes shadow the (possibly patched) class methods: we time what runs.
        pop.reproduction.reproduce = timed(pop.reproduction.reproduce)
        pop.species.speciate = timed(pop.species.speciate)

        class PerGeneration(neat.reporting.BaseReporter):
            def end_generation(self, config: Any, population: Any, species_set: Any) -> None:
                cpu.append(acc["cpu"])
                wall.append(acc["wall"])
                acc["cpu"] = acc["wall"] = 0.0

        pop.add_reporter(PerGeneration())
        pop.run(synthetic_fitness, generations)
        state = pickle.dumps(
            (
                sorted(pop.population.items()),
                sorted(pop.species.genome_to_species.items()),
                sorted(
                    (sid, s.representative.key, sorted(s.members)) for sid, s in pop.species.species.items()
                ),
                pop.reproduction.innovation_tracker.global_counter,
            ),
            protocol=4,
        )
    return cpu, wall, state


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=4)
    ap.add_argument("--inputs", type=int, default=730)
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--strict", action="store_true", help="exit 1 when the ratio misses the target too")
    args = ap.parse_args(argv)

    def factory() -> neat.Config:
        return load_config(args.inputs, args.pop)

    print(
        f"neat-python {neat.__version__}: pop {args.pop}, {args.inputs} inputs, 2 outputs, full_direct, "
        f"{args.generations} generations, seed {args.seed} (indoor.ini)"
    )
    base_cpu, base_wall, base_state = run_mode(False, factory, args.generations, args.seed)
    fast_cpu, fast_wall, fast_state = run_mode(True, factory, args.generations, args.seed)
    identical = base_state == fast_state

    def row(name: str, cpu: list[float], wall: list[float]) -> str:
        return (
            f"{name:<22} cpu s/gen median {statistics.median(cpu):7.3f}  mean {statistics.fmean(cpu):7.3f}   "
            f"wall s/gen median {statistics.median(wall):7.3f}"
        )

    print(row("neat-python 2.0.0", base_cpu, base_wall))
    print(row("toolkit.neat_speedups", fast_cpu, fast_wall))
    ratio = statistics.median(base_cpu) / statistics.median(fast_cpu)
    wall_ratio = statistics.median(base_wall) / statistics.median(fast_wall)
    print(f"identical populations, species and innovation counter: {identical}")
    print(
        f"ratio (median cpu): {ratio:.1f}x   (median wall: {wall_ratio:.1f}x)   target >= {TARGET:g}x: "
        f"{'PASS' if ratio >= TARGET else 'FAIL'}"
    )
    if not identical:
        return 1
    return 1 if args.strict and ratio < TARGET else 0


if __name__ == "__main__":
    # neat-python wants a file; render_config validates via a temporary one. Keep temp files local.
    os.environ.setdefault("TMPDIR", tempfile.gettempdir())
    raise SystemExit(main())
