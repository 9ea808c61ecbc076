"""Novelty search for `toolkit evolve --novelty` (Lehman & Stanley): reward being different.

Behaviour descriptor of a genome: for each of the generation's episodes, the final displacement
from the start (x and y, divided by the map's width and height) and the fraction of reachable
cells explored, concatenated (`toolkit.features.episode_descriptor`). All genomes of a generation
run on the same maps, so their descriptors are comparable.

Novelty of a genome = mean Euclidean distance to its k nearest neighbours among the other genomes
of the generation and the archive. After scoring, the `add_per_generation` most novel descriptors
of the generation (ties: lower genome key) join the archive (at most `max_size`, oldest dropped).

Fitness given to neat-python = (1 - w) * objective' + w * novelty', where ' is min-max scaling over
the generation to [0, 1] and w = `--novelty-weight` (1.0 = pure novelty search). The champion is
still chosen on the objective (the shaped reward, minus exploration under `--no-exploration`),
never on novelty. Everything runs in the parent process on numbers that are pure functions of
(genome, seeds), so the run stays deterministic for any `--workers`; the archive rides in the
checkpoint's run metadata so `--resume` continues it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def knn_novelty(descriptors: np.ndarray, archive: np.ndarray, k: int) -> np.ndarray:
    """Mean distance of each row of `descriptors` to its k nearest others (rows and archive, self excluded)."""
    n = len(descriptors)
    pool = np.vstack([descriptors, archive]) if len(archive) else descriptors
    d = np.sqrt(((descriptors[:, None, :] - pool[None, :, :]) ** 2).sum(axis=2))
    d[np.arange(n), np.arange(n)] = np.inf  # not your own neighbour
    kk = max(1, min(k, pool.shape[0] - 1))
    if pool.shape[0] <= 1:
        return np.zeros(n)
    nearest = np.sort(d, axis=1)[:, :kk]
    return nearest.mean(axis=1)


def _scale(x: np.ndarray) -> np.ndarray:
    lo, hi = float(np.min(x)), float(np.max(x))
    return np.zeros_like(x) if hi - lo <= 0 else (x - lo) / (hi - lo)


class NoveltySearch:
    """k-nearest novelty with an archive; `state` is a plain dict kept in the run metadata."""

    def __init__(self, weight: float = 1.0, k: int = 15, add_per_generation: int = 2, max_size: int = 500,
                 state: dict[str, Any] | None = None) -> None:
        self.weight = float(weight)
        self.k = int(k)
        self.add_per_generation = int(add_per_generation)
        self.max_size = int(max_size)
        self.state = state if state is not None else {}
        self.state.setdefault("archive", [])

    @property
    def archive(self) -> np.ndarray:
        a = self.state["archive"]
        return np.asarray(a, dtype=np.float64) if a else np.zeros((0, 0))

    def assign(self, keys: Sequence[int], objectives: Sequence[float], descriptors: Sequence[Sequence[float]]
               ) -> tuple[list[float], list[float]]:
        """(fitness for neat, novelty) per genome, in order; updates the archive."""
        desc = np.asarray(descriptors, dtype=np.float64)
        arch = self.archive
        if arch.size and arch.shape[1] != desc.shape[1]:
            arch = np.zeros((0, desc.shape[1]))
        nov = knn_novelty(desc, arch.reshape(-1, desc.shape[1]), self.k)
        obj = np.asarray(objectives, dtype=np.float64)
        fitness = (1.0 - self.weight) * _scale(obj) + self.weight * _scale(nov)
        order = sorted(range(len(keys)), key=lambda i: (-nov[i], keys[i]))[: self.add_per_generation]
        archive = list(self.state["archive"]) + [[float(x) for x in desc[i]] for i in order]
        self.state["archive"] = archive[-self.max_size:]
        return [float(f) for f in fitness], [float(v) for v in nov]
