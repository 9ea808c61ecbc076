"""`toolkit eval`: the research's Table 1 columns for the champion, the sensor-only heuristic and the
privileged planner on held-out layouts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from toolkit.cli import main
from toolkit.errors import ToolkitError
from toolkit.evaluate import COLUMNS, EvalReport, evaluate_champion, parse_baselines, summarise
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
    # one row each: the champion, the rule-based heuristic on sensors only, the privileged planner
    for title in ("NEAT champion", "heuristic (sensors only)", "planner (privileged map)"):
        assert title in out

    data = json.loads(js.read_text())
    assert data["columns"] == TABLE_COLUMNS
    assert data["heldout_seeds"] == heldout_seeds(5, 3)
    assert all(s >= HELDOUT_SEED_BASE for s in data["heldout_seeds"])  # never a training layout
    assert data["controllers"] == ["champion", "heuristic", "planner"] == list(data["rows"])
    for name in ("champion", "heuristic", "planner"):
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
        assert abs(row["targets_mean"] - sum(e["targets_visited"] for e in eps) / 3) < 1e-12
        # why the others failed: every failed episode in one class (toolkit.failures), in JSON and table
        assert sum(data["failures"][name].values()) == 3 - row["successes"]
    assert "all targets, not back" in out and "failures (of 3 maps)" in out
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_eval_is_deterministic_and_worker_independent(serial_run: Path) -> None:
    a = evaluate_champion(serial_run / "champion.pkl", trials=2, seed=9, workers=1, max_time_s=10.0,
                          keep_trajectories=0)
    b = evaluate_champion(serial_run / "champion.pkl", trials=2, seed=9, workers=2, max_time_s=10.0,
                          keep_trajectories=0)
    assert a.to_json()["rows"] == b.to_json()["rows"]
    assert a.to_json()["episodes"] == b.to_json()["episodes"]


def test_eval_defaults_to_the_tasks_time_limit(serial_run: Path, capsys) -> None:
    """The run trained on 10 s episodes; the mission is the task's 300 s, and that is what eval judges."""
    report = evaluate_champion(serial_run / "champion.pkl", trials=1, seed=0, workers=1, keep_trajectories=0,
                               baselines=())
    assert report.max_time_s == 300.0
    assert report.rows["champion"]["episodes"] == 1
    assert main(["eval", str(serial_run / "champion.pkl"), "--trials", "1", "--workers", "1", "--max-time", "5",
                 "--baselines", "none"]) == 0
    assert "5 s episodes (--max-time)" in capsys.readouterr().out


