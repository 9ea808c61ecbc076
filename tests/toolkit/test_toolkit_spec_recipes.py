"""champions/<scenario>.toml: each shipped champion's recipe is one file and one command.

Two checks per recipe. Statically, its last stage is the experiment the shipped bundle records: the
same neat-python config items, the same sensor layout and the same spec (all but the generation count
and the file it was seeded from, which were the hand-stopped runs' own). Then the recipe runs, each
stage for one generation with a tiny population and 5 s episodes (`--set` applies to every stage),
and each stage's run directory starts from what the file says: its spec is the file's with those
overrides, and a later stage is seeded from the earlier stage's champion.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from toolkit.bundle import ChampionBundle
from toolkit.cli import main
from toolkit.evolve import make_layout_for
from toolkit.features import checked_neat_overrides
from toolkit.neat_config import ini_items, render_config
from toolkit.spec import RunSpec, apply, expand_stages, load_spec_file

CHAMPIONS = Path(__file__).resolve().parents[2] / "champions"
# recipe file stem (champions/<stem>.toml, its bundle champions/<stem>.pkl) -> its stages
RECIPES = {"indoor": ["home", "refine"], "indoor-v4": ["indoor-val", "indoor-v2", "indoor-v3", "indoor-v4"],
           "rescue": ["x110", "x114", "x116"], "inspection": [""]}
TINY = [("run.generations", 1), ("run.pop", 6), ("run.episodes", 1), ("env.max_time", 5.0),
        ("run.validation_episodes", 1), ("run.validation_candidates", 1)]


def _stages(scenario: str, out: Path, cli: list | None = None) -> list:
    base, tables = load_spec_file(CHAMPIONS / f"{scenario}.toml")
    return expand_stages(base, tables, out, cli or [], source=f"{scenario}.toml")


def _rendered(spec: RunSpec) -> tuple[str, dict]:
    layout = make_layout_for(spec.sensors, spec.env.scenario)
    text = render_config(spec.env.scenario, num_inputs=layout.width, pop_size=spec.run.pop,
                         overrides=checked_neat_overrides({s: dict(v) for s, v in spec.neat.items()}))
    return text, layout.to_dict()


@pytest.mark.parametrize("scenario", sorted(RECIPES))
def test_recipe_is_the_shipped_champions_experiment(scenario: str, tmp_path: Path) -> None:
    stages = _stages(scenario, tmp_path)
    assert [s.name for s in stages] == RECIPES[scenario]
    shipped = ChampionBundle.load(CHAMPIONS / f"{scenario}.pkl")
    last = stages[-1].spec.resolved()
    text, layout = _rendered(last)
    assert ini_items(text) == ini_items(shipped.config_text)  # every item (the INI's comments have been edited since)
    assert layout == shipped.layout
    diff = last.experiment_diff(RunSpec.from_dict(shipped.spec))
    assert [path for path, _a, _b in diff] == (["search.transfer.init_from"] if len(stages) > 1 else [])
    if scenario == "indoor-v4":  # the first stage is the earlier shipped champion, kept as indoor-v1.pkl
        v1 = ChampionBundle.load(CHAMPIONS / "indoor-v1.pkl")
        first = stages[0].spec.resolved()
        assert ini_items(_rendered(first)[0]) == ini_items(v1.config_text)
        assert first.experiment_diff(RunSpec.from_dict(v1.spec)) == []
        assert RunSpec.from_dict(v1.spec).run.generations == first.run.generations == 45


@pytest.mark.parametrize("scenario", sorted(RECIPES))
def test_recipe_runs_and_each_stage_starts_from_what_the_file_says(scenario: str, tmp_path: Path) -> None:
    out = tmp_path / scenario
    argv = ["evolve", str(CHAMPIONS / f"{scenario}.toml"), "--out", str(out), "--workers", "1", "--no-progress"]
    for path, value in TINY:
        argv += ["--set", f"{path}={value}"]
    assert main(argv) == 0
    expected = _stages(scenario, out, TINY)
    for n, stage in enumerate(expected):
        run = out / stage.name if stage.name else out
        # a screened stage is one run per seed (DIR/<stage>/seed-<s>) and the kept champion
        runs = ([(run / f"seed-{seed}", stage.spec.replace({"run.seed": seed})) for seed in stage.screen.seeds]
                if stage.screen is not None else [(run, stage.spec)])
        for where, spec in runs:
            recorded = RunSpec.from_dict(json.loads((where / "run.json").read_text())["spec"])
            assert recorded == spec.resolved()
            assert (where / "config.ini").read_text() == _rendered(spec)[0]
            champion = ChampionBundle.load(where / "champion.pkl")
            assert champion.spec == recorded.to_dict() and champion.generations == 1
            if n:
                parent = out / expected[n - 1].name / "champion.pkl"
                assert recorded.search.transfer.init_from == str(parent)
                assert parent.is_file()
            else:  # the file's own starting point (none, or a shipped champion)
                assert recorded.search.transfer.init_from == stage.spec.search.transfer.init_from
        if stage.screen is not None:
            kept = json.loads((run / "screen.json").read_text())["chosen_seed"]
            assert (run / "champion.pkl").read_bytes() == (run / f"seed-{kept}" / "champion.pkl").read_bytes()
    if not expected[0].name:  # one run: a second start refuses to overwrite it, as any run does
        assert main(argv) == 2
        return
    # the same command again skips the finished stages (how an interrupted recipe goes on)
    before = [(out / s.name / "champion.pkl").read_bytes() for s in expected]
    assert main(argv) == 0
    assert [(out / s.name / "champion.pkl").read_bytes() for s in expected] == before


def test_recipe_overrides_reach_every_stage(tmp_path: Path) -> None:
    stages = _stages("rescue", tmp_path, [("env.shaping.goal_progress", 5.0)])
    assert {s.spec.env.shaping.goal_progress for s in stages} == {5.0}
    assert [s.spec.run.generations for s in stages] == [5, 19, 2]
    assert stages[-1].spec.neat["DefaultGenome"]["weight_mutate_power"] == 0.1
    assert "weight_mutate_power" not in stages[0].spec.neat["DefaultGenome"]
    assert apply(stages[0].spec, {}) == stages[0].spec
