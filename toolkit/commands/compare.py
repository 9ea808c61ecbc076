"""Compare evolution runs in one markdown report: tables, fitness curves, trajectories, heatmaps, networks.

Writes OUT (markdown) and its PNGs beside it: OUT-stem-fitness.png (best and mean per generation,
every run on one plot), OUT-stem-trajectory-RUN.png (champion and heuristic on a held-out map),
OUT-stem-heatmaps.png (cells visited over held-out episodes) and OUT-stem-network-RUN.png
(the champion's network, Graphviz). The eval table comes from an eval JSON in each run directory
(`toolkit eval RUN/champion.pkl --json RUN/eval.json`) where there is one.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="run directories written by `toolkit evolve`")
    p.add_argument("--out", type=Path, required=True, metavar="REPORT.md", help="markdown report (PNGs beside it)")
    p.add_argument("--labels", default=None, metavar="A,B,...", help="names for the runs (default: directory names)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="picks the held-out maps (default 0)")
    p.add_argument("--heatmap-trials", type=int, default=5, metavar="N", dest="heatmap_trials",
                   help="held-out episodes per run for the exploration heatmaps (default 5; 0 = none)")
    p.add_argument("--max-time", type=float, default=None, metavar="SECONDS", dest="max_time_s",
                   help="simulated seconds per episode (default: what each champion trained with)")
    p.add_argument("--workers", type=int, default=None, metavar="W", help="processes (default: all cores)")
    p.add_argument("--no-trajectories", action="store_true", help="skip the trajectory figures")
    p.add_argument("--no-network", action="store_true", help="skip the Graphviz network pictures")


def run(args: argparse.Namespace) -> int:
    from toolkit.compare import write_report
    from toolkit.evaluators import default_workers
    from toolkit.paths import writable_file

    writable_file(args.out, "--out")
    labels = [s.strip() for s in args.labels.split(",")] if args.labels else None
    out = write_report(args.runs, args.out, labels=labels, seed=args.seed, heatmap_trials=args.heatmap_trials,
                       max_time_s=args.max_time_s,
                       workers=args.workers if args.workers is not None else default_workers(),
                       trajectories=not args.no_trajectories, network=not args.no_network)
    pngs = sorted(p.name for p in out.parent.glob(f"{out.stem}-*.png"))
    print(f"wrote {out} ({len(pngs)} figures beside it: {', '.join(pngs)})")
    return 0
