"""Small genome builders for targeted tests: a few nodes wired by hand, neat-python classes only."""

from __future__ import annotations

from collections.abc import Iterable

import neat
from codegen_zoo import zoo_config_text

from toolkit.neat_config import config_from_text


def config(num_inputs: int, num_outputs: int = 1, feed_forward: bool = True) -> neat.Config:
    return config_from_text(zoo_config_text(feed_forward, num_inputs, num_outputs, 0))


def genome(nodes: Iterable[tuple[int, str, str, float, float]],
           conns: Iterable[tuple[int, int, float] | tuple[int, int, float, bool]]) -> neat.DefaultGenome:
    """nodes: (key, activation, aggregation, bias, response); conns: (from, to, weight[, enabled])."""
    g = neat.DefaultGenome(1)
    for key, act, agg, bias, resp in nodes:
        ng = neat.genes.DefaultNodeGene(key)
        ng.activation, ng.aggregation, ng.bias, ng.response, ng.time_constant = act, agg, bias, resp, 1.0
        g.nodes[key] = ng
    for i, c in enumerate(conns):
        a, b, w = c[0], c[1], c[2]
        cg = neat.genes.DefaultConnectionGene((a, b), innovation=i + 1)
        cg.weight, cg.enabled = w, (c[3] if len(c) > 3 else True)
        g.connections[(a, b)] = cg
    return g
