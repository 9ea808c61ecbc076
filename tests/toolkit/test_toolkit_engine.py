"""`toolkit evolve --engine batch` (the default) and `--engine reference` evolve the same champion.

The batch engine (sim/batch.py) steps a worker's genomes' episodes together; it is bit-identical
to stepping each env (tests/sim/test_sim_batch.py), so a seeded run must give the same
population, statistics and champion on either engine.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from toolkit.bundle import ChampionBundle
from toolkit.cli import main

TIMING = {"eval_seconds", "generation_seconds", "env_steps_per_s"}  # wall-clock columns


def _run(tmp: Path, engine: str, workers: int) -> tuple[list[dict], ChampionBundle]:
    out = tmp / f"{engine}-{workers}"
    assert main(["evolve", "--scenario", "indoor", "--generations", "2", "--pop", "12", "--seed", "7",
                 "--workers", str(workers), "--set", "env.max_time=12", "--set", "run.episodes=2",
                 "--out", str(out), "--no-progress", "--engine", engine]) == 0
    with (out / "stats.csv").open() as f:
        rows = list(csv.DictReader(f))
    return rows, ChampionBundle.load(out / "champion.pkl")


def _genome(b: ChampionBundle) -> tuple:
    g = b.genome
    return (b.fitness, g.key, sorted((k, n.bias, n.response, n.activation, n.aggregation) for k, n in g.nodes.items()),
            sorted((k, c.weight, c.enabled) for k, c in g.connections.items()))


@pytest.mark.parametrize("workers", [1, 2])
def test_batch_and_reference_engines_evolve_the_same_champion(workers: int, tmp_path: Path) -> None:
    ref_rows, ref = _run(tmp_path, "reference", workers)
    bat_rows, bat = _run(tmp_path, "batch", workers)
    assert _genome(ref) == _genome(bat)
    timing = TIMING & set(ref_rows[0])
    assert timing == TIMING  # the columns exist: the comparison below covers everything else
    strip = [{k: v for k, v in r.items() if k not in timing} for r in ref_rows]
    assert strip == [{k: v for k, v in r.items() if k not in timing} for r in bat_rows]