def test_eval_baselines_option_chooses_the_rows(serial_run: Path, tmp_path: Path, capsys) -> None:
    js = tmp_path / "eval.json"
    assert main(["eval", str(serial_run / "champion.pkl"), "--trials", "1", "--workers", "1", "--max-time", "5",
                 "--baselines", "heuristic", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "heuristic (sensors only)" in out and "planner" not in out
    data = json.loads(js.read_text())
    assert list(data["rows"]) == ["champion", "heuristic"] and set(data["episodes"][0]) == {"seed", "champion",
                                                                                           "heuristic"}
    assert main(["eval", str(serial_run / "champion.pkl"), "--trials", "1", "--workers", "1", "--max-time", "5",
                 "--baselines", "none"]) == 0
    assert "heuristic" not in capsys.readouterr().out
    assert main(["eval", str(serial_run / "champion.pkl"), "--trials", "1", "--baselines", "oracle"]) == 2
    assert "oracle" in capsys.readouterr().err
    assert parse_baselines("planner, heuristic,planner") == ("planner", "heuristic")
    with pytest.raises(ToolkitError):
        evaluate_champion(serial_run / "champion.pkl", trials=1, baselines=["greedy"])


def test_eval_finetuned_row_runs_a_second_bundle_on_the_same_layouts(serial_run: Path, tmp_path: Path,
                                                                      capsys) -> None:
    """The same bundle as its own 'fine-tuned' row must reproduce the champion's episodes exactly."""
    champ = str(serial_run / "champion.pkl")
    js, png = tmp_path / "eval.json", tmp_path / "traj.png"
    assert main(["eval", champ, "--trials", "2", "--workers", "2", "--max-time", "5", "--baselines", "none",
                 "--finetuned", champ, "--json", str(js), "--plot", str(png)]) == 0
    assert "NEAT + PPO (fine-tuned)" in capsys.readouterr().out
    data = json.loads(js.read_text())
    assert data["controllers"] == ["champion", "finetuned"]
    assert data["rows"]["finetuned"] == data["rows"]["champion"]
    assert [e["finetuned"] for e in data["episodes"]] == [e["champion"] for e in data["episodes"]]
    assert png.stat().st_size > 10_000
    # another scenario's champion cannot share the table; refused before anything runs
    rescue = Path(__file__).resolve().parents[2] / "champions" / "rescue.pkl"
    assert main(["eval", champ, "--trials", "50", "--finetuned", str(rescue)]) == 2
    assert "scenario" in capsys.readouterr().err


def test_report_add_row_refuses_mismatched_episodes(serial_run: Path) -> None:
    report = evaluate_champion(serial_run / "champion.pkl", trials=2, seed=0, workers=1, max_time_s=3.0,
                               keep_trajectories=0, baselines=())
    eps = [t["champion"] for t in report.trials]
    with pytest.raises(ToolkitError, match="2 held-out layouts"):
        report.add_row("other", "other", eps[:1])
    with pytest.raises(ToolkitError, match="seed"):
        report.add_row("other", "other", [{**e, "seed": -1} for e in eps])
    with pytest.raises(ToolkitError, match="already has a row"):
        report.add_row("champion", "again", eps)
    report.add_row("copy", "a copy", eps)
    assert report.controllers == ["champion", "copy"] and report.title("copy") == "a copy"
    lines = report.table().splitlines()
    legend = next(i for i, line in enumerate(lines) if line.startswith("success: rate (successes/maps) [95% Wilson"))
    assert lines[legend - 1].startswith("a copy") and "p=1 (+0/-0)" in lines[legend - 1]  # agrees on every map
    assert lines[legend + 2].startswith("failures (of 2 maps)") and lines[-1].startswith("a copy")


def test_eval_table_has_the_scenario_target_column() -> None:
    episodes = [{"success": s, "collisions": 0, "time_s": 100.0, "area_explored": 0.5, "fitness": 1.0,
                 "targets_visited": v, "num_targets": 4} for s, v in ((True, 3), (False, 1))]
    row = summarise(episodes)
    assert row["targets_mean"] == 2.0 and row["targets_sd"] == 1.0 and row["num_targets"] == 4
    rows = {"champion": row, "heuristic": row, "planner": row}
    rescue = EvalReport("c.pkl", "rescue", 0, [1, 2], "rescue-s16-beacons", 1200.0, rows)
    assert "survivors found" in rescue.table() and "2.00 +- 1.00 of 4" in rescue.table()
    assert rescue.to_json()["extra_columns"] == {"targets": "survivors found"}
    inspection = EvalReport("c.pkl", "inspection", 0, [1, 2], "x", 1500.0, rows)
    assert "checkpoints (mean +- sd)" in inspection.table()
    indoor = EvalReport("c.pkl", "indoor", 0, [1, 2], "x", 300.0, {"champion": row})
    assert "+-" not in indoor.table() and indoor.controllers == ["champion"]


def test_baselines_beside_a_pooled_champion_read_the_per_target_twin(tmp_path: Path, tiny: dict, capsys) -> None:
    """The heuristics track each target by its own beacon pair, so beside a `--pooled-beacons` champion they
    run on the same maps with the per-target pairs (more than the champion reads), and the report says so."""
    from sim.baselines import make_baseline
    from sim.envs import RoverIndoorEnv
    from sim.layout import make_layout
    from toolkit.evaluators import run_policy_episode
    from toolkit.evolve import EvolveOptions, run_evolution

    run = run_evolution(EvolveOptions(out=tmp_path / "pb", generations=1, workers=1, pooled_beacons=True, **tiny))
    js = tmp_path / "eval.json"
    assert main(["eval", str(run.champion_path), "--trials", "2", "--seed", "4", "--max-time", "20",
                 "--workers", "1", "--json", str(js)]) == 0
    assert "baselines read indoor-s16-beacons: a beacon pair per target" in capsys.readouterr().out
    data = json.loads(js.read_text())
    assert data["layout"] == "indoor-s16-beacons-pooled" and data["baseline_layout"] == "indoor-s16-beacons"
    env = RoverIndoorEnv(layout=make_layout("indoor"), max_time_s=20.0)
    for seed, trial in zip(heldout_seeds(4, 2), data["episodes"], strict=True):
        for kind in ("heuristic", "planner"):
            alone = run_policy_episode(env, make_baseline(env, kind), seed)
            assert (trial[kind]["fitness"], trial[kind]["collisions"]) == (alone.fitness, alone.collisions)


def test_eval_rows_carry_intervals_and_paired_tests() -> None:
    """Success gets a Wilson interval; each row is paired with the champion map by map (exact McNemar)."""
    from toolkit.evaluate import EvalReport, summarise

    def ep(success: bool) -> dict:
        return {"success": success, "collisions": 0, "time_s": 100.0, "area_explored": 0.5, "fitness": 1.0}

    champ = [True] * 12 + [False] * 8
    base = [False] * 10 + [True] * 2 + [False] * 8
    trials = [{"seed": i, "champion": ep(a), "heuristic": ep(b)} for i, (a, b) in enumerate(zip(champ, base, strict=True))]
    rows = {"champion": summarise([t["champion"] for t in trials]), "heuristic": summarise([t["heuristic"] for t in trials])}
    report = EvalReport("c.pkl", "indoor", 0, list(range(20)), "x", 300.0, rows, trials)
    lo, hi = rows["champion"]["success_ci95"]
    assert round(lo, 3) == 0.387 and round(hi, 3) == 0.781  # Wilson, 12/20
    tests = report.to_json()["paired_tests"]
    assert tests["heuristic"]["a_only"] == 10 and tests["heuristic"]["b_only"] == 0
    assert tests["heuristic"]["p_value"] == pytest.approx(2 / 2**10)
    table = report.table()
    assert "60% (12/20) [39-78]" in table and "p=0.002 (+10/-0)" in table


def _without_engine(data: dict) -> dict:
    return {k: v for k, v in data.items() if k not in ("engine", "row_engines")}


@pytest.mark.parametrize("name", ["indoor", "rescue", "inspection"])
def test_eval_json_is_identical_on_the_batch_and_reference_engines(name: str, tmp_path: Path, capsys) -> None:
    """Issue 22: the batched engine runs all maps of the champion row at once, and changes no number."""
    champion = Path(__file__).parents[2] / "champions" / f"{name}.pkl"
    if not champion.exists():
        pytest.skip(f"no shipped {name} champion")
    out = {}
    for engine, workers in (("reference", "1"), ("batch", "1"), ("batch", "2")):
        js = tmp_path / f"{engine}{workers}.json"
        assert main(["eval", str(champion), "--trials", "3", "--seed", "7", "--maps", "screening", "--max-time", "15",
                     "--baselines", "heuristic", "--workers", workers, "--engine", engine, "--no-progress",
                     "--json", str(js)]) == 0
        out[engine, workers] = json.loads(js.read_text())
    ref = out["reference", "1"]
    assert ref["engine"] == "reference" and ref["row_engines"] == {"champion": "reference", "heuristic": "reference"}
    for key in (("batch", "1"), ("batch", "2")):
        assert out[key]["engine"] == "batch"
        assert out[key]["row_engines"] == {"champion": "batch", "heuristic": "reference"}  # baselines: Python
        assert _without_engine(out[key]) == _without_engine(ref)
    assert "engine batch (champion batch, heuristic reference)" in capsys.readouterr().out


def test_batch_engine_records_equal_the_reference_trajectories_included(serial_run: Path) -> None:
    """Kept trajectories and every record field agree too (the plot reads them), feed-forward genome."""
    kw = {"trials": 3, "seed": 2, "workers": 1, "max_time_s": 10.0, "keep_trajectories": 2, "baselines": ()}
    ref = evaluate_champion(serial_run / "champion.pkl", engine="reference", **kw)
    batch = evaluate_champion(serial_run / "champion.pkl", engine="batch", **kw)
    assert batch.trials == ref.trials and batch.rows == ref.rows
    assert "trajectory" in batch.trials[1]["champion"] and "trajectory" not in batch.trials[2]["champion"]


def test_eval_refuses_an_unknown_engine_or_map_space(serial_run: Path) -> None:
    with pytest.raises(ToolkitError, match="--engine: unknown 'gpu'"):
        evaluate_champion(serial_run / "champion.pkl", trials=1, engine="gpu")
    with pytest.raises(ToolkitError, match="--maps: unknown 'training'"):
        evaluate_champion(serial_run / "champion.pkl", trials=1, maps="training")
