"""A zoo of random genomes built with neat-python's own config and mutation operators.

Why neat's operators: the compiler must handle what evolution really produces (disabled genes,
deleted connections leaving orphan nodes, recurrent loops, every activation and aggregation), not
just hand-written graphs. Each genome is seeded, so a failure names a reproducible genome.
"""

from __future__ import annotations

import random
from pathlib import Path

import neat
import neat.innovation

from codegen.functions import ACTIVATIONS, AGGREGATIONS
from toolkit.neat_config import config_from_text

ALL_ACTIVATIONS = sorted(ACTIVATIONS)
ALL_AGGREGATIONS = sorted(AGGREGATIONS)

CONFIG_TEMPLATE = """\
[NEAT]
fitness_criterion      = max
fitness_threshold      = 1.0
pop_size               = 10
reset_on_extinction    = False
no_fitness_termination = True

[DefaultGenome]
num_inputs              = {num_inputs}
num_hidden              = {num_hidden}
num_outputs             = {num_outputs}
initial_connection      = partial_direct 0.5
feed_forward            = {feed_forward}
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.5
conn_add_prob           = 0.6
conn_delete_prob        = 0.25
node_add_prob           = 0.5
node_delete_prob        = 0.1
activation_default      = random
activation_options      = {activations}
activation_mutate_rate  = 0.3
aggregation_default     = random
aggregation_options     = {aggregations}
aggregation_mutate_rate = 0.3
bias_init_mean          = 0.0
bias_init_stdev         = 1.0
bias_init_type          = gaussian
bias_replace_rate       = 0.1
bias_mutate_rate        = 0.7
bias_mutate_power       = 0.5
bias_max_value          = 30.0
bias_min_value          = -30.0
response_init_mean      = 1.0
response_init_stdev     = 0.5
response_init_type      = gaussian
response_replace_rate   = 0.1
response_mutate_rate    = 0.5
response_mutate_power   = 0.5
response_max_value      = 30.0
response_min_value      = -30.0
weight_max_value        = 30
weight_min_value        = -30
weight_init_mean        = 0.0
weight_init_stdev       = 1.5
weight_init_type        = gaussian
weight_mutate_rate      = 0.8
weight_replace_rate     = 0.1
weight_mutate_power     = 0.5
enabled_default         = True
enabled_mutate_rate     = 0.15
single_structural_mutation = false
structural_mutation_surer = default

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 20
species_elitism      = 1

[DefaultReproduction]
elitism            = 1
survival_threshold = 0.2
min_species_size   = 2
"""


def grid_genome(act: str, agg: str, n_links: int, seed: int, config: neat.Config) -> neat.DefaultGenome:
    """One node ``act(agg(...))`` reading ``n_links`` inputs: the zoo's grid covers every
    activation x aggregation pair in isolation, so a wrong function shows up under its own name."""
    rng = random.Random(seed)
    gc = config.genome_config
    g = neat.DefaultGenome(seed)
    node = neat.genes.DefaultNodeGene(0)
    node.bias, node.response = rng.gauss(0, 1), rng.choice((1.0, -1.0, rng.gauss(1, 0.7)))
    node.activation, node.aggregation, node.time_constant = act, agg, 1.0
    g.nodes[0] = node
    for j in range(n_links):
        cg = neat.genes.DefaultConnectionGene((gc.input_keys[j], 0), innovation=j + 1)
        cg.weight, cg.enabled = rng.choice((1.0, -1.0, rng.gauss(0, 2))), True
        g.connections[cg.key] = cg
    return g


def zoo_grid(config: neat.Config):
    """``(i, j, act, agg, genome)`` for every activation x aggregation pair of the zoo's grid.

    One definition of the grid (link counts, seeds) for every zoo that walks it, so the codegen and
    numerics zoos test the same genomes. Median gets 3..7 links so its sort paths are covered.
    """
    for i, act in enumerate(ALL_ACTIVATIONS):
        for j, agg in enumerate(ALL_AGGREGATIONS):
            n_links = 3 + (i + j) % 5 if agg == "median" else 1 + (i + j) % 4
            yield i, j, act, agg, grid_genome(act, agg, n_links, 1000 + 10 * i + j, config)

def zoo_config_text(feed_forward: bool, num_inputs: int = 5, num_outputs: int = 3, num_hidden: int = 2) -> str:
    return CONFIG_TEMPLATE.format(num_inputs=num_inputs, num_outputs=num_outputs, num_hidden=num_hidden,
                                  feed_forward=feed_forward, activations=" ".join(ALL_ACTIVATIONS),
                                  aggregations=" ".join(ALL_AGGREGATIONS))


def make_genome(seed: int, feed_forward: bool, mutations: int = 25, num_inputs: int = 5, num_outputs: int = 3,
                num_hidden: int = 2, config: neat.Config | None = None) -> tuple[neat.DefaultGenome, neat.Config]:
    """A mutated genome; activations/aggregations are dealt round-robin so every name appears."""
    config = config or config_from_text(zoo_config_text(feed_forward, num_inputs, num_outputs, num_hidden))
    rnd_state = random.getstate()
    random.seed(seed)
    try:
        gc = config.genome_config
        gc.node_indexer = None
        gc.innovation_tracker = neat.innovation.InnovationTracker()
        genome = neat.DefaultGenome(seed)
        genome.configure_new(gc)
        for _ in range(mutations):
            genome.mutate(gc)
        rng = random.Random(seed * 7919 + 1)
        keys = list(genome.nodes)
        rng.shuffle(keys)
        for i, k in enumerate(keys):
            ng = genome.nodes[k]
            ng.activation = ALL_ACTIVATIONS[(seed + i) % len(ALL_ACTIVATIONS)]
            ng.aggregation = ALL_AGGREGATIONS[(seed * 3 + i) % len(ALL_AGGREGATIONS)]
        # An explicit orphan: a hidden node with no incoming connection feeding output 0.
        orphan = max(genome.nodes) + 1
        ng = gc.node_gene_type(orphan)
        ng.init_attributes(gc)
        ng.activation = ALL_ACTIVATIONS[seed % len(ALL_ACTIVATIONS)]
        genome.nodes[orphan] = ng
        cg = gc.connection_gene_type((orphan, 0), innovation=10_000 + seed)
        cg.init_attributes(gc)
        cg.enabled = True
        genome.connections[(orphan, 0)] = cg
        return genome, config
    finally:
        random.setstate(rnd_state)


def write_pickle_and_config(genome: neat.DefaultGenome, config_text: str, directory: Path, stem: str) -> tuple[Path, Path]:
    import pickle

    pk = directory / f"{stem}.pickle"
    cf = directory / f"{stem}.ini"
    pk.write_bytes(pickle.dumps(genome, protocol=4))
    cf.write_text(config_text)
    return pk, cf
