"""Benchmark 3: population network evaluation vs a neat-python `activate` loop (target >= 50x, exact).

All networks of a 730-input population (indoor.ini, full_direct, a few generations evolved so genomes
have hidden nodes and differ in gene order) evaluated against `neat.nn.FeedForwardNetwork.activate`
called once per (genome, observation), all in CPU seconds of this process, in the same run:

* **native, lockstep population** (`toolkit.native_net.NativePopulation`, the benchmark's claim):
  N genomes, one observation each -> N outputs in ONE C call of the exact interpreter (neat's node
  order and link order, neat's float operations, glibc libm as CPython calls it). Checked bit for
  bit against neat here. PASS/FAIL is printed against the 50x target.
* **native, single genome** (`toolkit.native_net.NativeNetwork`, what `NetworkPolicy` uses in every
  episode step): one C call per (genome, observation), fed an ndarray row (`activate_array`) or a
  Python list (`activate`, the drop-in; the list -> doubles conversion is most of its cost).
* earlier numpy attempts, for reference (``--numpy``): **exact, batched over observations**
  (`ExactBatchNetwork`: one genome, a batch of observations, each node's sum as a row-wise `cumsum`
  in neat's link order -- an accumulate, so strictly sequential, Python 3.11 `sum` exactly; only
  where a whole trace is known in advance), **exact, lockstep over genomes**
  (`ExactLockstepPopulation`, the same trick with one column per genome), and **float matmul**
  (dense weights and BLAS: a different summation order, NOT exact, never used in evolution).

    python bench/bench_population_eval.py [--pop 100] [--batch 300] [--generations 3] [--numpy]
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

from toolkit import native_net, neat_speedups  # noqa: E402

TARGET = 50.0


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
    ap.add_argument("--batch", type=int, default=300, help="observations per genome")
    ap.add_argument("--generations", type=int, default=3, help="evolve first, so genomes have hidden nodes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--numpy", action="store_true", help="also time the earlier numpy methods")
    args = ap.parse_args(argv)

    lib = native_net.library()
    if lib is None:
        print(f"native evaluation unavailable: {native_net.unavailable_reason()}")
        return 1
    genomes, config = evolved_population(args.pop, args.generations, args.seed)
    nets = [neat.nn.FeedForwardNetwork.create(g, config) for g in genomes]
    hidden = sum(1 for net in nets if len(net.node_evals) > 2)
    links = sum(len(e[5]) for net in nets for e in net.node_evals)
    rng = np.random.default_rng(args.seed)
    obs = rng.uniform(0.0, 1.0, size=(args.batch, 730))
    rows = obs.tolist()
    print(f"pop {len(nets)} networks, 730 inputs, {hidden} with hidden nodes, {links / len(nets):.0f} links each "
          f"on average; {args.batch} observations/genome; library {lib.path.name}")

    t0 = time.process_time()
    pop = native_net.NativePopulation(nets)
    t_pop_setup = time.process_time() - t0
    assert pop.native_count == len(nets), pop.fallback_reasons
    t0 = time.process_time()
    singles = [native_net.NativeNetwork(net) for net in nets]
    t_setup = time.process_time() - t0
    n, calls = len(nets), len(nets) * args.batch

    def step_obs(b: int) -> np.ndarray:
        """The N rovers' observations of step b, assembled (untimed) just before the call, as a lockstep
        evaluator would assemble them from its N envs."""
        return np.ascontiguousarray(np.repeat(obs[b : b + 1], n, axis=0))

    def blocks() -> dict[str, tuple[float, np.ndarray]]:
        """Each method timed on its own, all its calls back to back (warm caches, as the baseline)."""
        res = {}
        t0 = time.process_time()
        res["neat"] = (0.0, np.array([[net.activate(row) for row in rows] for net in nets]))
        res["neat"] = (time.process_time() - t0, res["neat"][1])
        out = np.empty((n, 2))
        pop_out = np.empty((args.batch, n, 2))
        t_pop = 0.0
        for b in range(args.batch):
            this = step_obs(b)
            t0 = time.process_time()
            pop.activate(this, out)
            t_pop += time.process_time() - t0
            pop_out[b] = out
        res["pop"] = (t_pop, np.transpose(pop_out, (1, 0, 2)))
        obs_rows = list(obs)
        t0 = time.process_time()
        got = np.array([[single.activate_array(row) for row in obs_rows] for single in singles])
        res["array"] = (time.process_time() - t0, got)
        t0 = time.process_time()
        got = np.array([[single.activate(row) for row in rows] for single in singles])
        res["list"] = (time.process_time() - t0, got)
        return res

    def interleaved() -> dict[str, tuple[float, np.ndarray]]:
        """All four in one loop, observation by observation: every method sees the same load, and each
        native call finds its ~2 MB (weights, link sources, observations) evicted by neat's ~15 MB of
        Python objects -- the cache-cold case of a lockstep evaluator between env steps."""
        spent = dict.fromkeys(("neat", "pop", "array", "list"), 0.0)
        outs = {k: np.empty((n, args.batch, 2)) for k in spent}
        out = np.empty((n, 2))
        for b in range(args.batch):
            row, row_arr, this = rows[b], obs[b], step_obs(b)
            t0 = time.process_time()
            outs["neat"][:, b] = [net.activate(row) for net in nets]
            t1 = time.process_time()
            pop.activate(this, out)
            t2 = time.process_time()
            outs["array"][:, b] = [single.activate_array(row_arr) for single in singles]
            t3 = time.process_time()
            outs["list"][:, b] = [single.activate(row) for single in singles]
            t4 = time.process_time()
            outs["pop"][:, b] = out
            for k, dt in zip(spent, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                spent[k] += dt
        return {k: (spent[k], outs[k]) for k in spent}

    labels = {"pop": "native, lockstep population     ", "array": "native, single genome (ndarray) ",
              "list": "native, single genome (list)    "}
    notes = {"pop": "", "array": "  (NetworkPolicy's path)", "list": "  (drop-in activate(list) -> list)"}
    ok = True
    verdict = "FAIL"
    warm: tuple[float, np.ndarray] = (0.0, np.empty(0))
    for phase, (title, run) in enumerate((
            ("each method timed in its own block, warm caches (the benchmark's measure)", blocks),
            ("interleaved per observation, caches shared with neat's loop (cache-cold native calls)", interleaved))):
        res = run()
        base, ref = res["neat"]
        if phase == 0:
            warm = (base, ref)
        print(f"CPU seconds of this process (time.process_time), same run -- {title}:")
        print(f"neat-python activate loop        {base:8.3f} s  ({1e6 * base / calls:6.1f} us/call)  reference")
        for key in ("pop", "array", "list"):
            t, got = res[key]
            same = bits_equal(got, ref)
            ok = ok and same
            extra = notes[key]
            if key == "pop":
                mark = "PASS" if same and base / t >= TARGET else "FAIL"
                if phase == 0:
                    verdict = mark
                extra = f"  {mark} (target >= {TARGET:.0f}x)" + ("" if phase == 0 else ", reported only")
            print(f"{labels[key]} {t:8.3f} s  ({1e6 * t / calls:6.2f} us/call)  ratio {base / t:6.1f}x  "
                  f"bit-identical: {same}{extra}")
    print(f"set-up from neat's networks: population {t_pop_setup:.3f} s for {n} networks (once per generation), "
          f"single {1e3 * t_setup / n:.2f} ms per network")

    if args.numpy:  # against the warm baseline (block-timed, as these were always measured)
        base, ref = warm
        t0 = time.process_time()
        batched = np.array([ExactBatchNetwork(net).activate_batch(obs) for net in nets])
        t_batch = time.process_time() - t0
        ok_b = bits_equal(batched, ref)
        print(f"numpy exact, batched over obs    {t_batch:8.3f} s  ratio {base / t_batch:6.1f}x  bit-identical: {ok_b}")
        t0 = time.process_time()
        lock = ExactLockstepPopulation(nets)
        lock_out = np.array([lock.activate(np.repeat(obs[s : s + 1], len(nets), axis=0)) for s in range(args.batch)])
        t_lock = time.process_time() - t0
        ok_l = bits_equal(np.transpose(lock_out, (1, 0, 2)), ref)
        print(f"numpy exact, lockstep            {t_lock:8.3f} s  ratio {base / t_lock:6.1f}x  bit-identical: {ok_l}"
              "  (incl. set-up)")
        run = dense_matmul_factory(nets, genomes, config)
        t0 = time.process_time()
        dense = np.array([run(np.repeat(obs[s : s + 1], len(nets), axis=0)) for s in range(args.batch)])
        t_dense = time.process_time() - t0
        direct_only = [g for g, net in enumerate(nets) if len(net.node_evals) == 2]
        diff = (float(np.max(np.abs(np.transpose(dense, (1, 0, 2))[direct_only] - ref[direct_only])))
                if direct_only else 0.0)
        print(f"float matmul (BENCHMARK ONLY)    {t_dense:8.3f} s  ratio {base / t_dense:6.1f}x  NOT exact: "
              f"max |diff| {diff:.3g} on the {len(direct_only)} direct-only genomes")
        ok = ok and ok_b and ok_l
    print(f"benchmark 3 (lockstep population, exact, >= {TARGET:.0f}x): {verdict}")
    return 0 if ok and verdict == "PASS" else 1


if __name__ == "__main__":
    raise SystemExit(main())
