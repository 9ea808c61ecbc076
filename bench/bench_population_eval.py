"""Benchmark 3 (partial): population network evaluation vs a neat-python `activate` loop.

All networks of a 730-input population (indoor.ini, full_direct, a few generations evolved so genomes
have hidden nodes and differ in gene order) evaluated three ways, against
`neat.nn.FeedForwardNetwork.activate` called once per (genome, observation):

* **exact, batched over observations** (`ExactBatchNetwork`): one genome, a batch of observations
  (e.g. a recorded trace). Each node's sum runs over its links *in neat's link order*, vectorised
  across the batch only, so every element sees exactly neat's sequence of float operations
  (``((0.0 + v1*w1) + v2*w2) + ...``, Python 3.11 `sum`, via a row-wise `cumsum`, which is an
  accumulate and so strictly sequential); bias/response/activation are applied
  per element with neat's own functions (numpy's SIMD tanh/exp may differ in the last bit). Checked
  bit for bit against neat here. Usable wherever a whole trace is known in advance (verification
  replays); NOT for closed-loop episodes, whose next observation depends on this action.
* **exact, lockstep over genomes** (`ExactLockstepPopulation`): one observation per genome (N rovers
  stepping together), links padded into slots and masked, again summed in each genome's own order.
  Same accumulate trick with one row per genome; each genome reads its sum at its own link count.
* **float matmul** (benchmark-only, NOT exact): dense weight matrices and BLAS. Different summation
  order, so results differ in the last bits (max |diff| printed); never used in evolution.

    python bench/bench_population_eval.py [--pop 100] [--batch 200] [--generations 3]
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import neat  # noqa: E402
from neat.aggregations import sum_aggregation  # noqa: E402

from toolkit import neat_speedups  # noqa: E402


class ExactBatchNetwork:
    """neat's FeedForwardNetwork.activate for a batch of observations at once, bit-identical."""

    def __init__(self, net: neat.nn.FeedForwardNetwork) -> None:
        for _, _, agg, _, _, _ in net.node_evals:
            if agg is not sum_aggregation:
                raise NotImplementedError("exact batching implemented for the sum aggregation only")
        self.net = net
        self.col = {k: j for j, k in enumerate(net.input_nodes)}
        self.slot = dict(self.col)
        for k in sorted({n for n, *_ in net.node_evals} | set(net.output_nodes)):
            self.slot.setdefault(k, len(self.slot))
        self.width = len(self.slot)
        self.out = [self.slot[k] for k in net.output_nodes]
        self.plan = [
            (
                node,
                act,
                bias,
                response,
                np.array([self.slot[i] for i, _ in links], dtype=np.int64),
                np.array([w for _, w in links], dtype=np.float64),
            )
            for node, act, _agg, bias, response, links in net.node_evals
        ]

    def activate_batch(self, observations: np.ndarray) -> np.ndarray:
        """(B, num_inputs) -> (B, num_outputs), element [b] == net.activate(observations[b]).

        A node's products x_i * w_i go into rows 1.. of a (1 + L, B) matrix whose row 0 is 0.0;
        `cumsum` down the rows (an accumulate: every partial sum is an output, so it cannot be
        reassociated) then gives each column ((0.0 + p1) + p2) + ..., Python's `sum` exactly.
        """
        b = observations.shape[0]
        values = np.zeros((self.width, b))  # one row per node: gathers copy whole rows
        values[: len(self.col)] = observations.T
        for node, act, bias, response, src, w in self.plan:
            prods = np.zeros((1 + len(w), b))
            np.multiply(values[src], w[:, None], out=prods[1:])
            # accumulate down axis 0: each row is the previous partial sum plus one product
            sums = np.cumsum(prods, axis=0)[-1]
            values[self.slot[node]] = [act(bias + response * s) for s in sums.tolist()]
        return values[self.out].T


