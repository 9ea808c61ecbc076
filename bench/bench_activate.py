"""ns per activation: neat-python's `activate` vs the compiled C controller (loop inside C).

Why a loop inside C: the claim is about the controller's arithmetic on the rover, so Python-to-C
call overhead must not be measured. The harness (`firmware_templates/controller_harness.c.j2`)
runs `<name>_activate` N times between two clock_gettime calls.

Genomes: neat-python's bipedal-walker winner (tests/data), a 730-input fully connected genome with
~800 enabled connections into 2 outputs (built here, seeded), and the shipped champion when
champions/indoor.pkl exists. Targets from issue 3: >= 300x on the bipedal winner, >= 200x
on the 730-input genome. Every build is also checked bit-identical before it is timed.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import neat  # noqa: E402

from codegen.ir import compile_genome  # noqa: E402
from codegen.verify import CTarget, NeatReference, build_c, default_sequences, find_compilers, open_loop  # noqa: E402
from toolkit.neat_config import config_from_text  # noqa: E402
from toolkit.sources import load_source  # noqa: E402

REF = ROOT / "tests" / "data" / "reference-genomes"
TARGETS = {"bipedal": 300.0, "wide730": 200.0}


def wide_genome(num_inputs: int = 730, num_outputs: int = 2, links: int = 822, seed: int = 730):
    """A full_direct genome (every input to every output), disabled down to `links` enabled connections."""
    text = (REF / "bipedal-walker" / "config-feedforward").read_text()
    text = text.replace("num_inputs              = 24", f"num_inputs              = {num_inputs}")
    text = text.replace("num_outputs             = 4", f"num_outputs             = {num_outputs}")
    text = text.replace(
        "initial_connection      = partial_direct 0.5", "initial_connection      = full_direct"
    )
    config = config_from_text(text)
    gc = config.genome_config
    gc.innovation_tracker = neat.innovation.InnovationTracker()
    state = random.getstate()
    random.seed(seed)
    try:
        g = neat.DefaultGenome(seed)
        g.configure_new(gc)
    finally:
        random.setstate(state)
    rng = random.Random(seed)
    keys = list(g.connections)
    for k in rng.sample(keys, len(keys) - links):
        g.connections[k].enabled = False
    for ng in g.nodes.values():
        ng.activation, ng.aggregation = "tanh", "sum"
    return g, config


def neat_ns(net, vec, number: int) -> float:
    # CPU time, not wall time: on a shared machine a descheduled process would count as slow. The C
    # harness measures CLOCK_THREAD_CPUTIME_ID for the same reason.
    best = min(timeit.repeat(lambda: net.activate(vec), number=number, repeat=5, timer=time.thread_time))
    return best / number * 1e9


def bench_one(
    label: str, genome, config, feed_forward: bool, work: Path, iters: int, number: int, compilers: list[str]
) -> list[tuple[str, float, float, float]]:
    prog = compile_genome(genome, config.genome_config, feed_forward)
    make = (
        (lambda: neat.nn.FeedForwardNetwork.create(genome, config))
        if feed_forward
        else (lambda: neat.nn.RecurrentNetwork.create(genome, config))
    )
    rng = random.Random(1)
    vec = [rng.uniform(-1.0, 1.0) for _ in range(prog.num_inputs)]
    base = neat_ns(make(), vec, number)
    rows = []
    for cc in compilers:
        build = build_c(prog, work / label, cc, "-O2")
        tgt = CTarget(build, prog.num_outputs)
        try:
            res = open_loop(
                prog, lambda: NeatReference(make, not feed_forward), [tgt], default_sequences(prog, 0, 100)
            )[0]
            if not res.identical:
                raise SystemExit(f"{label} {cc}: NOT bit-identical, refusing to time it")
            ns = min(tgt.bench(vec, iters) for _ in range(5))
        finally:
            tgt.close()
        rows.append((f"{cc} -O2", base, ns, base / ns))
    print(
        f"\n{label}: {len(prog.nodes)} nodes, {prog.num_links} links, {prog.num_inputs} inputs "
        f"({len(prog.used_inputs)} used); neat-python activate {base:,.0f} ns"
    )
    for name, _b, ns, ratio in rows:
        target = TARGETS.get(label)
        verdict = (
            ""
            if target is None
            else (f"  target >= {target:.0f}x: {'met' if ratio >= target else 'NOT met'}")
        )
        print(
            f"  {name:10s} {ns:9.1f} ns/activation  {ns / max(prog.num_links, 1):6.3f} ns/link  "
            f"{ratio:7.1f}x faster{verdict}"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iters", type=int, default=200_000, help="activations per C timing run")
    ap.add_argument("--number", type=int, default=2000, help="activations per neat-python timing run")
    ap.add_argument("--compilers", default=",".join(find_compilers()))
    args = ap.parse_args(argv)
    compilers = [c for c in args.compilers.split(",") if c]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        bip = load_source(
            REF / "bipedal-walker" / "winner-feedforward.pickle",
            REF / "bipedal-walker" / "config-feedforward",
        )
        bench_one("bipedal", bip.genome, bip.config, True, work, args.iters, args.number, compilers)
        g, cfg = wide_genome()
        bench_one(
            "wide730", g, cfg, True, work, max(args.iters // 20, 1000), max(args.number // 20, 50), compilers
        )
        champ = ROOT / "champions" / "indoor.pkl"
        if champ.exists():
            lg = load_source(champ)
            bench_one(
                "champion", lg.genome, lg.config, lg.feed_forward, work, args.iters, args.number, compilers
            )
        else:
            print(f"\n(no {champ.relative_to(ROOT)}: shipped champion not benchmarked)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
