"""`toolkit compare RUN... --out report.md`: tables, curves, trajectories, heatmaps, networks; PNGs beside it."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np

from toolkit.cli import main
from toolkit.compare import exploration_heat, load_run
from toolkit.evaluators import heldout_seeds
from toolkit.evolve import EvolveOptions, run_evolution


def test_compare_writes_a_report_with_every_figure(serial_run: Path, tmp_path: Path, tiny: dict, capsys) -> None:
    plain = tmp_path / "plain"
    shutil.copytree(serial_run, plain)
    assert main(["eval", str(plain / "champion.pkl"), "--trials", "2", "--workers", "1", "--max-time", "10",
                 "--json", str(plain / "eval.json")]) == 0
    novelty = tmp_path / "novelty"
    run_evolution(EvolveOptions(out=novelty, generations=2, workers=1, novelty=True, **tiny))
    report = tmp_path / "out" / "report.md"
    assert main(["compare", str(plain), str(novelty), "--out", str(report), "--heatmap-trials", "2",
                 "--workers", "1", "--labels", "plain,novelty"]) == 0
    assert "wrote" in capsys.readouterr().out
    md = report.read_text()
    for heading in ("## Runs", "## Held-out evaluation", "## Fitness per generation", "## Trajectories",
                    "## Exploration heatmaps", "## Champion networks"):
        assert heading in md
    # the eval table comes from plain/eval.json: every row, under the titles toolkit eval prints
    assert re.search(r"\| plain \| NEAT champion \| \d+% \|", md)
    assert re.search(r"\| plain \| heuristic \(sensors only\) \| \d+% \|", md)
    assert "| novelty | indoor | novelty |" in md
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {"report-fitness.png", "report-heatmaps.png", "report-trajectory-plain.png",
            "report-trajectory-novelty.png", "report-network-plain.png", "report-network-novelty.png"} <= set(images)
    for name in images:
        data = (report.parent / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5_000, name


def test_heatmap_counts_visited_cells_over_heldout_episodes(serial_run: Path) -> None:
    run = load_run(serial_run)
    heat = exploration_heat(run, heldout_seeds(0, 3), max_time_s=10.0, workers=1)
    freq = heat["freq"]
    assert freq.shape == (6, 8)  # 30 m x 40 m indoor floor in 5 m cells
    assert np.all((freq >= 0) & (freq <= 1))
    assert (freq * 3).sum() >= 3  # every episode visits at least its start cell
    assert set(np.unique(freq * 3).round(9)) <= {0.0, 1.0, 2.0, 3.0}
    assert 0.0 < heat["area"] <= 1.0
