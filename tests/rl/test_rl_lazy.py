"""The core never imports torch; without the extra the RL commands fail with one actionable line."""

from __future__ import annotations

import subprocess
import sys

import pytest

from toolkit.errors import ToolkitError


def test_cli_and_non_rl_modules_do_not_import_torch():
    code = (
        "import sys, toolkit.cli, toolkit.rl, toolkit.rl.envs, toolkit.commands.finetune, toolkit.commands.baseline\n"
        "toolkit.cli.build_parser()\n"
        "bad = [m for m in ('torch', 'stable_baselines3') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_cli_lists_the_rl_commands():
    from toolkit.cli import COMMANDS

    names = [c[0] for c in COMMANDS]
    assert "finetune" in names and "baseline" in names


def test_missing_torch_is_one_clear_line(monkeypatch, capsys):
    from toolkit.cli import main
    from toolkit.rl import INSTALL_HINT, require_rl

    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` now raises ImportError
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ToolkitError, match="not installed"):
        require_rl()
    assert main(["finetune", "champions/indoor.pkl", "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and INSTALL_HINT in err and "download.pytorch.org/whl/cpu" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["finetune", "champions/indoor.pkl", "--out", "{tmp}/f", "--steps", "0"], "--steps must be at least 1, got 0"),
        (["finetune", "champions/indoor.pkl", "--out", "{tmp}/f", "--vf-lr", "0"], "--vf-lr must be positive"),
        (["finetune", "champions/indoor.pkl", "--out", "{tmp}/f", "--max-time", "-1"], "--max-time must be positive"),
        (["baseline", "sac", "--out", "{tmp}/s", "--learning-starts", "-1"], "--learning-starts must be non-negative"),
        (["baseline", "sac", "--out", "{tmp}/s", "--batch-size", "0"], "--batch-size must be at least 1"),
    ],
)
def test_rl_options_are_checked_by_name(argv, message, tmp_path, capsys):
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from toolkit.cli import main

    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before anything is written
