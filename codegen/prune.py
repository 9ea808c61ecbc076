"""Prune a genome to the computation neat-python actually performs for its outputs.

Why start from neat-python's own `create`: the order in which a node's links are multiplied and
summed decides the last bit of the result, and neat-python's order comes from set iteration
inside `feed_forward_layers` and dict order of `genome.connections`. Re-deriving that would be a
second implementation to keep in sync; calling `FeedForwardNetwork.create` /
`RecurrentNetwork.create` (with a shim config holding only `genome_config`) reproduces it exactly,
and pruning only *removes* whole node evaluations that no output depends on:

* disabled connections (neat-python skips them already);
* nodes with no path to an output (feed-forward: not `required`; recurrent: neat-python evaluates
  every node with an expressed connection touching a required node, including dead ends that only
  a required node feeds, so those are removed here);
* inputs with no remaining path (they are simply never read; `used_inputs` lists the others).

Removing a node nobody reads cannot change any other value, so the pruned program gives the same
bits as the unpruned network (tests/codegen checks it on every zoo genome).

neat-python's own construction scans every connection once per candidate node, which is quadratic:
a 1,000-node genome spent 81 of 85 s in `feed_forward_layers`. `network_node_evals` therefore
performs *the same set operations in the same insertion order* (so even set iteration order, and
with it neat-python's node order, is reproduced) but finds each step's members through indexes
instead of rescans: O(E log E) overall. tests/codegen/test_prune.py compares it with neat-python's
`create` node for node and link for link on random genomes; `reference=True` still calls
neat-python itself.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field
from types import SimpleNamespace
from typing import Any

import neat

from codegen.functions import activation_name, aggregation_name


@dataclass(frozen=True)
class NodeEval:
    """One node evaluation exactly as neat-python performs it: act(bias + response * agg(links))."""

    key: int
    activation: str
    aggregation: str
    bias: float
    response: float
    links: tuple[tuple[int, float], ...]  # (source key, weight) in neat-python's order
    time_constant: float = 1.0  # neat.ctrnn.CTRNN only: the node's integration time constant


@dataclass
class PruneReport:
    """Before/after counts, for `toolkit inspect` and the export summary."""

    genome_nodes: int
    genome_connections: int
    enabled_connections: int
    network_nodes: int  # node evaluations in neat-python's network
    network_links: int
    program_nodes: int  # after pruning
    program_links: int
    num_inputs: int
    used_inputs: list[int]  # indices into the input vector, ascending
    removed_nodes: list[int] = field(default_factory=list)  # evaluated by neat-python, read by nobody
    unevaluated_nodes: list[int] = field(default_factory=list)  # genome nodes neat-python never evaluates
    orphan_nodes: list[int] = field(default_factory=list)  # evaluated with no incoming link
    recurrent: bool = False
    ctrnn: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        """A few human lines for the CLI."""
        lines = [
            f"genome:  {self.genome_nodes} nodes, {self.genome_connections} connections "
            f"({self.enabled_connections} enabled)",
            f"network: {self.network_nodes} node evaluations, {self.network_links} links (neat-python "
            f"{'CTRNN' if self.ctrnn else 'RecurrentNetwork' if self.recurrent else 'FeedForwardNetwork'})",
            f"program: {self.program_nodes} node evaluations, {self.program_links} links",
            f"inputs:  {len(self.used_inputs)} of {self.num_inputs} used: {self.used_inputs}",
        ]
        if self.removed_nodes:
            lines.append(f"removed dead-end nodes: {self.removed_nodes}")
        if self.orphan_nodes:
            lines.append(f"orphan nodes (no incoming link, constant): {self.orphan_nodes}")
        return "\n".join(lines)


@dataclass
class PrunedGraph:
    """The node evaluations that remain, in neat-python's order, plus the pins and the report."""

    nodes: list[NodeEval]
    input_keys: list[int]
    output_keys: list[int]
    recurrent: bool
    report: PruneReport
    ctrnn: bool = False  # evaluated as neat.ctrnn.CTRNN (recurrent, per-node time constants)


