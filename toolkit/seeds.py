"""Episode seeds of a run: the seed spaces (training, validation, screening, report) and the global-RNG pin.

Their own module because evolution, evaluation, lockstep, Dask and `toolkit eval` all need them and
none of those should import another to get them (it closed an import circle through the evaluators).

The seed spaces (issue 23, "seeds that cannot leak") are declared once, in `SEED_SPACES`:

    training    [0, 2**30)            `training_seeds(run seed, generation)`: new maps each generation;
                                      the RL baselines' training maps too (`toolkit.rl.envs`)
    validation  [0, 2**30)            `validation_seeds(run seed)`: fixed maps that pick a run's champion
    report      [2**30, 2**31)        `report_seeds(S)` = `toolkit eval --maps report --seed S` (default)
    screening   [2**31, 2**31+2**30)  `screening_seeds(S)` = `toolkit eval --maps screening --seed S`:
                                      the maps that choose *between* runs, candidates, heuristics

Every derivation reduces its draw modulo its space's size and adds the space's start, so a
training, screening and report map can never coincide, whatever the seeds: disjoint by
construction, not by chance. Validation shares the training range (its own SeedSequence tag): its
seeds were fixed before the spaces were split, and moving them would change every recorded run
and champion; both are choices made inside one run, on maps that are not reported.

Map seeds that a user names directly (bench/screen_heuristics.py `--start`) go through
`check_seeds`, which refuses a report map where a training, validation or screening map is asked
for. Report blocks that already took part in choosing something are listed in
`SPENT_REPORT_BLOCKS`; `toolkit eval` warns when it reports on one.
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from toolkit.errors import ToolkitError


@dataclass(frozen=True)
class SeedSpace:
    """A half-open range of env (map) seeds reserved for one use."""

    name: str
    start: int
    stop: int
    use: str

    @property
    def size(self) -> int:
        return self.stop - self.start

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, (int, np.integer)) and self.start <= int(seed) < self.stop

    def describe(self) -> str:
        """The range as people write it (`[2**30, 2**31)`), for messages and docs."""
        return f"[{_power(self.start)}, {_power(self.stop)})"


def _power(n: int) -> str:
    if n == 0:
        return "0"
    parts = [f"2**{b}" for b in range(n.bit_length() - 1, -1, -1) if n >> b & 1]
    return "+".join(parts) if len(parts) <= 2 else str(n)


TRAINING = SeedSpace("training", 0, 2**30, "training maps (new every generation) and RL training maps")
VALIDATION = SeedSpace("validation", 0, 2**30, "a run's fixed validation maps (pick its champion; "
                                               "the training range, recorded runs depend on it)")
REPORT = SeedSpace("report", 2**30, 2**31, "the maps `toolkit eval` reports on (default --maps report)")
SCREENING = SeedSpace("screening", 2**31, 2**31 + 2**30,
                      "maps that choose between runs, candidates and heuristics (toolkit eval --maps screening)")
SEED_SPACES: dict[str, SeedSpace] = {s.name: s for s in (TRAINING, VALIDATION, SCREENING, REPORT)}
MAP_BLOCKS = ("report", "screening")  # `toolkit eval --maps` choices: the blocks `--seed S` picks from

# Report blocks (`toolkit eval --maps report --seed S`) whose maps already took part in choosing
# something: numbers measured on them are not held-out. Why each is spent, for the warning.
SPENT_REPORT_BLOCKS: dict[int, str] = {
    1000: "it took part in choosing the shipped champions (champions/*.md)",
    7: "the shipped rescue and inspection champions were screened on it (champions/rescue.md, inspection.md)",
}

# the old names: every map seed below HELDOUT_SEED_BASE is training-side
SEED_SPACE = TRAINING.size
HELDOUT_SEED_BASE = REPORT.start
_TRAIN_TAG = 0x7E57  # domain separators for the seed derivations
_EVAL_TAG = 0xE7A1
_VALIDATION_TAG = 0x5A1D
_SCREEN_TAG = 0x5C2E


def _derive(space: SeedSpace, key: list[int], count: int) -> list[int]:
    state = np.random.SeedSequence(key).generate_state(count, np.uint64)
    return [space.start + int(s % space.size) for s in state]


def training_seeds(run_seed: int, generation: int, episodes: int) -> list[int]:
    """Episode seeds of one generation: fixed by (run seed, generation), new maps every generation.

    Every genome of a generation sees the same maps (a fair comparison inside the generation), and
    the maps change between generations (no champion that has only memorised one floor plan).
    """
    return _derive(TRAINING, [_TRAIN_TAG, int(run_seed), int(generation)], episodes)


def validation_seeds(run_seed: int, episodes: int) -> list[int]:
    """Fixed maps on which each generation's best genomes are re-scored to pick the champion.

    Training maps change every generation, so a genome's training fitness partly measures how kind
    that generation's maps were; scoring the candidates on the same fixed maps compares them fairly.
    These are training-side seeds (below `HELDOUT_SEED_BASE`): `toolkit eval` never sees them.
    """
    return _derive(VALIDATION, [_VALIDATION_TAG, int(run_seed)], episodes)


def report_seeds(seed: int, trials: int) -> list[int]:
    """The report maps of `toolkit eval --seed S` (block S): a range no other derivation reaches.

    Unchanged since the first `toolkit eval`: a block gives the same maps as it always has, so the
    team lead's unseen blocks and every recorded eval JSON stay comparable.
    """
    return _derive(REPORT, [_EVAL_TAG, int(seed)], trials)


heldout_seeds = report_seeds  # the old name (eval JSONs call the list "heldout_seeds")


def screening_seeds(seed: int, trials: int) -> list[int]:
    """The screening maps of block `seed`: for choosing, so that report maps stay unseen by choices."""
    return _derive(SCREENING, [_SCREEN_TAG, int(seed)], trials)


def map_seeds(maps: str, seed: int, trials: int) -> list[int]:
    """`toolkit eval --maps MAPS --seed S`: the block's map seeds, `trials` of them."""
    if maps == "report":
        return report_seeds(seed, trials)
    if maps == "screening":
        return screening_seeds(seed, trials)
    raise ToolkitError(f"--maps: unknown {maps!r} (choose from {', '.join(MAP_BLOCKS)})")


def spent_warning(maps: str, seed: int) -> str | None:
    """The warning for reporting on a spent report block (None if the block is unspent)."""
    why = SPENT_REPORT_BLOCKS.get(int(seed)) if maps == "report" else None
    if why is None:
        return None
    return (f"warning: report block --seed {seed} is spent for choosing: {why}, so its figures are not "
            "held-out; report on an unused block and choose on --maps screening")


def check_seeds(seeds: Iterable[int], space: str, what: str) -> list[int]:
    """`seeds` as ints, refused unless every one lies in `space` (a name of `SEED_SPACES`).

    Why: a map seed named by hand is the one way a report map could become a training, validation
    or screening map; the refusal names the report range so the user sees what was wrong.
    """
    target = SEED_SPACES[space]
    out = [int(s) for s in seeds]
    for s in out:
        if s in target:
            continue
        if s in REPORT and space != "report":
            raise ToolkitError(f"{what}: seed {s} is a report map seed (report space {REPORT.describe()}); "
                               f"{space} maps must come from {target.describe()}, report maps are only for "
                               "toolkit eval --maps report")
        raise ToolkitError(f"{what}: seed {s} is not a {space} map seed ({space} space {target.describe()})")
    return out


def seed_globals(seed: int) -> None:
    """Seed the global RNGs before an episode so even a simulator that used them stays pure."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
