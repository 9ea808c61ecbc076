"""Fixtures of the CLI numerics integration tests: the reference genome and a small champion bundle.

Why a bred champion: the tests must exercise the path a user's champion takes (toolkit bundle ->
safe loader -> compiler -> numeric mode -> real target -> simulator) even on a fresh checkout where
`champions/` is empty. It is bred from neat-python itself (a seeded population, mutated) and
saved through toolkit.bundle, like tests/hil/conftest.py does; a shipped champion is used when
there is one.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIPEDAL_DIR = REPO / "tests" / "data" / "reference-genomes" / "bipedal-walker"

# Import the simulator while sys.path is clean (see tests/codegen/conftest.py).
try:
    import sim  # noqa: F401
except ImportError:  # closed-loop checks then report "skipped"
    pass


def bred_champion(path: Path, seed: int = 8, mutations: int = 25) -> Path:
    """A deterministic feed-forward indoor champion (16 lidar sectors, beacons), saved as a bundle."""
    import neat

    from sim.layout import make_layout
    from toolkit.bundle import ChampionBundle
    from toolkit.neat_config import config_from_text, render_config

    layout = make_layout("indoor", lidar_sectors=16, goal_mode="beacons").to_dict()
    text = render_config("indoor", num_inputs=len(layout["inputs"]), pop_size=4)
    config = config_from_text(text)
    pop = neat.Population(config, seed=seed)
    genome = sorted(pop.population.values(), key=lambda g: g.key)[0]
    state = random.getstate()
    random.seed(seed)
    for _ in range(mutations):
        genome.mutate(config.genome_config)
    random.setstate(state)
    ChampionBundle(genome, text, layout, "indoor", seed, 0.0, feed_forward=True).save(path)
    return path


@pytest.fixture(scope="session")
def champion(tmp_path_factory: pytest.TempPathFactory) -> Path:
    shipped = sorted((REPO / "champions").glob("*.pkl"))
    if shipped:
        return shipped[0]
    return bred_champion(tmp_path_factory.mktemp("champion") / "champion.pkl")


@pytest.fixture(scope="session")
def bipedal() -> list[str]:
    """PATH and --config of neat-python's BipedalWalker winner."""
    return [str(BIPEDAL_DIR / "winner-feedforward.pickle"), "--config", str(BIPEDAL_DIR / "config-feedforward")]