class ExactLockstepPopulation:
    """One observation per genome per step for N feed-forward genomes, bit-identical to activate."""

    def __init__(self, nets: list[neat.nn.FeedForwardNetwork]) -> None:
        self.nets = nets
        self.n = len(nets)
        self.num_inputs = len(nets[0].input_nodes)
        # Slot s of step t: (node position t) for every genome; nodes are evaluated in each
        # genome's own order, links of a node in its own order, padded to the longest and masked.
        self.steps = max(len(net.node_evals) for net in nets)
        self.plans = []
        for t in range(self.steps):
            width = max((len(net.node_evals[t][5]) for net in nets if t < len(net.node_evals)), default=0)
            src = np.zeros((self.n, width), dtype=np.int64)
            w = np.zeros((self.n, width))
            lengths = np.zeros(self.n, dtype=np.int64)
            dst = np.full(self.n, -1, dtype=np.int64)
            post = []
            for g, net in enumerate(nets):
                if t >= len(net.node_evals):
                    post.append(None)
                    continue
                node, act, agg, bias, response, links = net.node_evals[t]
                if agg is not sum_aggregation:
                    raise NotImplementedError("exact batching implemented for the sum aggregation only")
                slot_of = self._slots(net)
                dst[g] = slot_of[node]
                for j, (i, wt) in enumerate(links):
                    src[g, j], w[g, j] = slot_of[i], wt
                lengths[g] = len(links)
                post.append((act, bias, response))
            self.plans.append((src, w, lengths, dst, post))
        self.out_slots = np.array([[self._slots(net)[k] for k in net.output_nodes] for net in nets])

    def _slots(self, net: neat.nn.FeedForwardNetwork) -> dict[int, int]:
        """Value slots: inputs first (their order), then every other node key in sorted order."""
        cache = getattr(self, "_slot_cache", {})
        self._slot_cache = cache
        got = cache.get(id(net))
        if got is None:
            got = {k: j for j, k in enumerate(net.input_nodes)}
            others = sorted({n for n, *_ in net.node_evals} | set(net.output_nodes))
            for k in others:
                got.setdefault(k, len(got))
            cache[id(net)] = got
        return got

    def activate(self, observations: np.ndarray) -> np.ndarray:
        """(N, num_inputs) -> (N, num_outputs): row g == nets[g].activate(observations[g])."""
        width = max(max(s.values()) for s in self._slot_cache.values()) + 1
        values = np.zeros((width, self.n))  # column g: genome g's node values
        values[: self.num_inputs] = observations.T
        cols = np.arange(self.n)
        for src, w, lengths, dst, post in self.plans:
            # Same accumulate trick, one column per genome; each genome reads its sum at its own link
            # count, so padding is never added (adding +0.0 would turn a -0.0 sum into +0.0).
            prods = np.zeros((1 + src.shape[1], self.n))
            np.multiply(values[src.T, cols], w.T, out=prods[1:])
            sums = np.cumsum(prods, axis=0)[lengths, cols].tolist()
            for g, p in enumerate(post):
                if p is not None:
                    act, bias, response = p
                    values[dst[g], g] = act(bias + response * sums[g])
        return values[self.out_slots, cols[:, None]]


def dense_matmul_factory(nets: list[neat.nn.FeedForwardNetwork], genomes: list[Any], config: Any) -> Any:
    """Benchmark-only: direct input->output weights as one (N, I, O) tensor, hidden nodes ignored."""
    n, i_n, o_n = len(nets), len(config.genome_config.input_keys), len(config.genome_config.output_keys)
    w = np.zeros((n, i_n, o_n))
    bias = np.zeros((n, o_n))
    kind = np.zeros((n, o_n), dtype=np.int64)  # 0 tanh, 1 relu, 2 sigmoid
    for g, genome in enumerate(genomes):
        for (a, b), cg in genome.connections.items():
            if cg.enabled and a < 0 and 0 <= b < o_n:
                w[g, -a - 1, b] = cg.weight
        for o in range(o_n):
            bias[g, o] = genome.nodes[o].bias
            kind[g, o] = {"tanh": 0, "relu": 1, "sigmoid": 2}[genome.nodes[o].activation]

    def run(observations: np.ndarray) -> np.ndarray:
        z = bias + np.einsum("ni,nio->no", observations, w)  # response is 1.0 in indoor.ini
        tanh = np.tanh(np.clip(2.5 * z, -60, 60))
        sig = 1.0 / (1.0 + np.exp(-np.clip(5.0 * z, -60, 60)))
        return np.where(kind == 0, tanh, np.where(kind == 1, np.maximum(z, 0.0), sig))

    return run


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and all(
        struct.pack("<d", x) == struct.pack("<d", y)
        for x, y in zip(a.ravel().tolist(), b.ravel().tolist(), strict=True)
    )


