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
