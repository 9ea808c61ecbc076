"""Pruning removes only what no output reads, reports it, and never changes a bit."""

from __future__ import annotations

import random
from pathlib import Path

import neat
from codegen_helpers import config, genome

from codegen.ir import compile_genome
from codegen.prune import prune
from codegen.render import render
from codegen.verify import NeatReference, PyTarget, default_sequences, open_loop


def _check_bits(tmp_path: Path, g, cfg, ff: bool) -> None:
    prog = compile_genome(g, cfg.genome_config, ff)
    path = tmp_path / "p.py"
    path.write_text(render(prog, "micropython")["controller.py"])
    make = (lambda: neat.nn.FeedForwardNetwork.create(g, cfg)) if ff else (lambda: neat.nn.RecurrentNetwork.create(g, cfg))
    res = open_loop(prog, lambda: NeatReference(make, not ff), [PyTarget(path)], default_sequences(prog, 5, 200))
    assert res[0].identical and res[0].compared > 200


def test_feed_forward_pruning_report(tmp_path: Path) -> None:
    cfg = config(4, 1)
    g = genome(
        [(0, "tanh", "sum", 0.1, 1.0), (5, "relu", "sum", 0.2, 1.0), (6, "sigmoid", "sum", 0.3, 1.0),
         (7, "identity", "sum", 0.5, 1.0)],
        [(-1, 5, 0.5), (5, 0, 1.5), (-2, 0, -0.7), (-3, 6, 2.0),  # node 6 leads nowhere
         (-4, 0, 3.0, False),  # disabled: input 3 becomes unused
         (7, 0, 0.25)],  # orphan node 7 feeds the output
    )
    rep = prune(g, cfg.genome_config).report
    assert rep.genome_nodes == 4 and rep.genome_connections == 6 and rep.enabled_connections == 5
    assert rep.program_nodes == 3 and rep.program_links == 4
    assert rep.used_inputs == [0, 1]
    assert 6 in rep.unevaluated_nodes and rep.orphan_nodes == [7]
    _check_bits(tmp_path, g, cfg, True)


def test_recurrent_dead_ends_that_neat_evaluates_are_removed(tmp_path: Path) -> None:
    cfg = config(2, 1, feed_forward=False)
    g = genome(
        [(0, "tanh", "sum", 0.1, 1.0), (3, "sigmoid", "sum", 0.0, 1.0), (4, "sin", "sum", 0.0, 1.0)],
        [(-1, 0, 0.9), (0, 0, 0.5), (0, 3, 1.0), (3, 3, 0.4), (-2, 4, 1.0), (4, 0, 0.3)],
    )
    net = neat.nn.RecurrentNetwork.create(g, cfg)
    assert 3 in [n[0] for n in net.node_evals]  # neat-python evaluates the dead end every step
    rep = prune(g, cfg.genome_config).report
    assert rep.removed_nodes == [3] and rep.program_nodes == 2
    _check_bits(tmp_path, g, cfg, False)


def test_recurrent_orphan_output_reads_zero(tmp_path: Path) -> None:
    cfg = config(2, 2, feed_forward=False)
    g = genome([(0, "tanh", "sum", 0.1, 1.0), (1, "sigmoid", "sum", 5.0, 1.0)], [(-1, 0, 0.9), (1, 0, 2.0)])
    prog = compile_genome(g, cfg.genome_config, False)
    assert [r.kind for r in prog.outputs] == ["node", "zero"]
    assert neat.nn.RecurrentNetwork.create(g, cfg).activate([1.0, 1.0])[1] == 0.0
    _check_bits(tmp_path, g, cfg, False)


def test_ir_json_lists_links_in_neat_order() -> None:
    rng = random.Random(2)
    cfg = config(6, 1)
    links = [(-(i + 1), 0, rng.gauss(0, 1)) for i in rng.sample(range(6), 6)]
    g = genome([(0, "identity", "sum", 0.0, 1.0)], links)
    doc = compile_genome(g, cfg.genome_config).to_dict()
    net = neat.nn.FeedForwardNetwork.create(g, cfg)
    assert [lk["weight"] for lk in doc["nodes"][0]["links"]] == [w for _i, w in net.node_evals[0][5]]
    assert doc["nodes"][0]["links"][0]["weight_hex"] == float.hex(links[0][2])


def _random_dag(seed: int, n_inputs: int, n_hidden: int, n_outputs: int, n_links: int, ff: bool):
    """A wide random genome with scattered node keys (set orders then depend on hashing and resizes)."""
    from codegen_zoo import zoo_config_text

    from toolkit.neat_config import config_from_text

    cfg = config_from_text(zoo_config_text(ff, n_inputs, n_outputs, 0))
    rng = random.Random(seed)
    g = neat.DefaultGenome(seed)
    hidden = rng.sample(range(n_outputs, 50 * (n_hidden + n_outputs)), n_hidden)
    order = list(range(n_outputs)) + hidden
    rank = {k: rng.random() for k in order}
    for k in order:
        ng = neat.genes.DefaultNodeGene(k)
        ng.bias, ng.response, ng.activation, ng.aggregation = rng.uniform(-1, 1), 1.0, "tanh", "sum"
        g.nodes[k] = ng
    sources = [-i - 1 for i in range(n_inputs)] + hidden
    while len(g.connections) < n_links:
        a, b = rng.choice(sources), rng.choice(order)
        if a == b or (ff and a >= 0 and rank[a] <= rank[b]) or (a, b) in g.connections:
            continue
        cg = neat.genes.DefaultConnectionGene((a, b), innovation=len(g.connections))
        cg.weight, cg.enabled = rng.uniform(-2, 2), rng.random() > 0.1
        g.connections[(a, b)] = cg
    return g, cfg


def test_fast_network_construction_matches_neat_python() -> None:
    """The linear-time construction gives neat-python's node evaluations exactly: node order and links."""
    from codegen_zoo import make_genome

    from codegen.prune import network_node_evals

    cases = [make_genome(seed, ff, mutations=40 + seed % 60) + (ff,) for seed in range(60) for ff in (True, False)]
    cases += [_random_dag(seed, 9, 40 + 13 * seed, 3, 150 + 60 * seed, ff) + (ff,) for seed in range(12)
              for ff in (True, False)]
    for g, cfg, ff in cases:
        _net, ref = network_node_evals(g, cfg.genome_config, ff, reference=True)
        _none, fast = network_node_evals(g, cfg.genome_config, ff)
        assert fast == ref, f"genome {g.key} ({'ff' if ff else 'recurrent'})"
