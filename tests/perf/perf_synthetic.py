"""Helpers for tests/perf: neat-python configs from text, and module-level (importable, hence
picklable by reference on Dask workers) synthetic fitness functions."""

from __future__ import annotations

import math
import os
import tempfile
from typing import Any

import neat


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


def worker_pid(env: Any, i: int) -> int:
    """`map_env` probe: which process ran the call."""
    return os.getpid()


def config_text(
    num_inputs: int = 12,
    num_outputs: int = 2,
    num_hidden: int = 0,
    pop: int = 30,
    initial: str = "full_direct",
    feed_forward: bool = True,
    threshold: float = 3.0,
    enabled_mutate_rate: float = 0.05,
    structural: float = 0.5,
    single_structural: bool = False,
    weight_init_type: str = "gaussian",
) -> str:
    """A complete neat-python 2.0.0 config that exercises every gene attribute the fast paths touch:
    several activations and aggregations (string attributes differ between genomes), disabled genes,
    node/connection additions and deletions (disjoint and excess genes)."""
    return f"""[NEAT]
fitness_criterion      = max
fitness_threshold      = 1e12
pop_size               = {pop}
reset_on_extinction    = False
no_fitness_termination = True

[DefaultGenome]
num_inputs              = {num_inputs}
num_outputs             = {num_outputs}
num_hidden              = {num_hidden}
feed_forward            = {feed_forward}
initial_connection      = {initial}
activation_default      = random
activation_options      = tanh relu sigmoid
activation_mutate_rate  = 0.2
aggregation_default     = sum
aggregation_options     = sum product max
aggregation_mutate_rate = 0.1
bias_init_mean          = 0.0
bias_init_stdev         = 1.0
bias_init_type          = gaussian
bias_max_value          = 30.0
bias_min_value          = -30.0
bias_mutate_power       = 0.5
bias_mutate_rate        = 0.7
bias_replace_rate       = 0.1
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.5
conn_add_prob           = {structural}
conn_delete_prob        = {structural * 0.6}
node_add_prob           = {structural * 0.4}
node_delete_prob        = {structural * 0.2}
single_structural_mutation = {single_structural}
structural_mutation_surer  = default
enabled_default         = True
enabled_mutate_rate     = {enabled_mutate_rate}
enabled_rate_to_true_add  = 0.0
enabled_rate_to_false_add = 0.02
response_init_mean      = 1.0
response_init_stdev     = 0.1
response_init_type      = gaussian
response_max_value      = 30.0
response_min_value      = -30.0
response_mutate_power   = 0.1
response_mutate_rate    = 0.2
response_replace_rate   = 0.05
weight_init_mean        = 0.0
weight_init_stdev       = 1.0
weight_init_type        = {weight_init_type}
weight_max_value        = 2.0
weight_min_value        = -2.0
weight_mutate_power     = 0.5
weight_mutate_rate      = 0.8
weight_replace_rate     = 0.1

[DefaultSpeciesSet]
compatibility_threshold = {threshold}

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 5
species_elitism      = 2

[DefaultReproduction]
elitism            = 2
survival_threshold = 0.2
min_species_size   = 2
"""


def load_config(text: str) -> neat.Config:
    """neat.Config from text (neat-python reads only files)."""
    fd, path = tempfile.mkstemp(suffix=".ini")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        return neat.Config(
            neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet, neat.DefaultStagnation, path
        )
    finally:
        os.unlink(path)
