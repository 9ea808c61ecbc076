"""`toolkit eval`'s progress bar changes nothing but stderr; the plot names the user's seed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from toolkit.evaluate import evaluate_champion, plot_trajectories

CHAMPION = Path(__file__).parents[2] / "champions" / "indoor.pkl"
pytestmark = pytest.mark.skipif(not CHAMPION.exists(), reason="no shipped indoor champion")


@pytest.mark.parametrize("workers,engine", [(1, "batch"), (2, "batch"), (1, "reference"), (2, "reference")])
def test_progress_bar_gives_the_same_report(workers: int, engine: str, capsys: pytest.CaptureFixture[str]) -> None:
    kw: dict[str, Any] = {"trials": 3, "seed": 1000, "workers": workers, "max_time_s": 2.0, "keep_trajectories": 1,
                          "engine": engine}
    plain = evaluate_champion(CHAMPION, **kw)
    capsys.readouterr()
    shown = evaluate_champion(CHAMPION, progress=True, **kw)
    assert "eval indoor" in capsys.readouterr().err
    assert shown.trials == plain.trials and shown.rows == plain.rows


def test_plot_title_names_the_user_seed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes

    report = evaluate_champion(CHAMPION, trials=1, seed=1000, workers=1, max_time_s=2.0, keep_trajectories=1)
    titles: list[str] = []
    original = matplotlib.axes.Axes.set_title
    monkeypatch.setattr(matplotlib.axes.Axes, "set_title",
                        lambda self, label, *a, **k: (titles.append(label), original(self, label, *a, **k))[1])
    plot_trajectories(report, tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 0
    assert "--maps report --seed 1000" in titles[0] and f"map seed {report.seeds[0]}" in titles[0]
    assert "report map 1 of 1" in titles[0]
