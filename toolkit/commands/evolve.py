"""Evolve a rover controller with NEAT (neat-python 2.x) in the simulator, as a run spec says.

`toolkit evolve SPEC.toml --out DIR [--set PATH=VALUE ...]` runs the spec (docs/spec.md lists every
field); without SPEC the declared defaults for `--scenario` are the spec. A spec with [[stage]]
tables runs each stage into DIR/<stage>, each seeded from the previous stage's champion. Each run
directory holds spec.toml, config.ini, layout.json, run.json, stats.csv, fitness.png, checkpoints/
and champion.pkl. A seeded run gives the same champion for any --workers.
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError
from toolkit.spec import RunSpec, Stage, flag_fields, parse_assignment

_ALIAS = "_alias__"  # argparse dest prefix of the flags that set a spec field

# The flags that only rewrote one neat-python item are gone (the shipped INI declares those items);
# given one, the error names the --set that replaces it, so an old command line is easy to port.
_NEAT_ITEM_FLAGS = {"--recurrent": "feed_forward=false", "--hidden": "num_hidden=N",
                    "--aggregations": "aggregation_options='sum min max' (and aggregation_mutate_rate=0.1)",
                    "--activations": "activation_options=tanh", "--bias-mutate-power": "bias_mutate_power=P",
                    "--bias-replace-rate": "bias_replace_rate=R", "--weight-mutate-power": "weight_mutate_power=P",
                    "--weight-replace-rate": "weight_replace_rate=R", "--initial-connection": "initial_connection=MODE"}


class _NeatItemFlag(argparse.Action):
    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        parser.error(f"{option_string} is now a neat-python item of the spec: "
                     f"--set neat.DefaultGenome.{_NEAT_ITEM_FLAGS[str(option_string)]}")


def add_parser(p: argparse.ArgumentParser) -> None:
    from toolkit.neat_config import available_scenarios

    p.add_argument("spec", nargs="?", type=Path, default=None, metavar="SPEC.toml",
                   help="run spec (TOML; docs/spec.md); champions/<scenario>.toml reproduce the shipped champions")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="run directory (required unless --resume, which defaults to the checkpoint's run)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", dest="assignments",
                   help="override one spec field, e.g. env.max_time=600 or neat.DefaultGenome.bias_mutate_power=0.1 "
                        "(repeatable; applied last, to every stage)")
    p.add_argument("--resume", type=Path, default=None, metavar="CHECKPOINT",
                   help="continue from DIR/checkpoints/neat-checkpoint-G (the spec comes from it; a different "
                        "one is refused)")
    p.add_argument("--workers", type=int, default=None, metavar="W",
                   help="evaluation processes (default: all cores); does not change the result")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="evaluate on a running Dask scheduler (e.g. tcp://host:8786) instead of a local pool")
    p.add_argument("--dask-local", type=int, default=None, metavar="N", dest="dask_local",
                   help="evaluate on a local Dask cluster of N worker processes")
    p.add_argument("--checkpoint-every", type=int, default=1, metavar="N",
                   help="write a neat-python checkpoint every N generations (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (still prints a summary)")
    p.add_argument("--engine", choices=("batch", "reference"), default="batch",
                   help="batch (default): each worker steps its genomes' episodes together (sim.batch: physics, "
                        "LIDAR, observations in native calls; networks in one call); reference: one env at a time. "
                        "Same bits, same champion (Dask and --no-fast-neat use reference)")
    p.add_argument("--print-spec", action="store_true", help="print the resolved spec (each stage's) as TOML and exit")
    p.add_argument("--spec-doc", action="store_true", help="print the spec reference (docs/spec.md) and exit")
    # kept, hidden: comparison/engineering switches that do not change the result
    p.add_argument("--no-fast-neat", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--lockstep", action="store_true", help=argparse.SUPPRESS)
    for flag in _NEAT_ITEM_FLAGS:
        p.add_argument(flag, action=_NeatItemFlag, nargs=0 if flag == "--recurrent" else None, help=argparse.SUPPRESS)
    # Spec fields with a flag: the visible run-control ones and, hidden, the old research flags. Both
    # come from the field declarations in toolkit/spec.py (type, choices, help), so there is no second list.
    for f in flag_fields():
        kwargs: dict[str, Any] = {"dest": _ALIAS + f.path.replace(".", "__"), "default": None}
        if f.const is not None:
            kwargs.update(action="store_const", const=f.const)
        else:
            kwargs.update(type=str, metavar={int: "N", float: "X", tuple: "NAMES"}.get(f.base, "NAME"))
            if f.choices is not None:
                kwargs.update(choices=f.choices)
            if f.path == "env.scenario":
                kwargs.update(choices=available_scenarios() or ["indoor"])
        kwargs["help"] = f"{f.help} (spec field {f.path})" if f.visible else argparse.SUPPRESS
        p.add_argument(f.flag, **kwargs)
    aliases = ", ".join(f"{f.flag} = {f.path}" for f in flag_fields() if not f.visible)
    p.epilog = ("Every research knob is a spec field (docs/spec.md). The flags of earlier versions still set "
                f"the same fields: {aliases}.")


def cli_assignments(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """(path, typed value) of the flags given, then of --set in order (later wins)."""
    out: list[tuple[str, Any]] = []
    for f in flag_fields():
        value = getattr(args, _ALIAS + f.path.replace(".", "__"))
        if value is None:
            continue
        out.append((f.path, value if f.const is not None else f.parse(value)))
    out += [parse_assignment(a) for a in args.assignments]
    return out


def run(args: argparse.Namespace) -> int:
    from toolkit.spec import expand_stages, load_spec_file, spec_table

    if args.spec_doc:
        print(spec_table(), end="")
        return 0
    cli = cli_assignments(args)
    if args.resume is not None:
        stages = [_resume_stage(args, cli)]
    else:
        if args.spec is not None:
            base, stage_tables = load_spec_file(args.spec)
        else:
            base, stage_tables = RunSpec(), []
        if args.out is None and not args.print_spec:
            raise ToolkitError("--out DIR is required (where the run's files and champion.pkl go)")
        stages = expand_stages(base, stage_tables, args.out or Path("OUT"), cli, source=str(args.spec or "spec"))
    if args.print_spec:
        for stage in stages:
            if stage.name:
                print(f"# ---- stage {stage.name}")
            if stage.screen is not None:
                print(f"# screened: one run per run.seed in {list(stage.screen.seeds)}, the best on "
                      f"{stage.screen.maps} screening maps (block {stage.screen.block}) kept")
            print(stage.spec.resolved().to_toml(), end="")
        return 0
    workers = args.workers
    if workers is None:
        from toolkit.evaluators import default_workers

        workers = default_workers()
    factory = _evaluator_factory(args)
    for n, stage in enumerate(stages):
        out = args.out / stage.name if stage.name else args.out
        if stage.screen is not None:
            print(f"stage {n + 1}/{len(stages)}: {stage.name} -> {out}, screened over seeds "
                  f"{', '.join(map(str, stage.screen.seeds))}")
            _run_screened(stage, out, args, workers, factory)
            continue
        if stage.name:
            if _finished(out, stage.spec):
                print(f"stage {n + 1}/{len(stages)}: {stage.name}: {out} already holds this stage's finished run")
                continue
            print(f"stage {n + 1}/{len(stages)}: {stage.name} -> {out}")
        _run_one(stage.spec, out, args, workers, factory)
    return 0


def _run_screened(stage: Stage, out: Path, args: argparse.Namespace, workers: int, factory: Any) -> None:
    """One run per screening seed (each skipped if already finished), then the screening that keeps one."""
    from toolkit.screening import candidate_dir, format_screen, screen_candidates, screened

    screen = stage.screen
    if screened(out, screen) and all(_finished(candidate_dir(out, s), stage.spec.replace({"run.seed": s}))
                                     for s in screen.seeds):
        print(f"  {out} already holds this stage's screened champion")
        return
    for seed in screen.seeds:
        spec = stage.spec.replace({"run.seed": seed})
        sub = candidate_dir(out, seed)
        if _finished(sub, spec):
            print(f"  seed {seed}: {sub} already holds this run")
            continue
        print(f"  seed {seed} -> {sub}")
        _run_one(spec, sub, args, workers, factory)
    record = screen_candidates(out, screen, workers, progress=not args.no_progress)
    print(format_screen(record))
    print(f"kept seed {record['chosen_seed']}: wrote {out / 'champion.pkl'}, {out / 'screen.json'}")


def _finished(out: Path, spec: RunSpec) -> bool:
    """True when `out` holds a complete run of exactly `spec` (its record, every generation, a champion).

    Why: a recipe runs for hours; after an interruption the same command (with the unfinished stage
    continued by --resume first, or started afresh) goes on from the first stage not yet done.
    """
    import json

    try:
        recorded = RunSpec.from_dict(json.loads((out / "run.json").read_text())["spec"])
        with (out / "stats.csv").open() as f:
            rows = sum(1 for _ in f) - 1
    except (OSError, KeyError, ValueError, ToolkitError):
        return False
    done = spec.resolved()
    return recorded == done and rows >= done.run.generations and (out / "champion.pkl").is_file()


def _resume_stage(args: argparse.Namespace, cli: list[tuple[str, Any]]) -> Stage:
    """The spec to continue: the checkpoint's, with the command line's changes refused if they differ."""
    from toolkit.checkpoints import restore_checkpoint
    from toolkit.evolve import checkpoint_spec
    from toolkit.spec import apply, load_spec_file

    args.resume = Path(args.resume)
    if not args.resume.is_file():
        raise ToolkitError(f"--resume {args.resume}: no such checkpoint file")
    if args.out is None:
        parent = args.resume.resolve().parent
        args.out = parent.parent if parent.name == "checkpoints" else parent
    _, meta = restore_checkpoint(args.resume)
    saved = checkpoint_spec(meta)
    given = saved
    if args.spec is not None:
        base, stage_tables = load_spec_file(args.spec)
        if stage_tables:
            raise ToolkitError(f"--resume continues one run; {args.spec} has stages: resume a stage with its own "
                               "DIR/<stage>/spec.toml")
        given = base
    given = apply(given, cli)
    clashes = [f"{path}={mine!r} (checkpoint: {was!r})" for path, mine, was in given.experiment_diff(saved)]
    if clashes:
        raise ToolkitError("--resume continues the checkpointed experiment; these fields differ: " + ", ".join(clashes))
    generations = given.run.generations if any(p == "run.generations" for p, _ in cli) or args.spec else None
    spec = saved if generations is None else saved.replace({"run.generations": generations})
    return Stage("", spec)


def _evaluator_factory(args: argparse.Namespace) -> Any:
    """The evaluator: Dask, or a local pool stepping episodes in lockstep on the batch engine (the
    default), or one env at a time (`--engine reference`). All give the same bits."""
    if args.dask is not None or args.dask_local is not None:
        if args.lockstep:
            raise ToolkitError("--lockstep does not combine with --dask/--dask-local (Dask workers take one genome each)")
        from toolkit.dask_evaluator import make_evaluator  # only imported (and needs dask) when asked for

        return functools.partial(make_evaluator, dask_address=args.dask, dask_local=args.dask_local)
    if args.lockstep or (args.engine == "batch" and not args.no_fast_neat):
        from toolkit.evaluators import GenomeEvaluator

        return functools.partial(GenomeEvaluator, lockstep=True)
    return None


def _run_one(spec: RunSpec, out: Path, args: argparse.Namespace, workers: int, factory: Any) -> None:
    from toolkit.evolve import EvolveOptions, run_evolution

    opts = EvolveOptions(out, spec, workers=workers, checkpoint_every=args.checkpoint_every, resume=args.resume,
                         progress=not args.no_progress, fast_neat=not args.no_fast_neat)
    result = run_evolution(opts, make_evaluator=factory)
    c, r = result.champion, opts.spec.run
    scored = (f"mean of {r.validation_episodes} fixed validation maps" if r.validation_episodes
              else f"mean of {r.episodes} training episodes")
    print(f"champion: fitness {c.fitness:.2f} ({scored}), "
          f"{len(c.genome.nodes)} nodes, {sum(1 for g in c.genome.connections.values() if g.enabled)} enabled "
          f"connections, {c.layout.get('name', '?')} layout ({len(c.layout.get('inputs', []))} inputs)")
    print(f"generations: {result.generations} ({result.new_generations} this run), "
          f"{result.seconds_per_generation:.2f} s/generation, {result.env_steps} env steps, "
          f"{result.env_steps_per_s:.0f} env steps/s with {opts.workers} worker(s)")
    print(f"wrote {result.champion_path}, {result.out / 'stats.csv'}, {result.out / 'fitness.png'}")


