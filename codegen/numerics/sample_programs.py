"""Random IR programs for the numeric-mode tests and the footprint benchmark.

Why not only evolved genomes: the mode tests need every activation/aggregation, feed-forward and
recurrent, orphans and zero-link nodes, in a few small programs that build in milliseconds; and
the footprint table needs a dense 3x256 MLP of the kind deep-RL baselines ship.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from codegen.ir import Link, Node, Program, Ref


def random_program(seed: int, activations: Sequence[str], aggregations: Sequence[str], *, num_inputs: int = 6,
                   num_hidden: int = 6, num_outputs: int = 2, recurrent: bool = False,
                   fan_in: int = 4, weight_scale: float = 1.5) -> Program:
    """A layered random program; node i (hidden then outputs) reads earlier nodes and inputs."""
    rng = random.Random(seed)
    nodes: list[Node] = []
    total = num_hidden + num_outputs
    for pos in range(total):
        key = num_outputs + pos if pos < num_hidden else pos - num_hidden
        cands: list[Ref] = [Ref("input", -1 - i, i) for i in range(num_inputs)]
        if recurrent:
            cands += [Ref("node", 0, j) for j in range(total)]
            cands.append(Ref("zero", 10_000 + pos))  # a node neat-python never evaluates: reads 0
        else:
            cands += [Ref("node", 0, j) for j in range(pos)]
        k = 0 if (pos % 7 == 3) else min(len(cands), rng.randint(1, fan_in))  # some orphans
        links = tuple(Link(r, rng.gauss(0.0, weight_scale)) for r in rng.sample(cands, k))
        nodes.append(Node(key, activations[(seed + pos) % len(activations)],
                          aggregations[(seed * 3 + pos) % len(aggregations)], rng.gauss(0.0, 1.0),
                          rng.gauss(1.0, 0.5), links))
    # fix node refs' keys
    keys = [n.key for n in nodes]
    nodes = [Node(n.key, n.activation, n.aggregation, n.bias, n.response,
                  tuple(Link(Ref("node", keys[lk.source.index], lk.source.index) if lk.source.kind == "node"
                             else lk.source, lk.weight) for lk in n.links)) for n in nodes]
    outputs = [Ref("node", nodes[num_hidden + i].key, num_hidden + i) for i in range(num_outputs)]
    used = sorted({lk.source.index for n in nodes for lk in n.links if lk.source.kind == "input"})
    return Program(recurrent=recurrent, input_keys=[-1 - i for i in range(num_inputs)],
                   output_keys=list(range(num_outputs)), nodes=nodes, outputs=outputs, used_inputs=used,
                   reference={"neat_python": "sample", "implementation": "CPython", "python": "3.11"})


def dense_mlp(num_inputs: int, hidden: Sequence[int] = (256, 256, 256), num_outputs: int = 2, seed: int = 0,
              activation: str = "relu", out_activation: str = "tanh") -> Program:
    """A fully connected MLP as an IR program (the SAC-policy-sized baseline of the footprint table)."""
    rng = random.Random(seed)
    nodes: list[Node] = []
    prev: list[Ref] = [Ref("input", -1 - i, i) for i in range(num_inputs)]
    key = num_outputs
    layers = [*hidden, num_outputs]
    for li, width in enumerate(layers):
        cur: list[Ref] = []
        last = li == len(layers) - 1
        for j in range(width):
            k = j if last else key
            links = tuple(Link(r, rng.gauss(0.0, 0.1)) for r in prev)
            nodes.append(Node(k, out_activation if last else activation, "sum", rng.gauss(0.0, 0.1), 1.0, links))
            cur.append(Ref("node", k, len(nodes) - 1))
            if not last:
                key += 1
        prev = cur
    return Program(recurrent=False, input_keys=[-1 - i for i in range(num_inputs)],
                   output_keys=list(range(num_outputs)), nodes=nodes, outputs=prev, used_inputs=list(range(num_inputs)),
                   reference={"neat_python": "mlp", "implementation": "CPython", "python": "3.11"})


def single_node_program(activation: str, bias: float = 0.0, response: float = 1.0, weight: float = 1.0) -> Program:
    """One input, one output node ``activation(bias + response * weight * x)``: x is the activation's z.

    Why: the property tests drive an activation's argument through chosen bands; with weight 1,
    bias 0 and response 1 the input is exactly z.
    """
    node = Node(0, activation, "sum", bias, response, (Link(Ref("input", -1, 0), weight),))
    return Program(recurrent=False, input_keys=[-1], output_keys=[0], nodes=[node], outputs=[Ref("node", 0, 0)],
                   used_inputs=[0], reference={"neat_python": "sample", "implementation": "CPython", "python": "3.11"})
