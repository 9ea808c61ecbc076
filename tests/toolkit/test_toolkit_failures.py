"""The failure taxonomy puts every failed episode in exactly one class, from the record alone."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.failures import CLASSES, classify, report_taxonomy, taxonomy

ROOT = Path(__file__).resolve().parents[2]


def ep(success: bool = False, time_s: float = 300.0, targets: int = 0, n: int = 5, stagnation: float = 0.0) -> dict:
    return {"success": success, "time_s": time_s, "targets_visited": targets, "num_targets": n,
            "terms": {"stagnation": stagnation}}


def test_each_failure_has_its_class() -> None:
    assert classify(ep(True, 200.0, 5), 5, 300.0, 0.1) is None
    assert classify(ep(time_s=41.2, targets=2, stagnation=-100.0), 5, 300.0, 0.1) == "stuck"
    assert classify(ep(time_s=41.2, targets=2), 5, 300.0, 0.1) == "crashed"
    # the last step ends at the limit up to float rounding (sim_time is a sum of control periods)
    assert classify(ep(time_s=300.00000000000006, targets=5), 5, 300.0, 0.1) == "no_return"
    assert classify(ep(time_s=299.96, targets=5), 5, 300.0, 0.1) == "no_return"
    assert classify(ep(targets=3), 5, 300.0, 0.1) == "partial"
    assert classify(ep(targets=0), 5, 300.0, 0.1) == "nothing"


def test_rescue_needs_three_survivors_and_no_return() -> None:
    """The success bar comes from the registry: rescue's 3 of 4, and it does not need the way home."""
    counts = taxonomy([ep(targets=2, n=4, time_s=1200.0), ep(targets=0, n=4, time_s=1200.0),
                       ep(True, 700.0, 3, 4)], "rescue", 1200.0, 0.1)
    assert counts == {"stuck": 0, "crashed": 0, "no_return": 0, "partial": 1, "nothing": 1}


@pytest.mark.parametrize("name", ["indoor", "rescue", "inspection"])
def test_shipped_eval_failures_add_up(name: str) -> None:
    """Over a real eval JSON, the classes count exactly the failed episodes of every row."""
    report = json.loads((ROOT / "champions" / f"{name}-eval.json").read_text())
    per_row = report_taxonomy(report)
    for row, counts in per_row.items():
        assert set(counts) == set(CLASSES)
        r = report["rows"][row]
        assert sum(counts.values()) == r["episodes"] - r["successes"]


def test_command_line_prints_tables_and_refuses_junk(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "toolkit.failures", str(ROOT / "champions" / "indoor-eval.json")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "all targets, not back" in out.stdout and "NEAT champion" in out.stdout
    junk = tmp_path / "junk.json"
    junk.write_text('{"scenario": "indoor"}')
    out = subprocess.run([sys.executable, "-m", "toolkit.failures", str(junk)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
