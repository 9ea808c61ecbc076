"""Shared fixtures for the SITL tests: a real champion bundle, compiled by the real genome compiler.

The shipped champion (champions/*.pkl) is used when present; otherwise a deterministic one is bred
here from neat-python itself (a seeded population, mutated), saved through toolkit.bundle, so the
tests always exercise the same loader, compiler and firmware path a user's champion takes.
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _bred_champion(
    path: Path,
    feed_forward: bool = True,
    seed: int = 8,
    lidar_sectors: int | None = 16,
    goal_mode: str = "beacons",
    lidar_range_m: float | None = None,
    lidar_encoding: str = "range",
    scenario: str = "indoor",
    tilt: bool | None = None,
    num_targets: int | None = None,
    wired_inputs: tuple[str, ...] = (),
    pooled_beacons: bool = False,
) -> Path:
    """A mutated seed genome saved as a bundle of `scenario` (its default layout options unless given).

    `wired_inputs` pins an enabled connection from each named input to both outputs (weights +-2):
    whatever the mutations did, those inputs then move the command, so an input the firmware
    decoded wrongly cannot go unnoticed in a bit-for-bit comparison.
    """
    import neat

    from sim.layout import make_layout
    from toolkit.bundle import ChampionBundle
    from toolkit.neat_config import config_from_text, render_config

    layout = make_layout(scenario, lidar_sectors=lidar_sectors, goal_mode=goal_mode, tilt=tilt,
                         num_targets=num_targets, lidar_range_m=lidar_range_m,
                         lidar_encoding=lidar_encoding, pooled_beacons=pooled_beacons).to_dict()
    text = render_config(scenario, num_inputs=len(layout["inputs"]), pop_size=4)
    if not feed_forward:
        text = re.sub(r"(?m)^feed_forward\s*=.*$", "feed_forward = False", text)
    config = config_from_text(text)
    pop = neat.Population(config, seed=seed)
    genome = sorted(pop.population.values(), key=lambda g: g.key)[0]
    rng_state = random.getstate()
    random.seed(seed)
    for _ in range(25):
        genome.mutate(config.genome_config)
    gc = config.genome_config
    names = [spec["name"] for spec in layout["inputs"]]
    for name in wired_inputs:
        for out_key, weight in zip(gc.output_keys[:2], (2.0, -2.0), strict=True):
            key = (-(names.index(name) + 1), out_key)  # neat-python input keys are -1, -2, ...
            if key not in genome.connections:
                innovation = gc.innovation_tracker.get_innovation_number(key[0], key[1], "add_connection")
                genome.connections[key] = genome.create_connection(gc, key[0], key[1], innovation)
            genome.connections[key].weight = weight
            genome.connections[key].enabled = True
    random.setstate(rng_state)
    ChampionBundle(genome, text, layout, scenario, seed, 0.0, feed_forward=feed_forward).save(path)
    return path


@pytest.fixture(scope="session")
def champion_path(tmp_path_factory) -> Path:
    shipped = sorted((REPO / "champions").glob("*.pkl"))
    if shipped:
        return shipped[0]
    return _bred_champion(tmp_path_factory.mktemp("champion") / "champion.pkl")


@pytest.fixture(scope="session")
def recurrent_champion_path(tmp_path_factory) -> Path:
    return _bred_champion(
        tmp_path_factory.mktemp("champion_rnn") / "champion.pkl", feed_forward=False, seed=3
    )


@pytest.fixture(scope="session")
def full_lidar_champion_path(tmp_path_factory) -> Path:
    """A champion over all 720 lidar rays: many LIDAR frames / OBSTACLE_DISTANCE messages per step."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_720") / "champion.pkl", seed=2, lidar_sectors=None
    )


@pytest.fixture(scope="session")
def vector_champion_path(tmp_path_factory) -> Path:
    """A champion of the goal-vector layout (GOAL_VECTOR frame, NAMED_VALUE_FLOAT GOAL_DX/DY)."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_vec") / "champion.pkl", seed=8, goal_mode="vector"
    )


@pytest.fixture(scope="session")
def short_range_champion_path(tmp_path_factory) -> Path:
    """A champion of a 4 m LIDAR layout (`--lidar-range 4`): the wire's full scale follows the layout."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_4m") / "champion.pkl", seed=5, lidar_range_m=4.0
    )


@pytest.fixture(scope="session")
def proximity_champion_path(tmp_path_factory) -> Path:
    """A champion of a proximity layout (`--lidar-encoding proximity`, 4 m): the firmware turns the
    wire's distances into 1 - d/R."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_prox") / "champion.pkl", seed=6, lidar_range_m=4.0,
        lidar_encoding="proximity",
    )


@pytest.fixture(scope="session")
def breed_champion() -> Callable[..., Path]:
    """`_bred_champion` itself, for a test that needs a layout of its own (`from conftest import`
    would be ambiguous: every test directory has a conftest)."""
    return _bred_champion


@pytest.fixture(scope="session")
def tilt_vector_champion_path(tmp_path_factory) -> Path:
    """An inspection champion of a small tilt layout (4 sectors, goal vector): TILT frame on CAN,
    ATTITUDE.pitch/roll on MAVLink, the tilt inputs wired to both outputs."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_tilt_vec") / "champion.pkl", seed=4, lidar_sectors=4,
        goal_mode="vector", scenario="inspection", wired_inputs=("tilt_pitch", "tilt_roll"),
    )


@pytest.fixture(scope="session")
def pooled_beacons_champion_path(tmp_path_factory) -> Path:
    """A rescue champion of a pooled-beacon proximity layout (`--pooled-beacons`): one beacon pair on
    the wire, as for a one-target beacon layout, the pair and the tilt inputs wired to both outputs."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_pooled") / "champion.pkl", seed=9, scenario="rescue",
        lidar_range_m=3.0, lidar_encoding="proximity", pooled_beacons=True,
        wired_inputs=("beacon_left", "beacon_right", "tilt_pitch", "tilt_roll"),
    )


@pytest.fixture(scope="session")
def tilt_beacons_champion_path(tmp_path_factory) -> Path:
    """A rescue champion of the field default layout (16 sectors, 4 survivor beacons, tilt)."""
    return _bred_champion(
        tmp_path_factory.mktemp("champion_tilt_bcn") / "champion.pkl", seed=7, scenario="rescue",
        wired_inputs=("tilt_pitch", "tilt_roll"),
    )


@pytest.fixture(scope="session")
def build_root() -> Path:
    """The repository's firmware build cache (build/hil, git-ignored), shared by xdist workers:
    builds are keyed by the hash of every input and land atomically, so a cached build is exactly
    what a fresh one would be."""
    from hil.build import DEFAULT_BUILD_ROOT

    return DEFAULT_BUILD_ROOT


@pytest.fixture(scope="session")
def controller(champion_path):
    from toolkit.controllers import controller_from_source

    return controller_from_source(champion_path)
