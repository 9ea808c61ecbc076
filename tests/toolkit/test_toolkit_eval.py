"""`toolkit eval`: the research's Table 1 columns for champion and heuristic on held-out layouts."""

from __future__ import annotations

import json
from pathlib import Path

from toolkit.cli import main
from toolkit.evaluate import COLUMNS, evaluate_champion
from toolkit.evaluators import HELDOUT_SEED_BASE, heldout_seeds

TABLE_COLUMNS = ["success_rate", "avg_collisions", "avg_time_to_complete_s", "area_explored_pct", "avg_reward"]


def test_eval_cli_json_table_and_plot(serial_run: Path, tmp_path: Path, capsys) -> None:
    js, png = tmp_path / "eval.json", tmp_path / "traj.png"
    code = main(["eval", str(serial_run / "champion.pkl"), "--scenario", "indoor", "--trials", "3", "--seed", "5",
                 "--workers", "2", "--max-time", "10", "--json", str(js), "--plot", str(png)])
    assert code == 0
    out = capsys.readouterr().out
    for _, title in COLUMNS:
        assert title in out
    assert "champion" in out and "heuristic" in out

    data = json.loads(js.read_text())
    assert data["columns"] == TABLE_COLUMNS
    assert data["heldout_seeds"] == heldout_seeds(5, 3)
    assert all(s >= HELDOUT_SEED_BASE for s in data["heldout_seeds"])  # never a training layout
    for name in ("champion", "heuristic"):
        row = data["rows"][name]
        assert set(TABLE_COLUMNS) <= set(row)
        eps = [e[name] for e in data["episodes"]]
        assert len(eps) == 3
        assert row["success_rate"] == sum(e["success"] for e in eps) / 3
        assert row["avg_collisions"] == sum(e["collisions"] for e in eps) / 3
        assert row["avg_reward"] == sum(e["fitness"] for e in eps) / 3
        assert abs(row["area_explored_pct"] - 100 * sum(e["area_explored"] for e in eps) / 3) < 1e-9
        wins = [e["time_s"] for e in eps if e["success"]]
        assert row["avg_time_to_complete_s"] == (sum(wins) / len(wins) if wins else None)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_eval_is_deterministic_and_worker_independent(serial_run: Path) -> None:
    a = evaluate_champion(serial_run / "champion.pkl", trials=2, seed=9, workers=1, max_time_s=10.0,
                          keep_trajectories=0)
    b = evaluate_champion(serial_run / "champion.pkl", trials=2, seed=9, workers=2, max_time_s=10.0,
                          keep_trajectories=0)
    assert a.to_json()["rows"] == b.to_json()["rows"]
    assert a.to_json()["episodes"] == b.to_json()["episodes"]


def test_eval_defaults_to_the_training_episode_length(serial_run: Path) -> None:
    report = evaluate_champion(serial_run / "champion.pkl", trials=1, seed=0, workers=1, keep_trajectories=0)
    assert report.max_time_s == 10.0
    assert report.rows["champion"]["episodes"] == 1
