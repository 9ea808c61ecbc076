"""A screened stage runs once per seed, keeps the champion that does best on screening maps, and chains on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from toolkit.cli import main
from toolkit.errors import ToolkitError
from toolkit.screening import parse_screen, score
from toolkit.seeds import SEED_SPACES

SPEC = """
[env]
scenario = "indoor"
max_time = 8.0

[run]
pop = 6
episodes = 1
validation_episodes = 1
generations = 1

[[stage]]
name = "explore"
screen = {seeds = [3, 4, 5], maps = 3, block = 2, max_time = 10.0}

[[stage]]
name = "refine"
[stage.run]
seed = 9
"""


def test_screened_stage_keeps_the_best_candidate_and_seeds_the_next(tmp_path: Path, capsys) -> None:
    spec = tmp_path / "recipe.toml"
    spec.write_text(SPEC)
    out = tmp_path / "run"
    assert main(["evolve", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    record = json.loads((out / "explore" / "screen.json").read_text())
    assert [c["seed"] for c in record["candidates"]] == [3, 4, 5] and record["maps"] == "screening"
    for c in record["candidates"]:  # each a complete run of the stage under its own seed
        run = json.loads((out / "explore" / f"seed-{c['seed']}" / "run.json").read_text())
        assert run["spec"]["run"]["seed"] == c["seed"] and c["maps"] == 3 and c["max_time_s"] == 10.0
    best = max(record["candidates"], key=lambda c: (score(c), -record["candidates"].index(c)))
    assert record["chosen_seed"] == best["seed"] and "<- kept" in printed
    kept = (out / "explore" / f"seed-{best['seed']}" / "champion.pkl").read_bytes()
    assert (out / "explore" / "champion.pkl").read_bytes() == kept
    # the next stage is seeded from the kept champion
    refine = json.loads((out / "refine" / "run.json").read_text())
    assert refine["spec"]["search"]["transfer"]["init_from"] == str(out / "explore" / "champion.pkl")
    # the screening maps are the screening space's (never report maps)
    from toolkit.evaluate import evaluate_champion

    again = evaluate_champion(out / "explore" / "champion.pkl", trials=3, seed=2, maps="screening", baselines=(),
                              max_time_s=10.0, keep_trajectories=0)
    assert all(s in SEED_SPACES["screening"] for s in again.seeds)
    assert again.rows["champion"]["successes"] == best["successes"]
    assert again.rows["champion"]["avg_reward"] == best["avg_reward"]
    # rerunning the command does nothing new: every seed's run and the screening are finished
    assert main(["evolve", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert "already holds this stage's screened champion" in capsys.readouterr().out


@pytest.mark.parametrize("table, message", [
    ({"seeds": []}, "list of 1 to"),
    ({"seeds": [1, 1]}, "twice"),
    ({"seeds": [1], "maps": 0}, "screen.maps"),
    ({"seeds": [1], "block": -1}, "screen.block"),
    ({"seeds": [1], "trials": 3}, "no entry trials"),
    ({"seeds": ["1"]}, "run seeds"),
])
def test_bad_screen_tables_are_refused(table: dict, message: str) -> None:
    with pytest.raises(ToolkitError, match=message):
        parse_screen(table, "recipe.toml [[stage]] explore")
