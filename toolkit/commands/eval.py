"""Evaluate a champion against the baselines on held-out layouts never used in training.

`--maps report` (default) reports on report maps; `--maps screening` is for choosing between
candidates, so the report maps stay unseen by every choice (toolkit.seeds declares the spaces).
A report block already spent for choosing (toolkit.seeds.SPENT_REPORT_BLOCKS) gets a warning.

Prints the research's Table 1 columns (success rate, average collisions, average time to complete,
% area explored, average reward; rescue also survivors found, inspection checkpoints mean +- sd)
for the champion, the sensor-only heuristic (the research's comparison row) and the privileged
planner (an upper bound), all on the same seeds.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("champion", type=Path, metavar="CHAMPION", help="champion bundle (DIR/champion.pkl from evolve)")
    p.add_argument("--scenario", default=None,
                   help="scenario to evaluate in (default: the champion's; must match it)")
    p.add_argument("--trials", type=int, default=100, metavar="N",
                   help="held-out maps per controller (default 100)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="the block of maps in the --maps space (default 0); training and validation never "
                        "draw from either space")
    p.add_argument("--maps", choices=("report", "screening"), default="report",
                   help="seed space of the maps: report (what results are reported on) or screening (what "
                        "candidates are chosen on, so report maps stay unseen by every choice; default report)")
    p.add_argument("--engine", choices=("batch", "reference"), default="batch",
                   help="batch: the champion's episodes on all maps at once on the batched engine (sim.batch); "
                        "reference: one by one; the same JSON either way (default batch). The baselines always "
                        "run on the reference path")
    p.add_argument("--workers", type=int, default=None, metavar="W", help="processes (default: all cores)")
    p.add_argument("--max-time", type=float, default=None, metavar="SECONDS", dest="max_time_s",
                   help="simulated seconds per episode (default: the task's limit, 300 s indoor, 1200 s rescue, "
                        "1500 s inspection, whatever the champion trained with)")
    p.add_argument("--baselines", default="heuristic,planner", metavar="LIST",
                   help="baseline rows beside the champion, comma-separated: heuristic (rule-based, the rover's "
                        "own sensors only: the research's comparison), planner (privileged map knowledge: an "
                        "upper bound), or none (default: heuristic,planner)")
    p.add_argument("--finetuned", type=Path, default=None, metavar="CHAMPION",
                   help="also evaluate this bundle (e.g. toolkit finetune's DIR/champion.pkl) on the same "
                        "layouts, as the row 'NEAT + PPO (fine-tuned)'; same scenario and sensor layout required")
    p.add_argument("--sac", type=Path, default=None, metavar="POLICY",
                   help="also evaluate an RL policy (toolkit baseline sac's DIR or DIR/sac_policy.pt) on the same "
                        "layouts, as its own row; needs the [rl] extra")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the table and every episode as JSON")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE",
                   help="draw every controller's trajectory on the map of the first held-out layout (PNG)")
    p.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="show a progress bar of finished maps on stderr (default: only when stderr is a terminal)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="never show the progress bar")


def run(args: argparse.Namespace) -> int:
    import sys

    from toolkit.evaluate import (
        add_champion_row,
        check_eval_request,
        check_same_observations,
        evaluate_champion,
        parse_baselines,
        plot_trajectories,
        progress_default,
        write_json,
    )
    from toolkit.evaluators import default_workers
    from toolkit.paths import writable_file
    from toolkit.seeds import spent_warning

    writable_file(args.json, "--json")
    writable_file(args.plot, "--plot")
    workers = args.workers if args.workers is not None else default_workers()
    progress = progress_default() if args.progress is None else bool(args.progress)
    # extra rows are checked before the long evaluation starts: a wrong file fails in a second
    if args.finetuned is not None or args.sac is not None:
        from toolkit.bundle import ChampionBundle

        champion = check_eval_request(args.champion, args.scenario, args.trials, workers, args.seed,
                                      maps=args.maps, engine=args.engine)
        scenario = champion.scenario
        if args.finetuned is not None:
            check_same_observations(ChampionBundle.load(args.finetuned), args.finetuned, scenario, champion.layout)
        if args.sac is not None:
            from toolkit.rl.policies import cached_policy, check_compatible

            check_compatible(cached_policy(args.sac), scenario, champion.layout)
    spent = spent_warning(args.maps, args.seed)
    if spent:
        print(spent, file=sys.stderr)
    report = evaluate_champion(
        args.champion,
        scenario=args.scenario,
        trials=args.trials,
        seed=args.seed,
        workers=workers,
        max_time_s=args.max_time_s,
        keep_trajectories=1 if args.plot else 0,
        baselines=parse_baselines(args.baselines),
        progress=progress,
        maps=args.maps,
        engine=args.engine,
    )
    if args.finetuned is not None:
        add_champion_row(report, args.finetuned, workers=workers, progress=progress)
    if args.sac is not None:
        from toolkit.rl.policies import add_rl_row

        add_rl_row(report, "sac", args.sac, workers=workers)
    limit = "--max-time" if args.max_time_s is not None else "the task's limit"
    print(report.heading(limit))
    if report.baseline_layout_name:
        print(f"  baselines read {report.baseline_layout_name}: a beacon pair per target, which the pooled champion "
              "does not get")
    print(report.table())
    notes = {"heuristic": "heuristic: rule-based, from the rover's own sensors and odometry only "
                          "(the research's comparison row)",
             "planner": "planner: privileged map knowledge, grid path planning (an upper bound, not a fair opponent)"}
    for name in report.controllers:
        if name in notes:
            print(f"  {notes[name]}")
    if args.json:
        print(f"wrote {write_json(report, args.json)}")
    if args.plot:
        print(f"wrote {plot_trajectories(report, args.plot)}")
    return 0
