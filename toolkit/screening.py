"""Screened stages: run one stage under several seeds and keep the champion that does best on screening maps.

Why: one NEAT run is a draw. Whether a run finds the reflex that matters (turn away from the front
sector, head home once the targets are done) depends on its seed, and a run's own validation
score is measured on its shaped training objective, not on the mission. A recipe that wants a
champion for the task therefore runs a stage under a few seeds and judges their champions by the
mission itself: success (then mean reward) on *screening* maps (`toolkit.seeds`: a seed space of
its own, disjoint from training, validation and report maps, so choosing never looks at the maps
results are reported on). The chosen champion is the stage's `champion.pkl`, so the next stage
is seeded from it as from any other stage.

In a spec file::

    [[stage]]
    name = "explore"
    screen = {seeds = [1, 2, 3, 4], maps = 20, block = 1}

Each seed runs in `DIR/explore/seed-<s>` (a complete run: its own spec, stats and checkpoints),
one after another with all `--workers` (on a fixed number of cores that takes the time running
them side by side would). `DIR/explore/screen.json` records every candidate's screening row and
which one was kept; the table is printed too.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError

MAX_SEEDS = 32
MAX_MAPS = 500


@dataclass(frozen=True)
class Screen:
    """How a stage is screened: the run seeds tried, and the screening maps that judge them."""

    seeds: tuple[int, ...]
    maps: int = 20  # screening maps per candidate
    block: int = 1  # `toolkit eval --maps screening --seed BLOCK`
    max_time: float | None = None  # episode length on those maps (None: the task's limit)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["seeds"] = list(self.seeds)
        return d


def parse_screen(value: Any, where: str) -> Screen:
    """A stage's `screen` table, checked (one clear error per wrong entry)."""
    if not isinstance(value, Mapping):
        raise ToolkitError(f"{where}: screen must be a table, e.g. screen = {{seeds = [1, 2, 3], maps = 20}}")
    unknown = sorted(set(value) - {"seeds", "maps", "block", "max_time"})
    if unknown:
        raise ToolkitError(f"{where}: screen has no entry {', '.join(unknown)} (entries: seeds, maps, block, max_time)")
    seeds = value.get("seeds")
    if (not isinstance(seeds, list) or not seeds or len(seeds) > MAX_SEEDS
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**31 for s in seeds)):
        raise ToolkitError(f"{where}: screen.seeds must be a list of 1 to {MAX_SEEDS} run seeds (integers >= 0)")
    if len(set(seeds)) != len(seeds):
        raise ToolkitError(f"{where}: screen.seeds lists a seed twice")
    maps = value.get("maps", 20)
    if not isinstance(maps, int) or isinstance(maps, bool) or not 1 <= maps <= MAX_MAPS:
        raise ToolkitError(f"{where}: screen.maps must be an integer from 1 to {MAX_MAPS}")
    block = value.get("block", 1)
    if not isinstance(block, int) or isinstance(block, bool) or block < 0:
        raise ToolkitError(f"{where}: screen.block must be a non-negative integer (a screening block)")
    max_time = value.get("max_time")
    if max_time is not None and (isinstance(max_time, bool) or not isinstance(max_time, int | float)
                                 or not 0 < float(max_time) <= 1e6):
        raise ToolkitError(f"{where}: screen.max_time must be a positive number of seconds")
    return Screen(tuple(seeds), maps, block, None if max_time is None else float(max_time))


def candidate_dir(out: Path, seed: int) -> Path:
    return out / f"seed-{seed}"


def score(row: Mapping[str, Any]) -> tuple[int, float]:
    """What a candidate is judged by: successes on the screening maps, then mean reward."""
    return int(row["successes"]), float(row["avg_reward"])


def screen_candidates(out: Path, screen: Screen, workers: int, progress: bool = False) -> dict[str, Any]:
    """Evaluate every seed's champion on the screening maps, keep the best as `out/champion.pkl`.

    Ties go to the seed listed first. Writes `out/screen.json` (and the champion) atomically, so
    an interrupted screening leaves no chosen champion that was not chosen.
    """
    from toolkit.evaluate import evaluate_champion

    rows: list[dict[str, Any]] = []
    for seed in screen.seeds:
        path = candidate_dir(out, seed) / "champion.pkl"
        report = evaluate_champion(path, trials=screen.maps, seed=screen.block, workers=workers,
                                   max_time_s=screen.max_time, keep_trajectories=0, baselines=(),
                                   progress=progress, maps="screening")
        row = report.rows["champion"]
        rows.append({"seed": seed, "champion": str(path), "validation_fitness": report.champion_meta.get("fitness"),
                     "successes": row["successes"], "maps": row["episodes"], "success_rate": row["success_rate"],
                     "success_ci95": row["success_ci95"], "avg_reward": row["avg_reward"],
                     "avg_collisions": row["avg_collisions"], "failures": report.failures()["champion"],
                     "max_time_s": report.max_time_s})
    best = max(range(len(rows)), key=lambda i: (score(rows[i]), -i))
    chosen = rows[best]
    tmp = out / ".champion.pkl.tmp"
    shutil.copyfile(chosen["champion"], tmp)
    os.replace(tmp, out / "champion.pkl")
    record = {"screen": screen.to_dict(), "maps": "screening", "candidates": rows, "chosen_seed": chosen["seed"]}
    tmp = out / ".screen.json.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, out / "screen.json")
    return record


def format_screen(record: Mapping[str, Any]) -> str:
    """The screening table as printed: one line per seed, the kept one marked."""
    s = record["screen"]
    lines = [f"screening: {s['maps']} screening maps (block {s['block']}) per candidate, judged by successes "
             "then mean reward"]
    for r in record["candidates"]:
        lo, hi = r["success_ci95"]
        mark = "  <- kept" if r["seed"] == record["chosen_seed"] else ""
        lines.append(f"  seed {r['seed']:>6}: {r['successes']}/{r['maps']} [{100 * lo:.0f}-{100 * hi:.0f}%], "
                     f"reward {r['avg_reward']:.1f}, collisions {r['avg_collisions']:.2f}{mark}")
    return "\n".join(lines)


def screened(out: Path, screen: Screen) -> bool:
    """True when `out` holds this screening's record and its chosen champion (a rerun skips the stage)."""
    try:
        record = json.loads((out / "screen.json").read_text())
    except (OSError, ValueError):
        return False
    return record.get("screen") == screen.to_dict() and (out / "champion.pkl").is_file()
