"""`toolkit baseline sac` smoke run and the policy loader `toolkit eval` uses for an RL row."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from conftest import CHAMPION  # noqa: E402

from toolkit.bundle import ChampionBundle  # noqa: E402
from toolkit.errors import ToolkitError  # noqa: E402
from toolkit.rl.policies import evaluate_rl_policy, load_rl_policy  # noqa: E402


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    from toolkit.cli import main

    out = tmp_path_factory.mktemp("sac") / "run"
    assert main(["baseline", "sac", "--steps", "96", "--learning-starts", "32", "--batch-size", "32",
                 "--max-time", "4", "--seed", "2", "--like", str(CHAMPION), "--validation-episodes", "1",
                 "--out", str(out), "--no-progress"]) == 0
    return out


def test_outputs_and_provenance(sac_run):
    for name in ("sac_policy.pt", "sac_model.zip", "baseline.json", "progress.csv", "episodes.csv"):
        assert (sac_run / name).exists(), name
    summary = json.loads((sac_run / "baseline.json").read_text())
    assert summary["timesteps"] == 96 and summary["options"]["hidden"] == [256, 256, 256]
    width = len(ChampionBundle.load(CHAMPION).layout["inputs"])  # --like: the champion's layout
    assert summary["deployed_weights"] == width * 256 + 256 + 2 * (256 * 256 + 256) + 256 * 2 + 2


def test_policy_loader_matches_sb3_predict(sac_run):
    from stable_baselines3 import SAC

    policy = load_rl_policy(sac_run)  # the directory or the file
    assert load_rl_policy(sac_run / "sac_policy.pt").weights == policy.weights
    model = SAC.load(sac_run / "sac_model.zip", device="cpu")
    width = len(ChampionBundle.load(CHAMPION).layout["inputs"])
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs = rng.random(width)
        expected, _ = model.predict(obs, deterministic=True)
        got = policy(obs)
        assert got.dtype == np.float64 and np.array_equal(got, expected)
    policy.reset()
    assert policy.scenario == "indoor" and len(policy.layout["inputs"]) == width and policy.max_time_s == 4.0


def test_policy_drives_an_episode_and_gets_a_table_row(sac_run):
    from toolkit.evaluate import summarise

    res = evaluate_rl_policy(sac_run, trials=2, seed=0, workers=1, max_time_s=3.0)
    assert set(res["row"]) == set(summarise([{"success": False, "collisions": 0, "time_s": 1.0, "area_explored": 0.0,
                                              "fitness": 0.0}]))
    assert res["row"]["episodes"] == 2 and all(e["steps"] == 30 for e in res["episodes"])


def test_layout_mismatch_is_refused(sac_run):
    from sim.layout import make_layout
    from toolkit.rl.policies import check_compatible

    other = make_layout("indoor", lidar_sectors=8).to_dict()
    with pytest.raises(ToolkitError, match="sensor layout"):
        check_compatible(load_rl_policy(sac_run), "indoor", other)
    # same input names, other meaning: another LIDAR full scale, or proximity instead of range
    policy = load_rl_policy(sac_run)
    for key, value in (("lidar_range_m", 4.0), ("lidar_encoding", "proximity")):
        with pytest.raises(ToolkitError, match=f"trained with LIDAR {key}"):
            check_compatible(policy, "indoor", {**policy.layout, key: value})
    check_compatible(policy, "indoor", dict(policy.layout))


class _Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_loader_refuses_foreign_files(tmp_path, capsys):
    evil = tmp_path / "evil.pt"
    torch.save({"format": "rover-toolkit-rl-policy", "payload": _Evil()}, evil)
    with pytest.raises(ToolkitError, match="refused"):
        load_rl_policy(evil)
    assert "this must never run" not in capsys.readouterr().out
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ToolkitError, match="not an RL policy file"):
        load_rl_policy(other)
    with pytest.raises(ToolkitError, match="no such"):
        load_rl_policy(tmp_path / "missing.pt")


def test_add_rl_row_puts_sac_next_to_the_champion(sac_run):
    from toolkit.evaluate import evaluate_champion
    from toolkit.rl.policies import add_rl_row

    report = evaluate_champion(CHAMPION, trials=2, seed=0, workers=1, max_time_s=3.0, baselines=("heuristic",))
    row = add_rl_row(report, "sac", sac_run / "sac_policy.pt")
    assert list(report.rows) == ["champion", "heuristic", "sac"] and row["episodes"] == 2
    assert all("sac" in t and t["sac"]["steps"] == 30 for t in report.trials)
    lines = report.table().splitlines()
    legend = next(i for i, line in enumerate(lines) if line.startswith("success: rate"))
    assert legend == 5 and lines[legend - 1].startswith("SAC MLP 256 x 256 x 256")  # rows, then the legend
    assert lines[-1].startswith("SAC MLP 256 x 256 x 256")  # and the failure table's rows below it
    with pytest.raises(ToolkitError, match="already has a row"):
        add_rl_row(report, "sac", sac_run / "sac_policy.pt")


def test_eval_cli_sac_row(sac_run, tmp_path, capsys, monkeypatch):
    from toolkit.cli import main
    from toolkit.rl import policies

    loads = []
    real_load = policies.load_rl_policy
    monkeypatch.setattr(policies, "load_rl_policy", lambda path: loads.append(path) or real_load(path))
    monkeypatch.setattr(policies, "_POLICY_CACHE", {})
    js = tmp_path / "eval.json"
    assert main(["eval", str(CHAMPION), "--trials", "2", "--seed", "0", "--workers", "1", "--max-time", "3",
                 "--baselines", "heuristic", "--sac", str(sac_run), "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "SAC MLP 256 x 256 x 256" in out and "NEAT champion" in out
    data = json.loads(js.read_text())
    assert data["controllers"] == ["champion", "heuristic", "sac"]
    assert data["row_titles"]["sac"] == "SAC MLP 256 x 256 x 256"
    assert [e["sac"]["steps"] for e in data["episodes"]] == [30, 30]
    assert len(loads) == 1  # checked, titled and run from one load of the file
    # a file that is not a policy fails before any episode runs, naming the file
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a zip")
    assert main(["eval", str(CHAMPION), "--trials", "50", "--sac", str(bad)]) == 2
    assert "bad.pt" in capsys.readouterr().err


def test_export_sac_as_float32_c(sac_run, tmp_path, capsys):
    import shutil

    if not shutil.which("gcc"):
        pytest.skip("no gcc")
    from toolkit.cli import main

    assert main(["baseline", "export", str(sac_run), "--out", str(tmp_path / "c"), "--check", "20"]) == 0
    out = capsys.readouterr().out
    manifest = json.loads((tmp_path / "c" / "controller.manifest.json").read_text())
    assert manifest["weights"] == load_rl_policy(sac_run).weights and manifest["numeric"] == "float32"
    assert manifest["check"]["max_abs_error_vs_torch"] < 1e-5
    assert manifest["size"]["host_gcc_Os"]["flash"] > 4 * manifest["weights"]  # the weights live in flash
    assert "controller.c" in out and "max abs difference" in out


def test_policy_files_are_recognised(sac_run):
    from toolkit.rl.policies import is_rl_policy_file

    assert is_rl_policy_file(sac_run) and is_rl_policy_file(sac_run / "sac_policy.pt")
    assert not is_rl_policy_file(CHAMPION) and not is_rl_policy_file(sac_run / "missing.pt")
