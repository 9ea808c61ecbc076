"""Shared fixtures for the toolkit tests: real neat-python genomes under the shipped indoor config."""

from __future__ import annotations

import neat
import pytest

from toolkit.neat_config import render_config


@pytest.fixture(scope="session")
def default_layout() -> dict:
    from sim.layout import make_layout

    return make_layout("indoor").to_dict()


@pytest.fixture(scope="session")
def indoor_text(default_layout: dict) -> str:
    return render_config("indoor", num_inputs=len(default_layout["inputs"]), pop_size=6)


@pytest.fixture()
def population(indoor_text: str) -> neat.Population:
    from toolkit.neat_config import config_from_text

    return neat.Population(config_from_text(indoor_text), seed=11)


# A tiny evolution shared by the evolve and eval tests: 6 genomes, 2 episodes of 10 simulated seconds.
TINY = dict(pop=6, episodes=2, max_time_s=10.0, seed=3, progress=False)


@pytest.fixture(scope="session")
def tiny() -> dict:
    return dict(TINY)


@pytest.fixture(scope="session")
def serial_run(tmp_path_factory, tiny: dict):
    from toolkit.evolve import EvolveOptions, run_evolution

    out = tmp_path_factory.mktemp("evolve") / "w1"
    run_evolution(EvolveOptions(out=out, generations=3, workers=1, **tiny))
    return out
