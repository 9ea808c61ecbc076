"""`toolkit.spec.RunSpec`: every knob declared once; the CLI, the record, TOML, resume and docs derive from it.

The evolution tests here are tiny (6-8 genomes, 10 s episodes). The central claim: the spec form of a
run and the old flag form of the same run give the same checkpoints and champion, bit for bit, and
both equal what the implementation before the spec (commit 9ce901b) produced.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tomllib
from pathlib import Path

import pytest

from toolkit.bundle import ChampionBundle
from toolkit.checkpoints import restore_checkpoint
from toolkit.cli import build_parser, main
from toolkit.errors import ToolkitError
from toolkit.evolve import read_stats
from toolkit.spec import (
    BY_PATH,
    FIELDS,
    RunSpec,
    apply,
    expand_stages,
    from_command,
    from_kwargs,
    load_spec_file,
    parse_assignment,
    spec_table,
)

DOCS = Path(__file__).resolve().parents[2] / "docs" / "spec.md"
CHAMPIONS = Path(__file__).resolve().parents[2] / "champions"


def _sig(g) -> tuple:
    return (g.key, g.fitness, sorted((k, n.bias, n.response, n.activation, n.aggregation) for k, n in g.nodes.items()),
            sorted((k, c.weight, c.enabled, c.innovation) for k, c in g.connections.items()))


def _rows(run: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if "seconds" not in k and "per_s" not in k}
            for r in read_stats(run / "stats.csv")]


def _populations(run: Path) -> list:
    out = []
    for path in sorted((run / "checkpoints").glob("neat-checkpoint-*")):
        pop, _ = restore_checkpoint(path)
        out.append((pop.generation, sorted(_sig(g) for g in pop.population.values())))
    return out


# ---- declarations and docs ---------------------------------------------------------------------
def test_docs_spec_md_is_generated_from_the_declarations() -> None:
    assert DOCS.read_text() == spec_table(), "regenerate: toolkit evolve --spec-doc > docs/spec.md"
    for f in FIELDS:  # every field is documented, with its help
        assert f"`{f.path}`" in DOCS.read_text() and f.help


def test_evolve_help_shows_at_most_fifteen_options() -> None:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    shown = [a for a in sub.choices["evolve"]._actions
             if a.help != argparse.SUPPRESS and a.option_strings and "-h" not in a.option_strings]
    assert len(shown) <= 15, [a.option_strings for a in shown]  # 49 before the spec
    # every old flag is a hidden alias of a declared field, and nothing else is hidden but two switches
    hidden = {s for a in sub.choices["evolve"]._actions if a.help == argparse.SUPPRESS for s in a.option_strings}
    from toolkit.commands.evolve import _NEAT_ITEM_FLAGS

    assert hidden == ({f.flag for f in FIELDS if f.flag and not f.visible} | {"--no-fast-neat", "--lockstep"}
                      | set(_NEAT_ITEM_FLAGS))


def test_a_removed_neat_item_flag_names_its_replacement(capsys) -> None:
    for argv, hint in ((["--activations", "tanh"], "--set neat.DefaultGenome.activation_options=tanh"),
                       (["--recurrent"], "--set neat.DefaultGenome.feed_forward=false")):
        with pytest.raises(SystemExit) as exc:
            main(["evolve", *argv, "--out", "x"])
        assert exc.value.code == 2 and hint in capsys.readouterr().err


def test_toml_round_trip_and_record() -> None:
    spec = from_kwargs(scenario="rescue", max_time_s=600.0, pooled_beacons=True, lidar_range_m=3.0,
                       lidar_encoding="proximity", ignore_inputs="heading_sin,heading_cos", stagnation_boost=8,
                       collision_penalty=50.0, exploration_cap=400, no_exploration=True, pop=50, seed=110)
    spec = apply(spec, [parse_assignment("neat.DefaultGenome.bias_mutate_power=0.05"),
                        parse_assignment("neat.DefaultGenome.activation_options=tanh")])
    text = spec.to_toml(header="a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n")
    assert RunSpec.from_dict(tomllib.loads(text)) == spec
    assert RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    assert spec.env.shaping.exploration is False and spec.search.ignore_inputs == ("heading_sin", "heading_cos")
    assert spec.neat == {"DefaultGenome": {"bias_mutate_power": 0.05, "activation_options": "tanh"}}


def test_set_parses_by_the_declared_type_and_refuses_unknown_fields() -> None:
    assert parse_assignment("env.max_time=600") == ("env.max_time", 600.0)
    assert parse_assignment("sensors.pooled_beacons=true") == ("sensors.pooled_beacons", True)
    assert parse_assignment("env.shaping.collision_penalty=none") == ("env.shaping.collision_penalty", None)
    assert parse_assignment("search.ignore_inputs=a, b") == ("search.ignore_inputs", ("a", "b"))
    assert parse_assignment("neat.DefaultGenome.bias_mutate_power=0.1") == ("neat.DefaultGenome.bias_mutate_power", 0.1)
    assert parse_assignment("neat.DefaultGenome.feed_forward=false") == ("neat.DefaultGenome.feed_forward", False)
    assert parse_assignment("neat.DefaultGenome.activation_options=tanh relu") == (
        "neat.DefaultGenome.activation_options", "tanh relu")
    for bad, why in (("env.max_tme=5", "unknown spec field 'env.max_tme'"), ("run.pop=many", "is not a int"),
                     ("env.max_time", "expected PATH=VALUE"), ("neat.bias_mutate_power=1", "neat.SECTION.ITEM"),
                     ("run.pop=none", "run.pop: --pop: 'none' is not a int")):
        with pytest.raises(ToolkitError, match=why):
            parse_assignment(bad)


def test_validation_names_the_field_and_its_flag() -> None:
    for changes, why in (({"run.pop": 1}, "run.pop: --pop must be at least 2, got 1"),
                         ({"search.novelty.weight": 2.0}, "search.novelty.weight: --novelty-weight must be in"),
                         ({"sensors.goal_mode": "telepathy"}, "must be one of beacons, vector"),
                         ({"search.reinject.every": 2}, "go together"),
                         ({"neat.DefaultGenome.num_inputs": 5}, "follows the sensor layout"),
                         ({"run.episodes": 2.5}, "run.episodes: --episodes must be a int")):
        with pytest.raises(ToolkitError, match=why):
            apply(RunSpec(), changes)
    with pytest.raises(ToolkitError, match=r"spec: run.pop: --pop must be a int, got '50'"):
        RunSpec.from_dict({"run": {"pop": "50"}})
    with pytest.raises(ToolkitError, match="unknown spec field 'run.popsize'"):
        RunSpec.from_dict({"run": {"popsize": 50}})


def test_resume_diff_is_on_canonical_experiment_fields() -> None:
    a = from_kwargs(scenario="indoor")
    assert a.experiment_diff(from_kwargs(scenario="indoor", lidar_range_m=10.0, max_time_s=300.0, generations=99)) == []
    diff = a.experiment_diff(apply(a, {"sensors.lidar_range": 5.0, "neat.DefaultGenome.num_hidden": 2}))
    assert diff == [("sensors.lidar_range", None, 5.0), ("neat.DefaultGenome.num_hidden", None, "2")]


# ---- stages ------------------------------------------------------------------------------------
def test_stages_chain_champions_and_take_the_command_line_last(tmp_path: Path) -> None:
    path = tmp_path / "chain.toml"
    path.write_text('[run]\npop = 20\n\n[[stage]]\nname = "a"\n[stage.run]\nseed = 1\n\n'
                    '[[stage]]\nname = "b"\n[stage.run]\nseed = 2\n[stage.neat.DefaultGenome]\nnum_hidden = 1\n\n'
                    '[[stage]]\nname = "c"\n[stage.search.transfer]\ninit_from = "elsewhere.pkl"\n')
    base, stages = load_spec_file(path)
    runs = expand_stages(base, stages, tmp_path / "out", [("run.pop", 8)])
    assert [r.name for r in runs] == ["a", "b", "c"]
    assert [r.spec.run.seed for r in runs] == [1, 2, 0] and {r.spec.run.pop for r in runs} == {8}
    assert runs[0].spec.search.transfer.init_from is None
    assert runs[1].spec.search.transfer.init_from == str(tmp_path / "out" / "a" / "champion.pkl")
    assert runs[2].spec.search.transfer.init_from == "elsewhere.pkl"  # a stage's own seed wins
    assert runs[1].spec.neat == {"DefaultGenome": {"num_hidden": 1}} and runs[2].spec.neat == {}
    path.write_text('[[stage]]\nname = "a"\n[[stage]]\nname = "a"\n')
    with pytest.raises(ToolkitError, match="two stages are named 'a'"):
        load_spec_file(path)


# ---- bit-identical: flag form, spec form, and the implementation before the spec -----------------
# The "rescue" case of /tmp/ref in the spec's commit message, computed with commit 9ce901b (before
# the spec): sha256 prefixes of the champion's genome, the stats rows and the last population.
_BEFORE_SPEC = {"champion": "d0e0f7eea7f54c6f", "rows": "ffaa74058278c5ef", "population": "58b552175fd87d45"}
_RESCUE_FLAGS = ["--scenario", "rescue", "--generations", "3", "--pop", "8", "--episodes", "2", "--max-time", "10",
                 "--seed", "5", "--pooled-beacons", "--lidar-encoding", "proximity", "--lidar-range", "3",
                 "--lidar-sectors", "16", "--charge-early-end", "--collision-penalty", "50", "--goal-progress", "10",
                 "--exploration-cap", "400", "--stagnation-boost", "1", "--boost-generations", "1",
                 "--validation-episodes", "2", "--validation-candidates", "2",
                 "--ignore-inputs", "heading_sin,heading_cos,tilt_pitch,tilt_roll",
                 "--set", "neat.DefaultGenome.activation_options=tanh",
                 "--set", "neat.DefaultGenome.bias_mutate_power=0.05",
                 "--set", "neat.DefaultGenome.bias_replace_rate=0.0",
                 "--set", "neat.DefaultGenome.initial_connection=full_direct"]
_RESCUE_TOML = """
[env]
scenario = "rescue"
max_time = 10.0
[env.shaping]
charge_early_end = true
collision_penalty = 50.0
goal_progress = 10.0
exploration_cap = 400
[sensors]
lidar_range = 3.0
lidar_encoding = "proximity"
pooled_beacons = true
[search]
ignore_inputs = ["heading_sin", "heading_cos", "tilt_pitch", "tilt_roll"]
[search.boost]
patience = 1
generations = 1
[neat.DefaultGenome]
activation_options = "tanh"
bias_mutate_power = 0.05
bias_replace_rate = 0.0
initial_connection = "full_direct"
[run]
generations = 3
pop = 8
episodes = 2
seed = 5
validation_episodes = 2
validation_candidates = 2
"""


def _digest(run: Path) -> dict[str, str]:
    from toolkit.checkpoints import latest_checkpoint

    h = lambda x: hashlib.sha256(repr(x).encode()).hexdigest()[:16]  # noqa: E731
    pop, _ = restore_checkpoint(latest_checkpoint(run / "checkpoints"))
    return {"champion": h(_sig(ChampionBundle.load(run / "champion.pkl").genome)), "rows": h(_rows(run)),
            "population": h(sorted(_sig(g) for g in pop.population.values()))}


def test_flag_form_and_spec_form_give_identical_checkpoints_and_champion(tmp_path: Path) -> None:
    common = ["--workers", "1", "--no-progress"]
    assert main(["evolve", *_RESCUE_FLAGS, "--out", str(tmp_path / "flags"), *common]) == 0
    (tmp_path / "rescue.toml").write_text(_RESCUE_TOML)
    assert main(["evolve", str(tmp_path / "rescue.toml"), "--out", str(tmp_path / "spec"), *common]) == 0
    flags, spec = tmp_path / "flags", tmp_path / "spec"
    assert _populations(flags) == _populations(spec) and len(_populations(spec)) == 3
    assert _rows(flags) == _rows(spec)
    a, b = ChampionBundle.load(flags / "champion.pkl"), ChampionBundle.load(spec / "champion.pkl")
    assert _sig(a.genome) == _sig(b.genome) and a.fitness == b.fitness
    assert a.spec == b.spec and a.config_text == b.config_text
    assert (flags / "spec.toml").read_text() == (spec / "spec.toml").read_text()
    assert (flags / "config.ini").read_text() == (spec / "config.ini").read_text()
    # the run directory's spec.toml reruns the run
    assert main(["evolve", str(spec / "spec.toml"), "--out", str(tmp_path / "again"), *common]) == 0
    assert _populations(tmp_path / "again") == _populations(spec)
    # and all three are what the flags gave before the spec existed
    assert _digest(spec) == _BEFORE_SPEC


def test_resume_refuses_a_different_spec_file(tmp_path: Path, capsys) -> None:
    (tmp_path / "a.toml").write_text('[run]\ngenerations = 2\npop = 6\nepisodes = 1\nseed = 3\n'
                                     'validation_episodes = 1\n[env]\nmax_time = 5.0\n')
    assert main(["evolve", str(tmp_path / "a.toml"), "--out", str(tmp_path / "a"), "--workers", "1",
                 "--no-progress"]) == 0
    (tmp_path / "b.toml").write_text((tmp_path / "a.toml").read_text().replace("seed = 3", "seed = 4"))
    ckpt = str(tmp_path / "a" / "checkpoints" / "neat-checkpoint-1")
    assert main(["evolve", str(tmp_path / "b.toml"), "--resume", ckpt, "--out", str(tmp_path / "b")]) == 2
    assert "run.seed=4 (checkpoint: 3)" in capsys.readouterr().err
    # its own spec file, with more generations, continues it
    (tmp_path / "c.toml").write_text((tmp_path / "a.toml").read_text().replace("generations = 2", "generations = 3"))
    assert main(["evolve", str(tmp_path / "c.toml"), "--resume", ckpt, "--workers", "1", "--no-progress"]) == 0
    assert [r["generation"] for r in read_stats(tmp_path / "a" / "stats.csv")] == [0, 1, 2]


# ---- bundles carry the spec --------------------------------------------------------------------
def test_version_1_bundles_derive_their_spec_once() -> None:
    rescue = ChampionBundle.load(CHAMPIONS / "rescue.pkl")
    assert rescue.spec is not None and rescue.trained_max_time_s == 600.0
    spec = RunSpec.from_dict(rescue.spec)
    assert spec.sensors.pooled_beacons and spec.sensors.lidar_range == 3.0 and spec.run.seed == 116
    assert spec.neat["DefaultGenome"]["weight_mutate_power"] == "0.1"  # from the config text, as written there
    assert spec.search.ignore_inputs == ("heading_sin", "heading_cos", "tilt_pitch", "tilt_roll")
    # a hand-made command: the task's limit
    derived = from_command("made by hand", "indoor", rescue.config_text.replace("rescue", "indoor"))
    assert derived.env.max_time == 300.0


def test_default_spec_of_a_scenario(capsys) -> None:
    assert main(["evolve", "--scenario", "rescue", "--print-spec"]) == 0
    printed = tomllib.loads(capsys.readouterr().out)
    assert printed["env"]["scenario"] == "rescue" and printed["env"]["max_time"] == 1200.0
    assert RunSpec.from_dict(printed) == from_kwargs(scenario="rescue").resolved()
    assert BY_PATH["env.max_time"].flag == "--max-time"


def test_a_checkpoint_from_before_the_spec_resumes_exactly(tmp_path: Path) -> None:
    """Checkpoints written before the spec carry flat `options`/`features` dicts; their spec is derived
    (the neat-python items from the config text) and the resumed run equals the uninterrupted one."""
    import gzip
    import pickle
    import shutil

    from toolkit.checkpoints import restricted_load

    argv = ["evolve", "--generations", "3", "--pop", "6", "--episodes", "1", "--max-time", "5", "--seed", "3",
            "--validation-episodes", "1", "--stagnation-boost", "1", "--boost-generations", "1", "--workers", "1",
            "--set", "neat.DefaultGenome.bias_mutate_power=0.2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    (tmp_path / "b" / "champion.pkl").unlink()
    ckpt = tmp_path / "b" / "checkpoints" / "neat-checkpoint-1"
    generation, config, population, species, rnd = restricted_load(gzip.decompress(ckpt.read_bytes()))
    meta = config.toolkit_run
    spec = RunSpec.from_dict(meta.pop("spec"))
    meta["options"] = {"scenario": "indoor", "seed": 3, "episodes": 1, "max_time_s": 5.0, "pop": 6,
                       "validation_episodes": 1, "validation_candidates": 3, "lidar_sectors": 16,
                       "goal_mode": "beacons", "control_dt": 0.1}
    meta["features"] = {"stagnation_boost": 1, "boost_generations": 1, "boost_conn_add": 0.6,
                        "bias_mutate_power": 0.2}
    ckpt.write_bytes(gzip.compress(pickle.dumps((generation, config, population, species, rnd))))
    assert main(["evolve", "--resume", str(ckpt), "--generations", "3", "--workers", "1", "--no-progress"]) == 0
    assert _rows(tmp_path / "b") == _rows(tmp_path / "a")
    resumed = RunSpec.from_dict(json.loads((tmp_path / "b" / "run.json").read_text())["spec"])
    assert resumed.experiment_diff(spec) == []
