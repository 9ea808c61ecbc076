"""`toolkit evolve` end to end in the real simulator, kept tiny (a few genomes, 10 s episodes).

What matters is behaviour: the champion file loads and reproduces its recorded fitness, a seeded
run does not depend on the number of worker processes, and a resumed run equals the uninterrupted
one.
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from toolkit.bundle import ChampionBundle
from toolkit.cli import main
from toolkit.errors import ToolkitError
from toolkit.evaluators import (
    HELDOUT_SEED_BASE,
    EnvSpec,
    evaluate_genome,
    heldout_seeds,
    training_seeds,
    validation_seeds,
)
from toolkit.evolve import STATS_COLUMNS, EvolveOptions, read_stats, run_evolution


def _genome_signature(g) -> tuple:
    nodes = sorted((k, n.bias, n.response, n.activation, n.aggregation) for k, n in g.nodes.items())
    conns = sorted((k, c.weight, c.enabled, c.innovation) for k, c in g.connections.items())
    return g.key, g.fitness, nodes, conns


def test_smoke_run_writes_a_loadable_champion_that_reproduces_its_fitness(serial_run: Path) -> None:
    out = serial_run
    for name in ("config.ini", "layout.json", "run.json", "stats.csv", "fitness.png", "champion.pkl",
                 "checkpoints/neat-checkpoint-3"):
        assert (out / name).is_file(), name
    rows = read_stats(out / "stats.csv")
    assert [r["generation"] for r in rows] == [0, 1, 2]
    with (out / "stats.csv").open() as f:
        assert next(csv.reader(f)) == STATS_COLUMNS
    assert all(r["env_steps"] > 0 and r["num_species"] >= 1 for r in rows)
    # The champion is chosen on the fixed validation maps, not on the generation's training maps.
    assert rows[-1]["champion_fitness"] == max(r["validation_fitness"] for r in rows)

    champ = ChampionBundle.load(out / "champion.pkl")
    assert champ.config_text == (out / "config.ini").read_text()
    assert champ.scenario == "indoor" and champ.seed == 3 and champ.generations == 3
    assert "toolkit evolve" in champ.command and "--seed 3" in champ.command
    assert len(champ.layout["inputs"]) == champ.config().genome_config.num_inputs == 29
    assert champ.fitness == rows[-1]["champion_fitness"]

    # Evaluation is a pure function of (genome, config, seeds): the run's validation maps give back
    # exactly the fitness evolution recorded for the champion, in a fresh environment.
    env = EnvSpec("indoor", champ.layout, max_time_s=10.0).make()
    try:
        fitness, steps = evaluate_genome(champ.genome, champ.config(), env, validation_seeds(3, 5))
    finally:
        env.close()
    assert fitness == champ.fitness and steps > 0


def test_without_validation_the_champion_is_the_best_training_genome(tmp_path: Path, tiny: dict) -> None:
    out = tmp_path / "noval"
    run_evolution(EvolveOptions(out=out, generations=2, workers=1, **{**tiny, "validation_episodes": 0}))
    rows = read_stats(out / "stats.csv")
    champ = ChampionBundle.load(out / "champion.pkl")
    assert champ.fitness == rows[-1]["champion_fitness"] == max(r["best_fitness"] for r in rows)
    gen_row = next(r for r in rows if r["best_fitness"] == champ.fitness)
    assert gen_row["episode_seeds"] == training_seeds(3, gen_row["generation"], 2)
    env = EnvSpec("indoor", champ.layout, max_time_s=10.0).make()
    try:
        fitness, _ = evaluate_genome(champ.genome, champ.config(), env, gen_row["episode_seeds"])
    finally:
        env.close()
    assert fitness == champ.fitness


def test_validation_maps_are_fixed_per_run_and_disjoint_from_heldout() -> None:
    assert validation_seeds(3, 5) == validation_seeds(3, 5) != validation_seeds(4, 5)
    assert all(0 <= s < HELDOUT_SEED_BASE for s in validation_seeds(3, 50))
    assert not set(validation_seeds(3, 50)) & set(training_seeds(3, 0, 50))


def test_workers_do_not_change_the_result(serial_run: Path, tmp_path: Path, tiny: dict) -> None:
    out = tmp_path / "w2"
    run_evolution(EvolveOptions(out=out, generations=3, workers=2, **tiny))
    a = ChampionBundle.load(serial_run / "champion.pkl")
    b = ChampionBundle.load(out / "champion.pkl")
    assert _genome_signature(a.genome) == _genome_signature(b.genome)
    assert a.fitness == b.fitness
    keys = ["generation", "best_fitness", "mean_fitness", "stdev_fitness", "num_species", "best_genome_key",
            "episode_seeds"]
    strip = lambda rows: [{k: r[k] for k in keys} for r in rows]  # noqa: E731
    assert strip(read_stats(serial_run / "stats.csv")) == strip(read_stats(out / "stats.csv"))


def test_resume_continues_exactly(serial_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    shutil.copytree(serial_run, out)
    (out / "champion.pkl").unlink()  # the checkpoint itself carries the champion so far
    # repeating the run's own options is no conflict, however they are spelled: the checkpoint
    # records "the scenario's range" (indoor 10 m) as None
    code = main(["evolve", "--resume", str(out / "checkpoints" / "neat-checkpoint-1"), "--generations", "3",
                 "--workers", "1", "--no-progress", "--seed", "3", "--lidar-range", "10"])
    assert code == 0
    a = ChampionBundle.load(serial_run / "champion.pkl")
    b = ChampionBundle.load(out / "champion.pkl")
    assert _genome_signature(a.genome) == _genome_signature(b.genome)
    rows = read_stats(out / "stats.csv")
    assert [r["generation"] for r in rows] == [0, 1, 2]
    assert [r["best_fitness"] for r in rows] == [r["best_fitness"] for r in read_stats(serial_run / "stats.csv")]


def test_resume_refuses_conflicting_experiment_options(serial_run: Path, capsys) -> None:
    code = main(["evolve", "--resume", str(serial_run / "checkpoints" / "neat-checkpoint-1"), "--generations", "3",
                 "--seed", "4", "--out", str(serial_run.parent / "elsewhere")])
    assert code == 2
    assert "seed=4 (checkpoint: 3)" in capsys.readouterr().err


def test_lidar_range_goes_into_the_champion_layout_and_the_command(tmp_path: Path, tiny: dict, capsys) -> None:
    r = run_evolution(EvolveOptions(out=tmp_path / "r4", generations=1, workers=1, scenario="rescue",
                                    lidar_range_m=4.0, **tiny))
    layout = r.champion.layout
    assert layout["lidar_range_m"] == 4.0 and layout["name"] == "rescue-s16-4m-beacons-tilt"
    assert "--lidar-range 4 " in r.champion.command
    # the recorded fitness is what the champion's own layout gives back, not the default 20 m one
    from sim.layout import make_layout

    for layout_used, same in ((layout, True), (make_layout("rescue").to_dict(), False)):
        env = EnvSpec("rescue", layout_used, max_time_s=10.0).make()
        try:
            fitness, _ = evaluate_genome(r.champion.genome, r.champion.config(), env, validation_seeds(3, 5))
        finally:
            env.close()
        assert (fitness == r.champion.fitness) is same
    for bad in ("0", "-2", "nan", "inf"):
        assert main(["evolve", "--lidar-range", bad, "--out", str(tmp_path / "bad"), "--no-progress"]) == 2
        assert f"--lidar-range must be finite and positive, got {float(bad)}" in capsys.readouterr().err
        assert not (tmp_path / "bad").exists()


def test_proximity_encoding_goes_into_the_layout_the_command_and_the_checkpoint(tmp_path: Path, tiny: dict,
                                                                                capsys) -> None:
    r = run_evolution(EvolveOptions(out=tmp_path / "px", generations=1, workers=1, lidar_range_m=4.0,
                                    lidar_encoding="proximity", **tiny))
    assert r.champion.layout["lidar_encoding"] == "proximity"
    assert r.champion.layout["name"] == "indoor-s16-4m-prox-beacons"
    assert "--lidar-range 4 --lidar-encoding proximity " in r.champion.command
    resume = ["evolve", "--resume", str(tmp_path / "px" / "checkpoints" / "neat-checkpoint-1"), "--generations", "2",
              "--out", str(tmp_path / "px2")]
    assert main([*resume, "--lidar-encoding", "range"]) == 2
    assert "lidar_encoding='range' (checkpoint: 'proximity')" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evolve", "--lidar-encoding", "inverse", "--out", str(tmp_path / "bad")])
    assert not (tmp_path / "bad").exists() and not (tmp_path / "px2").exists()


def test_pooled_beacons_go_into_the_layout_the_command_and_the_checkpoint(tmp_path: Path, tiny: dict,
                                                                          capsys) -> None:
    r = run_evolution(EvolveOptions(out=tmp_path / "pb", generations=1, workers=1, pooled_beacons=True, **tiny))
    assert r.champion.layout["pooled_beacons"] is True and r.champion.layout["num_targets"] == 1
    assert r.champion.layout["name"] == "indoor-s16-beacons-pooled"
    assert " --pooled-beacons " in r.champion.command
    resume = ["evolve", "--resume", str(tmp_path / "pb" / "checkpoints" / "neat-checkpoint-1"), "--generations", "2",
              "--out", str(tmp_path / "pb2")]
    assert main([*resume, "--pooled-beacons"]) == 0  # the run's own option repeated: no conflict
    capsys.readouterr()
    # the goal vector has no beacons to pool: a one-line error, nothing written
    assert main(["evolve", "--goal-mode", "vector", "--pooled-beacons", "--out", str(tmp_path / "bad"),
                 "--no-progress"]) == 2
    assert "needs goal_mode 'beacons'" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_resume_refuses_another_lidar_range(serial_run: Path, capsys) -> None:
    code = main(["evolve", "--resume", str(serial_run / "checkpoints" / "neat-checkpoint-1"), "--generations", "3",
                 "--lidar-range", "5", "--out", str(serial_run.parent / "elsewhere2")])
    assert code == 2
    assert "sensors.lidar_range=5.0 (checkpoint: None)" in capsys.readouterr().err


def test_refuses_to_overwrite_a_run(serial_run: Path, tiny: dict) -> None:
    with pytest.raises(ToolkitError, match="already holds a run"):
        run_evolution(EvolveOptions(out=serial_run, generations=1, workers=1, **tiny))


def test_training_and_heldout_seeds_are_disjoint_and_deterministic() -> None:
    train = {s for g in range(200) for s in training_seeds(7, g, 5)}
    held = set(heldout_seeds(7, 500))
    assert max(train) < HELDOUT_SEED_BASE <= min(held)
    assert training_seeds(7, 4, 3) == training_seeds(7, 4, 3) != training_seeds(7, 5, 3)
    assert heldout_seeds(1, 5) == heldout_seeds(1, 10)[:5]


def test_lidar_encoding_and_goal_mode_choices_are_the_layouts_own():
    """The spec spells the choices out (importing sim at start-up would load gymnasium): keep them in step."""
    import argparse

    from sim.layout import GOAL_MODES, LIDAR_ENCODINGS
    from toolkit import spec
    from toolkit.cli import build_parser

    assert spec.LIDAR_ENCODINGS == tuple(LIDAR_ENCODINGS) and spec.GOAL_MODES == tuple(GOAL_MODES)
    assert spec.BY_PATH["sensors.lidar_encoding"].choices == spec.LIDAR_ENCODINGS
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    action = next(a for a in sub.choices["evolve"]._actions if "--lidar-encoding" in a.option_strings)
    assert tuple(action.choices) == LIDAR_ENCODINGS
