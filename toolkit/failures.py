"""Why episodes fail: a failure taxonomy over an eval's episode records.

A success rate says how often a controller fails, not why, and the remedies differ: a rover that
ends stuck against a wall needs other reflexes, one that finds every target but not the way home
needs memory (a home vector), one that finds nothing in time needs search. Each failed episode
falls in exactly one class, read from what every eval record already holds (no re-run needed, so
the shipped `champions/*-eval.json` can be classified as they are):

* ``stuck``: ended early by the stagnation monitor (its -100 term is in the record);
* ``crashed``: ended early otherwise, i.e. by a severe collision;
* ``no_return``: ran to the time limit with every target a success needs, but not back home;
* ``partial``: ran to the limit with some targets, fewer than a success needs;
* ``nothing``: ran to the limit without reaching any target.

`python -m toolkit.failures champions/indoor-eval.json ...` prints the table of each file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

CLASSES = ("stuck", "crashed", "no_return", "partial", "nothing")
TITLES = {"stuck": "stuck (stagnation end)", "crashed": "crashed (severe collision end)",
          "no_return": "all targets, not back", "partial": "some targets, time out",
          "nothing": "no target, time out"}


def classify(episode: dict[str, Any], targets_needed: int, max_time_s: float, control_dt: float) -> str | None:
    """The failure class of one episode record (None for a success)."""
    if episode["success"]:
        return None
    ended_early = float(episode["time_s"]) < float(max_time_s) - 0.5 * float(control_dt)
    if ended_early:
        return "stuck" if float(episode.get("terms", {}).get("stagnation", 0.0)) < 0.0 else "crashed"
    reached = int(episode["targets_visited"])
    if reached >= targets_needed:
        return "no_return"
    return "partial" if reached > 0 else "nothing"


def taxonomy(episodes: list[dict[str, Any]], scenario: str, max_time_s: float,
             control_dt: float) -> dict[str, int]:
    """{class: failed episodes} over `episodes` (every class present, zeros included)."""
    from sim.scenarios import get_scenario

    entry = get_scenario(scenario)
    counts = dict.fromkeys(CLASSES, 0)
    for e in episodes:
        needed = entry.targets_needed(int(e.get("num_targets") or entry.targets))
        c = classify(e, needed, max_time_s, control_dt)
        if c is not None:
            counts[c] += 1
    return counts


def report_taxonomy(report: dict[str, Any]) -> dict[str, dict[str, int]]:
    """{row: {class: count}} of an eval JSON (`toolkit eval --json`)."""
    rows = report["controllers"]
    return {row: taxonomy([t[row] for t in report["episodes"]], report["scenario"], report["max_time_s"],
                          report.get("control_dt", 0.1)) for row in rows}


def format_taxonomy(per_row: dict[str, dict[str, int]], titles: dict[str, str] | None = None,
                    episodes: int | None = None) -> str:
    """The failures as a table: a row per controller, a column per class."""
    titles = titles or {}
    head = ["failures" + (f" (of {episodes} maps)" if episodes else "")] + [TITLES[c] for c in CLASSES]
    body = [[titles.get(r, r)] + [str(per_row[r][c]) for c in CLASSES] for r in per_row]
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]

    def fmt(row: list[str]) -> str:
        return "  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths,
                                                                                                      strict=True)))

    return "\n".join([fmt(head), "  ".join("-" * w for w in widths), *map(fmt, body)])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m toolkit.failures",
                                description="Failure taxonomy of `toolkit eval --json` files (no re-run).")
    p.add_argument("reports", nargs="+", type=Path, metavar="EVAL.json")
    args = p.parse_args(argv)
    for path in args.reports:
        try:
            report = json.loads(path.read_text())
            per_row = report_taxonomy(report)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"{path}: not a readable toolkit eval JSON ({type(exc).__name__}: {exc})", file=sys.stderr)
            return 2
        print(f"{path}: {report['scenario']}, {report['trials']} maps, {report['max_time_s']:g} s")
        print(format_taxonomy(per_row, report.get("row_titles"), report.get("trials")))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