def _required_for_output(inputs: list[int], outputs: list[int], connections: list[tuple[int, int]]) -> set[int]:
    """`neat.graphs.required_for_output`, with each round's frontier found by index (same sets, same order)."""
    assert not set(inputs).intersection(outputs)
    input_set = set(inputs)
    into: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for idx, (a, b) in enumerate(connections):
        into[b].append((idx, a))
    required = set(outputs)
    s = set(outputs)
    newest = list(s)
    while True:
        # neat: t = {a for (a, b) in connections if b in s and a not in s}. Sources of older members of
        # s joined s in the round after them, so only connections into the newest members qualify.
        hits = sorted((idx, a) for b in newest for idx, a in into.get(b, ()) if a not in s)
        t = set()
        for _idx, a in hits:
            t.add(a)
        if not t:
            break
        layer_nodes = {x for x in t if x not in input_set}
        if not layer_nodes:
            break
        required = required.union(layer_nodes)
        newest = [x for x in t if x not in s]
        s = s.union(t)
    return required


def _feed_forward_order(inputs: list[int], outputs: list[int],
                        connections: list[tuple[int, int]]) -> tuple[list[set[int]], set[int]]:
    """`neat.graphs.feed_forward_layers`, same layers as the same sets built in the same order."""
    required = _required_for_output(inputs, outputs, connections)
    nodes_with_inputs = set()
    for _a, b in connections:
        nodes_with_inputs.add(b)
    bias_neurons = required - nodes_with_inputs
    layers: list[set[int]] = []
    potential_input = set(inputs) | bias_neurons
    if bias_neurons:
        layers.append(bias_neurons.copy())
    out_of: dict[int, list[tuple[int, int]]] = defaultdict(list)
    waiting: dict[int, int] = defaultdict(int)  # required sources of a node not yet in potential_input
    for idx, (a, b) in enumerate(connections):
        out_of[a].append((idx, b))
        if a in required and a not in potential_input:
            waiting[b] += 1
    # candidate b -> index of the first connection from potential_input into it (neat's insertion point)
    first: dict[int, int] = {}

    def offer(sources: Any) -> None:
        for a in sources:
            for idx, b in out_of.get(a, ()):
                if b not in potential_input and idx < first.get(b, len(connections)):
                    first[b] = idx

    offer(potential_input)
    while True:
        c = set()
        for b in sorted(first, key=first.__getitem__):
            c.add(b)
        next_layer = set()
        for n in c:
            if n in required and waiting.get(n, 0) == 0:
                next_layer.add(n)
        if not next_layer:
            break
        layers.append(next_layer)
        potential_input = potential_input.union(next_layer)
        for n in next_layer:
            first.pop(n, None)
            for _idx, b in out_of.get(n, ()):
                if n in required:
                    waiting[b] -= 1
        offer(next_layer)
    return layers, required


def network_node_evals(genome: Any, genome_config: Any, feed_forward: bool, reference: bool = False,
                       ctrnn: bool = False) -> tuple[Any, list[NodeEval]]:
    """neat-python's network's node evaluations for `genome`, as `NodeEval`s, in neat-python's order.

    With `reference=True` neat-python's own `create` builds them (and its network is returned);
    otherwise the linear-time equivalent above does and the first item is None. `ctrnn` means
    `neat.ctrnn.CTRNN.create`, which gathers nodes and links exactly as `RecurrentNetwork.create`
    does and adds each node's time constant.
    """
    shim = SimpleNamespace(genome_config=genome_config)
    if ctrnn:
        net = neat.ctrnn.CTRNN.create(genome, shim) if reference else None
        raw = ([(k, ne.activation, ne.aggregation, ne.bias, ne.response, ne.links, ne.time_constant)
                for k, ne in net.node_evals.items()] if reference else
               [(*e, genome.nodes[e[0]].time_constant) for e in _node_evals(genome, genome_config, False)])
    elif reference:
        net = (neat.nn.FeedForwardNetwork if feed_forward else neat.nn.RecurrentNetwork).create(genome, shim)
        raw = [(*e, 1.0) for e in net.node_evals]
    else:
        net, raw = None, [(*e, 1.0) for e in _node_evals(genome, genome_config, feed_forward)]
    evals = []
    for node, act, agg, bias, response, links, tc in raw:
        evals.append(NodeEval(int(node), activation_name(act), aggregation_name(agg), float(bias), float(response),
                              tuple((int(i), float(w)) for i, w in links), float(tc)))
    return net, evals


