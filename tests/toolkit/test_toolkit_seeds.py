"""The seed spaces (issue 23): training, validation, screening and report maps cannot leak into each other."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit import seeds as S
from toolkit.errors import ToolkitError

ROOT = Path(__file__).parents[2]
CHAMPION = ROOT / "champions" / "indoor.pkl"


def test_the_spaces_are_disjoint_ranges_and_every_derivation_stays_in_its_own() -> None:
    # by construction: the ranges themselves do not overlap (validation shares training's range,
    # both are a run's own choices; see toolkit.seeds)
    sides = {"training-side": S.TRAINING, "screening": S.SCREENING, "report": S.REPORT}
    for (_, a), (_, b) in itertools.combinations(sides.items(), 2):
        assert a.stop <= b.start or b.stop <= a.start, (a, b)
    assert (S.VALIDATION.start, S.VALIDATION.stop) == (S.TRAINING.start, S.TRAINING.stop)
    assert set(S.SEED_SPACES) == {"training", "validation", "screening", "report"}
    # every derivation's output lies in its space, over many keys
    train = [s for run in range(5) for g in range(100) for s in S.training_seeds(run, g, 5)]
    valid = [s for run in range(300) for s in S.validation_seeds(run, 10)]
    report = [s for b in range(300) for s in S.report_seeds(b, 10)]
    screen = [s for b in range(300) for s in S.screening_seeds(b, 10)]
    assert all(s in S.TRAINING for s in train) and all(s in S.VALIDATION for s in valid)
    assert all(s in S.REPORT for s in report) and all(s in S.SCREENING for s in screen)
    assert not (set(train) | set(valid)) & set(report) and not set(screen) & (set(train) | set(report))
    assert max(train + valid) < S.HELDOUT_SEED_BASE <= min(report) <= max(report) < min(screen)
    # the extreme draws reduce into the range too (the derivation is start + draw % size)
    assert S.SCREENING.start + (2**64 - 1) % S.SCREENING.size in S.SCREENING
    assert S.map_seeds("report", 3, 4) == S.report_seeds(3, 4)
    assert S.map_seeds("screening", 3, 4) == S.screening_seeds(3, 4) != S.report_seeds(3, 4)


def test_report_and_training_seeds_are_what_they_always_were() -> None:
    # pinned before the seed spaces were split: the team lead's report blocks and recorded runs
    assert S.heldout_seeds(1000, 5) == S.report_seeds(1000, 5) == [
        1327371940, 1849312512, 1668634815, 1485042057, 1718326001]
    assert S.heldout_seeds(0, 3) == [1336969176, 2075662108, 1482158031]
    assert S.training_seeds(1, 0, 3) == [989491084, 700795799, 798165141]
    assert S.validation_seeds(1, 3) == [980747926, 639852434, 882012145]
    assert (S.HELDOUT_SEED_BASE, S.SEED_SPACE) == (2**30, 2**30)


def test_a_report_seed_is_refused_where_another_space_is_asked_for() -> None:
    report_map = S.report_seeds(1000, 1)[0]
    for space in ("training", "validation", "screening"):
        with pytest.raises(ToolkitError, match=f"seed {report_map} is a report map seed.*{space} maps must come"):
            S.check_seeds([report_map], space, "--start")
    with pytest.raises(ToolkitError, match="is not a screening map seed"):
        S.check_seeds([5], "screening", "--start")
    assert S.check_seeds(S.screening_seeds(0, 3), "screening", "x") == S.screening_seeds(0, 3)
    assert S.check_seeds([report_map], "report", "x") == [report_map]


def test_spent_report_blocks_warn_and_screening_blocks_never() -> None:
    assert {1000, 7} <= set(S.SPENT_REPORT_BLOCKS)
    assert "spent for choosing" in (S.spent_warning("report", 1000) or "")
    assert S.spent_warning("screening", 1000) is None and S.spent_warning("report", 1001) is None


def test_screen_heuristics_refuses_a_report_seed_with_one_line_and_exit_2() -> None:
    start = str(S.report_seeds(1000, 1)[0])
    proc = subprocess.run([sys.executable, "bench/screen_heuristics.py", "indoor", "--n", "2", "--start", start],
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "is a report map seed" in lines[0] and not proc.stdout


@pytest.mark.skipif(not CHAMPION.exists(), reason="no shipped indoor champion")
def test_eval_records_the_maps_and_warns_on_a_spent_block(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from toolkit.cli import main

    js = tmp_path / "e.json"
    base = ["eval", str(CHAMPION), "--trials", "2", "--workers", "1", "--max-time", "2", "--baselines", "none",
            "--no-progress", "--json", str(js)]
    assert main([*base, "--maps", "screening", "--seed", "1000"]) == 0
    out = capsys.readouterr()
    data = json.loads(js.read_text())
    assert data["maps"] == "screening" and "spent" not in data and "spent" not in out.err
    assert data["heldout_seeds"] == S.screening_seeds(1000, 2)
    assert "2 screening maps (--maps screening --seed 1000)" in out.out
    assert main([*base, "--seed", "1000"]) == 0  # --maps report is the default
    out = capsys.readouterr()
    data = json.loads(js.read_text())
    assert data["maps"] == "report" and data["heldout_seeds"] == S.report_seeds(1000, 2)
    assert "spent for choosing" in data["spent"] and "spent for choosing" in out.err
    assert "2 report maps (--maps report --seed 1000)" in out.out


def test_champion_notes_say_which_maps_chose_them() -> None:
    # issue 23: each shipped champion's note names the spent report block and where choices happen now
    for name in ("indoor", "rescue", "inspection"):
        text = (ROOT / "champions" / f"{name}.md").read_text()
        assert "Which maps chose this champion" in text and "spent for choosing" in text, name
        assert "--maps screening" in text and "SPENT_REPORT_BLOCKS" in text, name
