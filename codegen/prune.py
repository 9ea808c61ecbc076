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
"""

from __future__ import annotations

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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        """A few human lines for the CLI."""
        lines = [
            f"genome:  {self.genome_nodes} nodes, {self.genome_connections} connections "
            f"({self.enabled_connections} enabled)",
            f"network: {self.network_nodes} node evaluations, {self.network_links} links (neat-python "
            f"{'RecurrentNetwork' if self.recurrent else 'FeedForwardNetwork'})",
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


def network_node_evals(genome: Any, genome_config: Any, feed_forward: bool) -> tuple[Any, list[NodeEval]]:
    """neat-python's own network for `genome`, and its node_evals translated to `NodeEval`s."""
    shim = SimpleNamespace(genome_config=genome_config)
    if feed_forward:
        net = neat.nn.FeedForwardNetwork.create(genome, shim)
    else:
        net = neat.nn.RecurrentNetwork.create(genome, shim)
    evals = []
    for node, act, agg, bias, response, links in net.node_evals:
        evals.append(NodeEval(int(node), activation_name(act), aggregation_name(agg), float(bias), float(response),
                              tuple((int(i), float(w)) for i, w in links)))
    return net, evals


def prune(genome: Any, genome_config: Any, feed_forward: bool | None = None) -> PrunedGraph:
    """Prune `genome` (see module doc); `feed_forward` defaults to the config's `feed_forward`."""
    ff = bool(genome_config.feed_forward) if feed_forward is None else bool(feed_forward)
    _net, evals = network_node_evals(genome, genome_config, ff)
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
    )
    return PrunedGraph(kept, input_keys, output_keys, not ff, report)
