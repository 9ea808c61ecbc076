"""Evolve a rover controller with NEAT (neat-python 2.x) in the simulator.

Writes DIR/config.ini, layout.json, run.json, stats.csv, fitness.png, checkpoints/ and
DIR/champion.pkl (the champion bundle). A seeded run gives the same champion for any --workers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from toolkit.errors import ToolkitError

# Defaults for a run that is quick on a laptop yet not a one-map fluke. None = "not given", so that
# --resume can tell a conflicting option from an omitted one.
DEFAULTS = {
    "scenario": "indoor",
    "pop": 100,
    "seed": 0,
    "episodes": 3,
    "lidar_sectors": 16,
    "goal_mode": "beacons",
    "lidar_range_m": None,  # the scenario's LIDAR range
    "lidar_encoding": "range",
    "pooled_beacons": False,
    "max_time_s": None,  # the scenario's task limit
    "control_dt": 0.1,
    "validation_episodes": 5,
    "validation_candidates": 3,
}


def add_parser(p: argparse.ArgumentParser) -> None:
    from toolkit.neat_config import available_scenarios

    p.add_argument("--scenario", choices=available_scenarios() or ["indoor"], default=None,
                   help="scenario (selects the env and the shipped neat-python config; default indoor)")
    p.add_argument("--generations", type=int, default=10, metavar="N",
                   help="total generations of the run, including any resumed ones (default 10)")
    p.add_argument("--pop", type=int, default=None, metavar="N", help="population size (default 100, the research's)")
    p.add_argument("--seed", type=int, default=None, metavar="S",
                   help="run seed: fixes neat-python's RNG and every episode's map (default 0)")
    p.add_argument("--workers", type=int, default=None, metavar="W",
                   help="evaluation processes (default: all cores); does not change the result")
    p.add_argument("--episodes", type=int, default=None, metavar="E",
                   help="episodes per genome per generation, fitness = their mean (default 3)")
    p.add_argument("--lidar-sectors", type=int, default=None, metavar="K", dest="lidar_sectors",
                   help="pool the 720 LIDAR rays into K min-range sectors; 0 = all 720 rays (default 16)")
    p.add_argument("--goal-mode", choices=["beacons", "vector"], default=None, dest="goal_mode",
                   help="goal inputs: left/right beacons per target, or a vector to the next target (default beacons)")
    p.add_argument("--lidar-range", type=float, default=None, metavar="METRES", dest="lidar_range_m",
                   help="clip the LIDAR ranges at METRES and scale them to [0, 1] of it (default: the scenario's, "
                        "indoor 10, outside 20); a shorter range spends the inputs on the near obstacles")
    p.add_argument("--lidar-encoding", choices=["range", "proximity"], default=None, dest="lidar_encoding",
                   help="LIDAR inputs as range d/R (1 = free) or proximity 1 - d/R (0 = free), in which a weight "
                        "acts only when something is within range (default range)")
    p.add_argument("--pooled-beacons", action="store_true", default=None, dest="pooled_beacons",
                   help="with --goal-mode beacons: one left/right beacon pair, lit by any unvisited target, instead "
                        "of a pair per target (to a memoryless controller the targets are alike: two weights to "
                        "find, not two per target)")
    p.add_argument("--max-time", type=float, default=None, metavar="SECONDS", dest="max_time_s",
                   help="simulated seconds per episode (default: the scenario's task limit: indoor 300, rescue 1200, "
                        "inspection 1500)")
    p.add_argument("--control-dt", type=float, default=None, metavar="SECONDS", dest="control_dt",
                   help="control period in seconds (default 0.1)")
    p.add_argument("--validation-episodes", type=int, default=None, metavar="V", dest="validation_episodes",
                   help="re-score each generation's top genomes on V fixed validation maps and keep the best "
                        "validation mean as champion; 0 = best training fitness (default 5)")
    p.add_argument("--validation-candidates", type=int, default=None, metavar="K", dest="validation_candidates",
                   help="how many of each generation's top genomes are re-scored (default 3)")
    p.add_argument("--checkpoint-every", type=int, default=1, metavar="N",
                   help="write a neat-python checkpoint every N generations (default 1)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="run directory (required unless --resume, which defaults to the checkpoint's run)")
    p.add_argument("--resume", type=Path, default=None, metavar="CHECKPOINT",
                   help="continue from DIR/checkpoints/neat-checkpoint-G (experiment options come from it)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="evaluate on a running Dask scheduler (e.g. tcp://host:8786) instead of a local pool")
    p.add_argument("--dask-local", type=int, default=None, metavar="N", dest="dask_local",
                   help="evaluate on a local Dask cluster of N worker processes")
    g = p.add_argument_group("evolution features (opt-in; see docs/evolution.md)")
    g.add_argument("--recurrent", action="store_true", default=None,
                   help="evolve recurrent networks (config feed_forward = False); export/verify/SITL handle them")
    g.add_argument("--hidden", type=int, default=None, metavar="N",
                   help="start every first-generation genome with N hidden nodes, fully connected (config "
                        "num_hidden; default 0, the research's)")
    g.add_argument("--aggregations", default=None, metavar="NAMES",
                   help="node aggregations evolution may choose, comma-separated, sum among them (e.g. sum,min,max: "
                        "a min node computes the nearest of several sectors); config aggregation_options, "
                        "mutated at activation_mutate_rate; default sum only, the research's")
    g.add_argument("--activations", default=None, metavar="NAMES",
                   help="node activations evolution may choose, comma-separated, tanh among them (e.g. tanh: an "
                        "output that mutates to relu or sigmoid can no longer go negative); config "
                        "activation_options; default tanh,relu,sigmoid, the research's")
    for attribute, why in (("bias", "an output whose bias must sit near 0, like rescue's turn"),
                           ("weight", "a local search near a good champion, e.g. with --init-from")):
        g.add_argument(f"--{attribute}-mutate-power", type=float, default=None, metavar="P",
                       dest=f"{attribute}_mutate_power",
                       help=f"standard deviation of a {attribute} mutation (config {attribute}_mutate_power; shipped 0.5): "
                            f"smaller steps for {why}")
        g.add_argument(f"--{attribute}-replace-rate", type=float, default=None, metavar="R",
                       dest=f"{attribute}_replace_rate",
                       help=f"probability that a child's {attribute} is redrawn from the initial distribution (config "
                            f"{attribute}_replace_rate; shipped 0.1)")
    g.add_argument("--initial-connection", default=None, metavar="MODE", dest="initial_connection",
                   help="how first-generation genomes are wired (config initial_connection; shipped full_direct, "
                        "the research's): partial_direct:F wires a random fraction F of the input-output pairs, "
                        "fs_neat one input to each output, unconnected none; evolution adds what it needs")
    g.add_argument("--ignore-inputs", default=None, metavar="NAMES", dest="ignore_inputs",
                   help="layout inputs evolution may not connect, comma-separated (e.g. heading_sin,heading_cos: "
                        "no compass follower); the layout and firmware keep them, the network ignores them")
    g.add_argument("--novelty", action="store_true", default=None,
                   help="novelty search: k-nearest novelty of a behaviour descriptor (final position, coverage) "
                        "against the generation and an archive")
    g.add_argument("--novelty-weight", type=float, default=None, metavar="W", dest="novelty_weight",
                   help="fitness = (1-W) * objective + W * novelty, both min-max scaled per generation "
                        "(default 1.0: pure novelty; the champion is always chosen on the objective)")
    g.add_argument("--novelty-k", type=int, default=None, metavar="K", dest="novelty_k",
                   help="nearest neighbours in the novelty score (default 15)")
    g.add_argument("--no-exploration", action="store_true", default=None, dest="no_exploration",
                   help="ablation: leave the exploration (new-cell) term out of the fitness")
    g.add_argument("--charge-early-end", action="store_true", default=None, dest="charge_early_end",
                   help="charge an episode that ends early (stuck, severe crash) the time term of the seconds it "
                        "did not drive, so stopping dead is no longer safer than searching (training only: eval "
                        "reports the standard reward)")
    g.add_argument("--collision-penalty", type=float, default=None, metavar="P", dest="collision_penalty",
                   help="train with a cost of P per collision instead of the scenario's 500 (training only: eval "
                        "reports the standard reward and counts every collision)")
    g.add_argument("--goal-progress", type=float, default=None, metavar="W", dest="goal_progress",
                   help="train with W per metre closed on the next goal (the target the goal vector shows): "
                        "potential-based shaping towards the targets (training only; default 0, off)")
    g.add_argument("--exploration-cap", type=int, default=None, metavar="CELLS", dest="exploration_cap",
                   help="train paying the exploration term for up to CELLS new 5 m cells instead of the scenario's "
                        "cap (rescue 60: after it, driving only costs, so evolution learns to slow down; training "
                        "only: eval reports the standard reward)")
    g.add_argument("--reinject-every", type=int, default=None, metavar="K", dest="reinject_every",
                   help="every K generations replace the --reinject N weakest offspring with fresh minimal genomes")
    g.add_argument("--reinject", type=int, default=None, metavar="N", help="genomes re-injected (with --reinject-every)")
    g.add_argument("--stagnation-boost", type=int, default=None, metavar="P", dest="stagnation_boost",
                   help="when the champion has not improved for P generations, raise structural mutation rates "
                        "for --boost-generations (logged in stats.csv)")
    g.add_argument("--boost-generations", type=int, default=None, metavar="G", dest="boost_generations",
                   help="how long a boost lasts (default 20, the research's)")
    g.add_argument("--boost-conn-add", type=float, default=None, metavar="P", dest="boost_conn_add",
                   help="conn_add_prob during a boost (default 0.6, the research's; shipped 0.5)")
    g.add_argument("--boost-node-add", type=float, default=None, metavar="P", dest="boost_node_add",
                   help="node_add_prob during a boost (default: unchanged)")
    g.add_argument("--init-from", type=Path, default=None, metavar="CHAMPION", dest="init_from",
                   help="transfer: seed the first generation with clones of this champion bundle and mutated "
                        "copies; inputs are matched by name, so other scenarios work where the champion's inputs exist")
    g.add_argument("--init-clones", type=int, default=None, metavar="N", dest="init_clones",
                   help="exact clones among the first generation with --init-from (default 20; the rest are mutated)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (still prints a summary)")
    p.add_argument("--no-fast-neat", action="store_true",
                   help="use stock neat-python reproduction instead of the toolkit's exact speed-up "
                        "(same offspring either way; for comparison only)")
    p.add_argument("--lockstep", action="store_true",
                   help="evaluate each worker's genomes together: one env per genome, one native network call "
                        "per step (same fitness bit for bit; docs/performance.md section 3)")


def run(args: argparse.Namespace) -> int:
    from toolkit.evaluators import default_workers
    from toolkit.evolve import EvolveOptions, run_evolution

    if args.resume is not None:
        args.resume = Path(args.resume)
        if not args.resume.is_file():
            raise ToolkitError(f"--resume {args.resume}: no such checkpoint file")
        if args.out is None:
            parent = args.resume.resolve().parent
            args.out = parent.parent if parent.name == "checkpoints" else parent
        _check_resume_conflicts(args)
    elif args.out is None:
        raise ToolkitError("--out DIR is required (where the run's files and champion.pkl go)")

    from toolkit.evolve import FEATURE_DEFAULTS

    features = {k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in FEATURE_DEFAULTS.items()}
    if features["boost_conn_add"] is None:
        features["boost_conn_add"] = FEATURE_DEFAULTS["boost_conn_add"]
    opts = EvolveOptions(
        out=args.out,
        **features,
        generations=args.generations,
        workers=args.workers if args.workers is not None else default_workers(),
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        progress=not args.no_progress,
        fast_neat=not args.no_fast_neat,
        **{k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in DEFAULTS.items()},
    )
    factory = None
    if args.dask is not None or args.dask_local is not None:
        import functools

        if args.lockstep:
            raise ToolkitError("--lockstep does not combine with --dask/--dask-local (Dask workers take one genome each)")
        from toolkit.dask_evaluator import make_evaluator  # only imported (and needs dask) when asked for

        factory = functools.partial(make_evaluator, dask_address=args.dask, dask_local=args.dask_local)
    elif args.lockstep:
        import functools

        from toolkit.evaluators import GenomeEvaluator

        factory = functools.partial(GenomeEvaluator, lockstep=True)
    result = run_evolution(opts, make_evaluator=factory)
    c = result.champion
    scored = (f"mean of {opts.validation_episodes} fixed validation maps" if opts.validation_episodes
              else f"mean of {opts.episodes} training episodes")
    print(f"champion: fitness {c.fitness:.2f} ({scored}), "
          f"{len(c.genome.nodes)} nodes, {sum(1 for g in c.genome.connections.values() if g.enabled)} enabled "
          f"connections, {c.layout.get('name', '?')} layout ({len(c.layout.get('inputs', []))} inputs)")
    print(f"generations: {result.generations} ({result.new_generations} this run), "
          f"{result.seconds_per_generation:.2f} s/generation, {result.env_steps} env steps, "
          f"{result.env_steps_per_s:.0f} env steps/s with {opts.workers} worker(s)")
    print(f"wrote {result.champion_path}, {result.out / 'stats.csv'}, {result.out / 'fitness.png'}")
    return 0


def _check_resume_conflicts(args: argparse.Namespace) -> None:
    """On --resume the experiment options come from the checkpoint; an explicit different one is an error."""
    from toolkit.checkpoints import restore_checkpoint

    _, meta = restore_checkpoint(args.resume)
    saved = meta["options"]
    scenario = saved.get("scenario", DEFAULTS["scenario"])
    clashes = []
    for key in DEFAULTS:
        given = getattr(args, key)
        was = saved.get(key, DEFAULTS[key])
        if given is not None and _canonical(key, given, scenario) != _canonical(key, was, scenario):
            clashes.append(f"{key}={given!r} (checkpoint: {was!r})")
    from toolkit.evolve import FEATURE_DEFAULTS

    saved_features = meta.get("features", {})
    for key, default in FEATURE_DEFAULTS.items():
        given = getattr(args, key, None)
        was = saved_features.get(key, default)
        if given is not None and _canonical(key, given, scenario) != _canonical(key, was, scenario):
            clashes.append(f"{key}={given!r} (checkpoint: {was!r})")
    if clashes:
        raise ToolkitError("--resume continues the checkpointed experiment; these options differ: " + ", ".join(clashes))


def _canonical(key: str, value: object, scenario: str) -> object:
    """One spelling per meaning, so that repeating a run's own option on --resume is not a conflict.

    Why: a checkpoint records `None` for "the scenario's LIDAR range" and the normalised
    `--aggregations` list; `--lidar-range 20` or `--aggregations "sum, max"` say the same thing.
    """
    if key == "lidar_range_m":
        from sim.layout import default_lidar_range_m

        return float(value) if value is not None else default_lidar_range_m(scenario)
    if key == "aggregations" and value is not None:
        from toolkit.features import parse_aggregations

        return parse_aggregations(str(value))
    if key == "activations" and value is not None:
        from toolkit.features import parse_activations

        return parse_activations(str(value))
    if key == "initial_connection" and value is not None:
        from toolkit.features import parse_initial_connection

        return parse_initial_connection(str(value))
    if key == "ignore_inputs" and value is not None:
        return frozenset(n.strip() for n in str(value).split(",") if n.strip())
    if key == "init_from" and value is not None:
        return str(value)
    return value
