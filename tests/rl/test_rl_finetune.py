"""A tiny `toolkit finetune` run: its bundle loads safely, exports and verifies bit-exact, and is seeded."""

from __future__ import annotations

import csv
import json
import pickle
import shutil

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from conftest import CHAMPION  # noqa: E402

from toolkit.bundle import ChampionBundle  # noqa: E402

# A few hundred steps: two rollouts of 128, the actor trained from the first (no critic warm-up), and
# a high learning rate so that the weights visibly move.
TINY = ["--steps", "256", "--n-steps", "128", "--batch-size", "64", "--n-epochs", "2", "--max-time", "8",
        "--critic-warmup", "0", "--lr", "1e-3", "--validation-episodes", "1", "--check-vectors", "200",
        "--check-steps", "40", "--seed", "5", "--no-progress"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from toolkit.cli import main

    out = tmp_path_factory.mktemp("finetune") / "run"
    assert main(["finetune", str(CHAMPION), "--out", str(out), *TINY]) == 0
    return out


def test_bundle_loads_through_the_safe_loader_with_provenance(tiny_run):
    parent = ChampionBundle.load(CHAMPION)
    child = ChampionBundle.load(tiny_run / "champion.pkl")
    assert child.scenario == parent.scenario and child.layout == parent.layout
    assert child.config_text == parent.config_text and child.feed_forward
    assert set(child.genome.connections) == set(parent.genome.connections)
    assert set(child.genome.nodes) == set(parent.genome.nodes)
    changed = [k for k, c in child.genome.connections.items() if c.weight != parent.genome.connections[k].weight]
    assert changed, "PPO did not move any weight"
    assert "toolkit finetune" in child.command and str(CHAMPION) in child.command
    for flag in ("--steps 256", "--seed 5", "--lr 0.001", "--max-time 8.0"):
        assert flag in child.command
    summary = json.loads((tiny_run / "finetune.json").read_text())
    assert summary["parent"]["path"] == str(CHAMPION) and len(summary["parent"]["sha256"]) == 64
    assert summary["timesteps"] == 256 and summary["options"]["lr"] == 1e-3 and summary["options"]["seed"] == 5
    assert summary["equivalence_before"]["random"]["ok"] and summary["equivalence_after"]["recorded"]["ok"]
    assert summary["equivalence_before"]["random"]["max_error"] <= 1e-12
    with open(tiny_run / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and {"seed", "fitness", "success"} <= set(rows[0])
    assert (tiny_run / "progress.csv").read_text().startswith(("time/", "train/", "rollout/"))


def test_export_and_verify_bit_exact(tiny_run, tmp_path):
    """codegen's own export + verify on the host C target, like any other genome."""
    if not shutil.which("gcc"):
        pytest.skip("no gcc")
    from codegen.export import export_program
    from codegen.verify import NeatReference, run_verification
    from toolkit.commands.export import load_and_compile
    from toolkit.evaluators import EnvSpec

    loaded, program = load_and_compile(tiny_run / "champion.pkl", None)
    files = export_program(program, "c", tmp_path / "export")
    sources = {name: files[name].read_text() for name in ("controller.h", "controller.c")}
    spec = EnvSpec(loaded.meta.get("scenario", "indoor"), loaded.layout, max_time_s=6.0)
    report = run_verification(program, lambda: NeatReference(loaded.network, False), "c", tmp_path / "work",
                              sources=sources, compilers=["gcc"], opt_levels=["-O2"], random_count=200,
                              env_factory=spec.make, steps=50, episodes=1)
    assert report["bit_identical"], json.dumps(report)[:2000]
    assert report["closed_loop"]["targets"][0]["identical"]


def test_same_seed_same_weights(tiny_run, tmp_path):
    from toolkit.cli import main

    assert main(["finetune", str(CHAMPION), "--out", str(tmp_path / "again"), *TINY]) == 0
    a = ChampionBundle.load(tiny_run / "champion.pkl").genome
    b = ChampionBundle.load(tmp_path / "again" / "champion.pkl").genome
    assert pickle.dumps(a, protocol=4) == pickle.dumps(b, protocol=4)


def test_eval_takes_the_finetuned_bundle(tiny_run):
    from toolkit.evaluate import evaluate_champion

    report = evaluate_champion(tiny_run / "champion.pkl", trials=1, seed=0, workers=1, max_time_s=5.0)
    assert {"champion", "heuristic"} <= set(report.rows) and report.rows["champion"]["episodes"] == 1


def test_scenario_mismatch_is_refused(tmp_path, capsys):
    from toolkit.cli import main

    assert main(["finetune", str(CHAMPION), "--scenario", "rescue", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "evolved for scenario 'indoor'" in capsys.readouterr().err