def evolved_population(pop_size: int, generations: int, seed: int) -> tuple[list[Any], Any]:
    from toolkit.neat_config import config_from_text, render_config

    config = config_from_text(render_config("indoor", num_inputs=730, pop_size=pop_size))
    with neat_speedups.installed():
        pop = neat.Population(config, seed=seed)

        def fitness(genomes: list[tuple[int, Any]], cfg: Any) -> None:
            for _, g in genomes:
                g.fitness = math.sin(math.fsum(c.weight for c in g.connections.values()))

        pop.run(fitness, generations)
    return list(pop.population.values()), config


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--batch", type=int, default=300, help="observations per genome (batched mode)")
    ap.add_argument("--generations", type=int, default=3, help="evolve first, so genomes have hidden nodes")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    genomes, config = evolved_population(args.pop, args.generations, args.seed)
    nets = [neat.nn.FeedForwardNetwork.create(g, config) for g in genomes]
    hidden = sum(1 for net in nets if len(net.node_evals) > 2)
    rng = np.random.default_rng(args.seed)
    obs = rng.uniform(0.0, 1.0, size=(args.batch, 730))
    print(
        f"pop {len(nets)} networks, 730 inputs, {hidden} with hidden nodes; batch {args.batch} observations/genome"
    )

    # Baseline: neat-python's activate, one call per (genome, observation).
    t0 = time.process_time()
    ref = np.array([[net.activate(row) for row in obs.tolist()] for net in nets])  # (N, B, O)
    base = time.process_time() - t0
    calls = len(nets) * args.batch
    print("CPU seconds of this process (time.process_time), all from this run:")
    print(f"neat-python activate loop       {base:8.3f} s  ({1e6 * base / calls:6.1f} us/call)")

    t0 = time.process_time()
    batched = np.array([ExactBatchNetwork(net).activate_batch(obs) for net in nets])
    t_batch = time.process_time() - t0
    ok = bits_equal(batched, ref)
    print(
        f"exact, batched over obs         {t_batch:8.3f} s  ratio {base / t_batch:6.1f}x  bit-identical: {ok}"
    )

    steps = args.batch
    t0 = time.process_time()
    lock = ExactLockstepPopulation(nets)
    lock_out = np.array([lock.activate(np.repeat(obs[s : s + 1], len(nets), axis=0)) for s in range(steps)])
    t_lock = time.process_time() - t0
    ok_lock = bits_equal(np.transpose(lock_out, (1, 0, 2)), ref[:, :steps])
    t_base_steps = base * steps / args.batch
    print(
        f"exact, lockstep over genomes    {t_lock:8.3f} s  ratio {t_base_steps / t_lock:6.1f}x  "
        f"bit-identical: {ok_lock}  (incl. set-up)"
    )

    run = dense_matmul_factory(nets, genomes, config)
    t0 = time.process_time()
    dense = np.array([run(np.repeat(obs[s : s + 1], len(nets), axis=0)) for s in range(args.batch)])
    t_dense = time.process_time() - t0
    direct_only = [g for g, net in enumerate(nets) if len(net.node_evals) == 2]
    diff = (
        float(np.max(np.abs(np.transpose(dense, (1, 0, 2))[direct_only] - ref[direct_only])))
        if direct_only
        else 0.0
    )
    print(
        f"float matmul (BENCHMARK ONLY)   {t_dense:8.3f} s  ratio {base / t_dense:6.1f}x  NOT exact: max |diff| "
        f"{diff:.3g} on the {len(direct_only)} direct-only genomes"
    )
    return 0 if ok and ok_lock else 1


if __name__ == "__main__":
    raise SystemExit(main())
