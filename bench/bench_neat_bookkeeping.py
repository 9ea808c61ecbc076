"""Benchmark 4: seconds of neat-python bookkeeping per generation at 730 inputs, before and after.

Bookkeeping = everything `neat.Population.run` does besides fitness evaluation: `reproduce`
(stagnation, spawn counts, crossover, mutation) and `speciate` (compatibility distances). Both
modes run the same seeded population for the same generations in this one process, with and
without `toolkit.neat_speedups`, interleaved generation by generation (same machine load), and
the script checks that they produced byte-identical populations, species and RNG state (pickled)
before printing the ratio. Target: >= 10x.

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
import random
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


class Run:
    """One seeded population in one mode, advanced a generation at a time.

    The two modes are interleaved generation by generation so that both see the same machine load
    (this box is shared). They still share nothing: each keeps its own copy of the global `random`
    state (neat's only RNG), restored before and saved after each of its generations, so each run
    is exactly the run it would be alone.
    """

    def __init__(self, fast: bool, config_factory: Any, seed: int) -> None:
        self.fast = fast
        self.cpu: list[float] = []
        self.wall: list[float] = []
        self._acc = {"cpu": 0.0, "wall": 0.0}
        saved = random.getstate()
        with neat_speedups.installed(fast):
            self.pop = neat.Population(config_factory(), seed=seed)
            # Instance attributes shadow the class methods; they are bound now, inside the mode.
            self.pop.reproduction.reproduce = self._timed(self.pop.reproduction.reproduce)
            self.pop.species.speciate = self._timed(self.pop.species.speciate)
        self.rng = random.getstate()
        random.setstate(saved)

    def _timed(self, fn: Any) -> Any:
        acc = self._acc

        def inner(*args: Any, **kwargs: Any) -> Any:
            c0, w0 = time.process_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                acc["cpu"] += time.process_time() - c0
                acc["wall"] += time.perf_counter() - w0

        return inner

    def step(self) -> None:
        """One generation: evaluate (synthetic), reproduce, speciate; record bookkeeping seconds."""
        saved = random.getstate()
        random.setstate(self.rng)
        try:
            with neat_speedups.installed(self.fast):
                self._acc["cpu"] = self._acc["wall"] = 0.0
                self.pop.run(synthetic_fitness, 1)
                self.cpu.append(self._acc["cpu"])
                self.wall.append(self._acc["wall"])
        finally:
            self.rng = random.getstate()
            random.setstate(saved)

    def state(self) -> bytes:
        """Everything evolution produced, pickled: populations, species, innovation counter, RNG."""
        pop = self.pop
        return pickle.dumps(
            (
                sorted(pop.population.items()),
                sorted(pop.species.genome_to_species.items()),
                sorted(
                    (sid, s.representative.key, sorted(s.members)) for sid, s in pop.species.species.items()
                ),
                pop.reproduction.innovation_tracker.global_counter,
                self.rng,
            ),
            protocol=4,
        )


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
    base, fast = Run(False, factory, args.seed), Run(True, factory, args.seed)
    for _ in range(args.generations):
        base.step()
        fast.step()
    identical = base.state() == fast.state()
    base_cpu, base_wall, fast_cpu, fast_wall = base.cpu, base.wall, fast.cpu, fast.wall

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
