"""`toolkit evolve` / `toolkit eval` command lines: help works, bad input is one clear line and exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main


@pytest.mark.parametrize("command", ["evolve", "eval"])
def test_help(command: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for flag in {"evolve": ["--generations", "--pop", "--seed", "--workers", "--episodes", "--lidar-sectors",
                            "--goal-mode", "--max-time", "--out", "--resume"],
                 "eval": ["--trials", "--seed", "--workers", "--json", "--plot", "--scenario"]}[command]:
        assert flag in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evolve", "--generations", "0", "--out", "{tmp}/run"], "--generations must be at least 1"),
        (["evolve", "--pop", "1", "--out", "{tmp}/run"], "--pop must be at least 2"),
        (["evolve", "--workers", "0", "--out", "{tmp}/run"], "--workers must be at least 1"),
        (["evolve", "--lidar-sectors", "-3", "--out", "{tmp}/run"], "--lidar-sectors must be 0"),
        (["evolve", "--novelty-k", "0", "--out", "{tmp}/run"], "--novelty-k must be at least 1, got 0"),
        (["evolve", "--init-clones", "-1", "--out", "{tmp}/run"], "--init-clones must be non-negative, got -1"),
        (["evolve", "--stagnation-boost", "-2", "--out", "{tmp}/run"], "--stagnation-boost must be 0 (off)"),
        (["evolve", "--max-time", "0", "--out", "{tmp}/run"], "--max-time must be positive, got 0.0"),
        (["evolve", "--generations", "2"], "--out DIR is required"),
        (["evolve", "--resume", "{tmp}/nope", "--generations", "3"], "no such checkpoint"),
        (["eval", "{tmp}/missing.pkl"], "no such file"),
        (["eval", "{tmp}/garbage.pkl"], "not a loadable champion bundle"),
        (["eval", "{tmp}/garbage.pkl", "--trials", "0"], "--trials must be at least 1"),
    ],
)
def test_bad_input_is_a_clear_error(argv: list[str], message: str, tmp_path: Path, capsys) -> None:
    (tmp_path / "garbage.pkl").write_bytes(b"definitely not a pickle")
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_argparse_errors_exit_nonzero(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["evolve", "--goal-mode", "telepathy", "--out", "x"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_console_entry_point_exit_status(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "toolkit.cli", "eval", str(tmp_path / "none.pkl")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"toolkit eval: error: {tmp_path / 'none.pkl'}: no such file"
