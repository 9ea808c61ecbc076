"""`toolkit evolve --init-from CHAMPION`: transfer starts above a fresh run, and refuses what cannot transfer."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pytest

from toolkit.bundle import ChampionBundle
from toolkit.errors import ToolkitError
from toolkit.evolve import EvolveOptions, run_evolution

T = dict(pop=10, episodes=3, max_time_s=15.0, progress=False, workers=1, validation_episodes=3)
TARGET_SEEDS = (2, 3, 4, 5)


@pytest.fixture(scope="module")
def champion(tmp_path_factory) -> Path:
    """A champion evolved briefly on the indoor scenario (seed 1, 6 generations)."""
    out = tmp_path_factory.mktemp("transfer") / "champ"
    run_evolution(EvolveOptions(out=out, generations=6, seed=1, **T))
    return out / "champion.pkl"


def test_transfer_first_generation_starts_above_a_fresh_run(champion: Path, tmp_path: Path) -> None:
    fresh, transfer = [], []
    quick = {**T, "validation_episodes": 0}  # first-generation training fitness is what is compared
    for seed in TARGET_SEEDS:  # same seed = same first-generation maps for both runs
        a = run_evolution(EvolveOptions(out=tmp_path / f"fresh{seed}", generations=1, seed=seed, **quick))
        b = run_evolution(EvolveOptions(out=tmp_path / f"tr{seed}", generations=1, seed=seed, init_from=champion,
                                        init_clones=5, **quick))
        fresh.append((a.rows[0]["best_fitness"], a.rows[0]["mean_fitness"]))
        transfer.append((b.rows[0]["best_fitness"], b.rows[0]["mean_fitness"]))
    mean = lambda xs, i: sum(x[i] for x in xs) / len(xs)  # noqa: E731
    assert mean(transfer, 0) > mean(fresh, 0)  # first-generation best, averaged over the target seeds
    assert mean(transfer, 1) > mean(fresh, 1)  # and the whole first generation's mean
    print("first generation (best, mean) per target seed: fresh", fresh, "transfer", transfer)


def test_clones_are_the_champion_and_the_rest_are_mutated(champion: Path, tmp_path: Path) -> None:
    import neat

    from toolkit.neat_config import config_from_text, render_config
    from toolkit.transfer import seed_population

    bundle = ChampionBundle.load(champion)
    config = config_from_text(render_config("indoor", num_inputs=29, pop_size=8))
    pop = neat.Population(config, seed=4)
    seed_population(pop, champion, bundle.layout, clones=3, feed_forward=True)
    genomes = [pop.population[k] for k in sorted(pop.population)]

    def weights(g) -> dict:
        return {k: (c.weight, c.enabled) for k, c in g.connections.items()}

    assert all(weights(g) == weights(bundle.genome) for g in genomes[:3])
    assert all(weights(g) != weights(bundle.genome) for g in genomes[3:])
    assert sum(len(s.members) for s in pop.species.species.values()) == 8
    # innovation numbers follow the new run: an initial connection carries this run's number for it
    fresh = neat.Population(config_from_text(render_config("indoor", num_inputs=29, pop_size=8)), seed=4)
    initial = {k: c.innovation for k, c in next(iter(fresh.population.values())).connections.items()}
    for k, c in genomes[0].connections.items():
        if k in initial:
            assert c.innovation == initial[k]


def test_transfer_across_scenarios_matches_inputs_by_name(champion: Path, tmp_path: Path) -> None:
    # inspection's layout has every indoor input (plus tilt): the champion transfers
    # (its LIDAR inputs are fractions of 10 m, inspection's of 20 m: allowed, with a warning that
    # names the --lidar-range that keeps the distances; given it, no warning)
    with pytest.warns(UserWarning, match="fractions of 10 m, this run's of 20 m; pass --lidar-range 10"):
        r = run_evolution(EvolveOptions(out=tmp_path / "insp", generations=1, seed=2, scenario="inspection",
                                        init_from=champion, init_clones=4, pop=6, episodes=1, max_time_s=8.0,
                                        progress=False, workers=1, validation_episodes=1))
    assert r.champion.scenario == "inspection" and len(r.champion.layout["inputs"]) == 31
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = run_evolution(EvolveOptions(out=tmp_path / "insp10", generations=1, seed=2, scenario="inspection",
                                        init_from=champion, init_clones=4, pop=6, episodes=1, max_time_s=8.0,
                                        progress=False, workers=1, validation_episodes=1, lidar_range_m=10.0))
    assert r.champion.layout["lidar_range_m"] == 10.0
    # proximity inputs are not a rescaling of ranges: that transfer is refused, with the flag that matches
    with pytest.raises(ToolkitError, match="encoded as range, this run's as proximity; pass --lidar-encoding range"):
        run_evolution(EvolveOptions(out=tmp_path / "prox", generations=1, seed=2, scenario="inspection",
                                    init_from=champion, pop=6, episodes=1, max_time_s=8.0, progress=False,
                                    workers=1, lidar_range_m=10.0, lidar_encoding="proximity"))
    assert not (tmp_path / "prox").exists()
    # rescue has 4 survivors, not 5 targets: the champion reads target4_*, which rescue lacks
    with pytest.raises(ToolkitError, match=r"sensor layouts differ.*target4_left, target4_right"):
        run_evolution(EvolveOptions(out=tmp_path / "resc", generations=1, seed=2, scenario="rescue",
                                    init_from=champion, pop=6, episodes=1, max_time_s=8.0, progress=False,
                                    workers=1))
    # a pooled layout has one beacon pair under other names: refused, with the flag that would match
    with pytest.raises(ToolkitError, match=r"target\d_left.*a beacon pair per target: leave out --pooled-beacons"):
        run_evolution(EvolveOptions(out=tmp_path / "pool", generations=1, seed=2, init_from=champion, pop=6,
                                    episodes=1, max_time_s=8.0, progress=False, workers=1, pooled_beacons=True))
    assert not (tmp_path / "pool").exists()


def test_input_map_of_bare_layouts_needs_only_the_names() -> None:
    """Hand-made layouts (names only, no recorded LIDAR facts) still map by name, with no LIDAR check."""
    from toolkit.transfer import input_map

    src = {"inputs": ["sector_00", "goal_dx", "hazard"]}
    dst = {"inputs": [{"name": n} for n in ("hazard", "sector_00", "goal_dx")]}
    assert input_map(src, dst, {-1, -2}, "bare.pkl") == {-1: -2, -2: -3, -3: -1}


def test_role_matching_carries_an_indoor_champion_into_rescue(champion: Path) -> None:
    """search.transfer.match = "role": A -> B works; dropped and fanned-out links are exactly the rule's."""
    import copy
    import types

    import neat

    from sim.layout import make_layout
    from toolkit.neat_config import config_from_text, render_config
    from toolkit.transfer import input_names, transferred_genome

    bundle = ChampionBundle.load(champion)
    src_names = input_names(bundle.layout)
    genome = copy.deepcopy(bundle.genome)
    # make sure the champion reads the fifth pair (rescue has 4 survivors) and the first one
    template = next(iter(genome.connections.values()))
    for name in ("target4_left", "target0_right"):
        key = (-(src_names.index(name) + 1), 0)
        if key not in genome.connections:
            c = copy.deepcopy(template)
            c.key, c.weight = key, 0.75
            genome.connections[key] = c
    dst = make_layout("rescue", lidar_sectors=16).to_dict()
    dst_names = input_names(dst)

    def transfer(src: Any, layout: dict) -> tuple[Any, dict]:
        config = config_from_text(render_config("rescue", num_inputs=len(layout["inputs"]), pop_size=4))
        pop = neat.Population(config, seed=3)
        report: dict = {}
        g = transferred_genome(src, layout, config.genome_config, pop.reproduction.innovation_tracker,
                               "champ.pkl", "role", report)
        return g, report

    src = types.SimpleNamespace(genome=genome, layout=bundle.layout, config=bundle.config)
    with pytest.raises(ToolkitError, match="target4_left"):  # by name: refused, as before
        config = config_from_text(render_config("rescue", num_inputs=len(dst["inputs"]), pop_size=4))
        transferred_genome(src, dst, config.genome_config, neat.Population(config, seed=3).reproduction
                           .innovation_tracker, "champ.pkl")
    g, report = transfer(src, dst)
    assert "target4_left" in report["dropped_inputs"] and report["fanned_out"] == {}
    expected = {(dst_names.index(src_names[-a - 1]) * -1 - 1 if a < 0 else a, b): c.weight
                for (a, b), c in genome.connections.items()
                if a >= 0 or not src_names[-a - 1].startswith("target4_")}
    assert {k: c.weight for k, c in g.connections.items()} == expected

    # a pooled champion feeds every per-target pair of the new layout, with the same weight
    pooled = make_layout("indoor", lidar_sectors=16, pooled_beacons=True).to_dict()
    pooled_names = input_names(pooled)
    pg = copy.deepcopy(genome)
    pg.connections = {}
    c = copy.deepcopy(template)
    c.key, c.weight = (-(pooled_names.index("beacon_left") + 1), 1), -0.5
    pg.connections[c.key] = c
    g, report = transfer(types.SimpleNamespace(genome=pg, layout=pooled, config=bundle.config), dst)
    assert report["fanned_out"] == {"beacon_left": 4} and report["dropped_inputs"] == []
    assert sorted(dst_names[-a - 1] for (a, _b) in g.connections) == [f"target{i}_left" for i in range(4)]
    assert {c.weight for c in g.connections.values()} == {-0.5}
    # many pairs onto one pooled pair has no one answer: refused
    with pytest.raises(ToolkitError, match="by name or by role"):
        transfer(src, make_layout("rescue", lidar_sectors=16, pooled_beacons=True).to_dict())


def test_role_matched_transfer_runs_and_is_recorded(champion: Path, tmp_path: Path) -> None:
    """The research's A -> B transfer as a run: refused by name, run by role, the drop in run.json."""
    import json

    from toolkit.spec import from_kwargs

    kwargs = dict(generations=1, seed=2, scenario="rescue", init_from=champion, init_clones=3, pop=6, episodes=1,
                  max_time_s=8.0, validation_episodes=1, lidar_range_m=10.0)
    spec = from_kwargs(None, **kwargs).replace({"search.transfer.match": "role"}).validate()
    r = run_evolution(EvolveOptions(tmp_path / "role", spec, progress=False, workers=1))
    assert r.champion.scenario == "rescue"
    state = json.loads((tmp_path / "role" / "run.json").read_text())
    transfer = json.dumps(state)
    assert '"match": "role"' in transfer and "dropped_inputs" in transfer
