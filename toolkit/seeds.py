"""Episode seeds of a run: training, validation and held-out maps, and the global-RNG pin.

Their own module because evolution, evaluation, lockstep, Dask and `toolkit eval` all need them and
none of those should import another to get them (it closed an import circle through the evaluators).

Seeds: training episodes for generation g use seeds derived from (run seed, g) in
`[0, HELDOUT_SEED_BASE)`; held-out evaluation (`toolkit eval`) uses `[HELDOUT_SEED_BASE, 2**31)`.
The ranges are disjoint by construction, so an eval layout is never a layout a champion trained on.
"""

from __future__ import annotations

import random

import numpy as np

SEED_SPACE = 2**30
HELDOUT_SEED_BASE = 2**30  # eval seeds live in [2**30, 2**31)
_TRAIN_TAG = 0x7E57  # domain separators for the seed derivations
_EVAL_TAG = 0xE7A1
_VALIDATION_TAG = 0x5A1D


def training_seeds(run_seed: int, generation: int, episodes: int) -> list[int]:
    """Episode seeds of one generation: fixed by (run seed, generation), new maps every generation.

    Every genome of a generation sees the same maps (a fair comparison inside the generation), and
    the maps change between generations (no champion that has only memorised one floor plan).
    """
    state = np.random.SeedSequence([_TRAIN_TAG, int(run_seed), int(generation)]).generate_state(episodes, np.uint64)
    return [int(s % SEED_SPACE) for s in state]


def validation_seeds(run_seed: int, episodes: int) -> list[int]:
    """Fixed maps on which each generation's best genomes are re-scored to pick the champion.

    Training maps change every generation, so a genome's training fitness partly measures how kind
    that generation's maps were; scoring the candidates on the same fixed maps compares them fairly.
    These are training-side seeds (below `HELDOUT_SEED_BASE`): `toolkit eval` never sees them.
    """
    state = np.random.SeedSequence([_VALIDATION_TAG, int(run_seed)]).generate_state(episodes, np.uint64)
    return [int(s % SEED_SPACE) for s in state]


def heldout_seeds(seed: int, trials: int) -> list[int]:
    """Seeds for `toolkit eval`: a range that `training_seeds` never produces."""
    state = np.random.SeedSequence([_EVAL_TAG, int(seed)]).generate_state(trials, np.uint64)
    return [HELDOUT_SEED_BASE + int(s % SEED_SPACE) for s in state]


def seed_globals(seed: int) -> None:
    """Seed the global RNGs before an episode so even a simulator that used them stays pure."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
