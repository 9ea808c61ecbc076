"""Progress bar and per-episode CSV log for SB3 training runs (imports stable-baselines3)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from toolkit.rl.envs import EpisodeLog

EPISODE_FIELDS = ["episode", "seed", "steps", "timesteps", "fitness", "success", "collisions", "targets_visited",
                  "area_explored", "ended"]


class ProgressAndEpisodes(BaseCallback):
    """tqdm bar over env steps (postfix: mean fitness of the last 10 episodes) + DIR/episodes.csv."""

    def __init__(self, total: int, log: EpisodeLog, csv_path: Path, progress: bool = True, desc: str = "train") -> None:
        super().__init__()
        self.total = int(total)
        self.log = log
        self.csv_path = Path(csv_path)
        self.progress = progress
        self.desc = desc
        self._bar: Any = None
        self._file: Any = None
        self._writer: Any = None
        self._last = 0

    def _on_training_start(self) -> None:
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.csv_path, "w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=EPISODE_FIELDS)
        self._writer.writeheader()
        if self.progress:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=self.desc, unit="step", dynamic_ncols=True, smoothing=0.05)

    def _drain(self) -> None:
        rows = self.log.rows[self.log.written:]
        if not rows:
            return
        for r in rows:
            self._writer.writerow({**r, "timesteps": self.num_timesteps})
        self._file.flush()
        self.log.written = len(self.log.rows)
        if self._bar is not None:
            recent = self.log.rows[-10:]
            self._bar.set_postfix(episodes=len(self.log.rows),
                                  fitness=f"{sum(r['fitness'] for r in recent) / len(recent):.0f}",
                                  success=f"{sum(r['success'] for r in recent)}/{len(recent)}")

    def _on_step(self) -> bool:
        if self.log.written < len(self.log.rows):
            self._drain()
        if self._bar is not None and self.num_timesteps - self._last >= 256:
            self._bar.update(min(self.num_timesteps, self.total) - self._last)
            self._last = min(self.num_timesteps, self.total)
        return True

    def _on_training_end(self) -> None:
        self._drain()
        if self._bar is not None:
            self._bar.update(max(0, min(self.num_timesteps, self.total) - self._last))
            self._bar.close()
        if self._file is not None:
            self._file.close()
