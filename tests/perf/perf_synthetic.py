"""Module-level (importable, so picklable by reference on Dask workers) synthetic functions for tests."""

from __future__ import annotations

import math
from typing import Any


def synthetic_fitness_of(genome: Any, config: Any = None) -> float:
    """A pure function of the genome that still depends on weights, flags and structure."""
    s = math.fsum(c.weight for c in genome.connections.values() if c.enabled)
    return math.sin(3.0 * s) + 0.05 * len(genome.nodes) - 0.01 * len(genome.connections)


def synthetic_fitness(genomes: list[tuple[int, Any]], config: Any) -> None:
    """neat-python fitness function (serial) over `synthetic_fitness_of`."""
    for _, g in genomes:
        g.fitness = synthetic_fitness_of(g)


def reset_observation_sum(env: Any, seed: int) -> float:
    """`map_env` probe: a number that depends on the environment and the seed only."""
    obs, _ = env.reset(seed=seed)
    return math.fsum(float(x) for x in obs)
