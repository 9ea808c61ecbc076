"""`toolkit eval --engine batch` against `--engine reference`: wall time, ratio, and the same JSON.

    python bench/bench_eval.py [CHAMPION] [--trials N] [--workers W] [--max-time S] [--seed B] [--maps M]

Runs `toolkit eval CHAMPION --trials N --baselines none` once per engine in this process (the
reference first, then the batch engine, each with a cold start of its own envs), prints each wall
time and their ratio, and checks that the two JSON files are identical apart from the `engine` /
`row_engines` fields (issue 22: >= 5x at 50 trials, identical JSON). Defaults: the shipped indoor
champion, 50 trials, 1 worker, each task's time limit, screening block 0 (a bench must not look
at report maps).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

from toolkit.cli import main as toolkit

ROOT = Path(__file__).resolve().parents[1]


def run(champion: str, engine: str, out: Path, a: argparse.Namespace) -> float:
    """Wall seconds of one `toolkit eval` on `engine` (its JSON written to `out`)."""
    argv = ["eval", champion, "--trials", str(a.trials), "--workers", str(a.workers), "--baselines", "none",
            "--maps", a.maps, "--seed", str(a.seed), "--engine", engine, "--no-progress", "--json", str(out)]
    if a.max_time is not None:
        argv += ["--max-time", str(a.max_time)]
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # the eval's own table: the bench prints its figures
        code = toolkit(argv)
    wall = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(code)
    return wall


def strip_engine(data: dict) -> dict:
    """The JSON without the fields that name the engine (everything else must be equal)."""
    return {k: v for k, v in data.items() if k not in ("engine", "row_engines")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("champion", nargs="?", default=str(ROOT / "champions" / "indoor.pkl"))
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--max-time", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--maps", default="screening", choices=("report", "screening"))
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ref_json, batch_json = Path(tmp) / "reference.json", Path(tmp) / "batch.json"
        t_ref = run(a.champion, "reference", ref_json, a)
        t_batch = run(a.champion, "batch", batch_json, a)
        ref, batch = json.loads(ref_json.read_text()), json.loads(batch_json.read_text())
    same = strip_engine(ref) == strip_engine(batch)
    steps = sum(e["champion"]["steps"] for e in ref["episodes"])
    print(f"toolkit eval {Path(a.champion).name} --trials {a.trials} --baselines none --workers {a.workers} "
          f"({ref['scenario']}, {ref['max_time_s']:g} s episodes, {steps} champion steps)")
    print(f"  --engine reference  {t_ref:8.2f} s  ({steps / t_ref:,.0f} steps/s)")
    print(f"  --engine batch      {t_batch:8.2f} s  ({steps / t_batch:,.0f} steps/s)")
    print(f"  ratio reference/batch {t_ref / t_batch:.2f}x; JSON identical apart from the engine: {same}")
    if not same:
        raise SystemExit("the two engines' JSON differ")


if __name__ == "__main__":
    main()