def _node_evals(genome: Any, gc: Any, feed_forward: bool) -> list[tuple[Any, ...]]:
    """The `node_evals` list neat-python's `create` would build (FeedForwardNetwork or RecurrentNetwork)."""
    input_keys, output_keys = list(gc.input_keys), list(gc.output_keys)

    def entry(key: int, links: list[tuple[int, float]]) -> tuple[Any, ...]:
        ng = genome.nodes[key]
        return (key, gc.activation_defs.get(ng.activation), gc.aggregation_function_defs.get(ng.aggregation),
                ng.bias, ng.response, links)

    if feed_forward:
        connections = [cg.key for cg in genome.connections.values() if cg.enabled]
        layers, required = _feed_forward_order(input_keys, output_keys, connections)
        required_with_inputs = required.union(set(input_keys))
        into: dict[int, list[tuple[int, float]]] = defaultdict(list)
        for key in connections:
            if key[0] in required_with_inputs:
                into[key[1]].append((key[0], genome.connections[key].weight))
        return [entry(node, into.get(node, [])) for layer in layers for node in layer]
    required = _required_for_output(input_keys, output_keys, list(genome.connections))
    node_inputs: dict[int, list[tuple[int, float]]] = {}
    for cg in genome.connections.values():
        if not cg.enabled:
            continue
        i, o = cg.key
        if o not in required and i not in required:
            continue
        node_inputs.setdefault(o, []).append((i, cg.weight))
    return [entry(key, links) for key, links in node_inputs.items()]


def prune(genome: Any, genome_config: Any, feed_forward: bool | None = None, ctrnn: bool = False) -> PrunedGraph:
    """Prune `genome` (see module doc); `feed_forward` defaults to the config's `feed_forward`.

    `ctrnn` prunes for `neat.ctrnn.CTRNN` (always recurrent): a node no output reads changes no
    other node there either, since each node integrates only its own value.
    """
    ff = False if ctrnn else (bool(genome_config.feed_forward) if feed_forward is None else bool(feed_forward))
    _net, evals = network_node_evals(genome, genome_config, ff, ctrnn=ctrnn)
    input_keys = list(genome_config.input_keys)
    output_keys = list(genome_config.output_keys)
    by_key = {ne.key: ne for ne in evals}

    # Backwards from the outputs over the links neat-python evaluates.
    needed: set[int] = set()
    todo = [k for k in output_keys if k in by_key]
    while todo:
        k = todo.pop()
        if k in needed:
            continue
        needed.add(k)
        for src, _w in by_key[k].links:
            if src in by_key and src not in needed:
                todo.append(src)
    kept = [ne for ne in evals if ne.key in needed]
    removed = [ne.key for ne in evals if ne.key not in needed]

    index = {k: i for i, k in enumerate(input_keys)}
    used = sorted({index[src] for ne in kept for src, _w in ne.links if src in index})
    enabled = sum(1 for cg in genome.connections.values() if cg.enabled)
    report = PruneReport(
        genome_nodes=len(genome.nodes),
        genome_connections=len(genome.connections),
        enabled_connections=enabled,
        network_nodes=len(evals),
        network_links=sum(len(ne.links) for ne in evals),
        program_nodes=len(kept),
        program_links=sum(len(ne.links) for ne in kept),
        num_inputs=len(input_keys),
        used_inputs=used,
        removed_nodes=removed,
        unevaluated_nodes=sorted(set(genome.nodes) - set(by_key)),
        orphan_nodes=[ne.key for ne in kept if not ne.links],
        recurrent=not ff,
        ctrnn=ctrnn,
    )
    return PrunedGraph(kept, input_keys, output_keys, not ff, report, ctrnn)
