"""Champion bundles: exact round trip, atomic writes, and refusal of anything that is not a bundle."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import neat
import pytest

from toolkit.bundle import FORMAT, ChampionBundle
from toolkit.errors import ToolkitError


def _bundle(population: neat.Population, indoor_text: str, layout: dict) -> ChampionBundle:
    genome = next(iter(population.population.values()))
    genome.fitness = 123.25
    return ChampionBundle(genome=genome, config_text=indoor_text, layout=layout, scenario="indoor", seed=11,
                          fitness=123.25, generations=3, command="toolkit evolve --seed 11")


def _structure(g: neat.DefaultGenome) -> tuple:
    nodes = sorted((k, n.bias, n.response, n.activation, n.aggregation) for k, n in g.nodes.items())
    conns = sorted((k, c.weight, c.enabled, c.innovation) for k, c in g.connections.items())
    return nodes, conns


def test_round_trip_is_exact(tmp_path: Path, population, indoor_text, default_layout) -> None:
    b = _bundle(population, indoor_text, default_layout)
    path = b.save(tmp_path / "champion.pkl")
    loaded = ChampionBundle.load(path)
    assert _structure(loaded.genome) == _structure(b.genome)
    assert loaded.config_text == indoor_text
    assert loaded.layout == default_layout
    assert (loaded.scenario, loaded.seed, loaded.fitness, loaded.generations) == ("indoor", 11, 123.25, 3)
    assert loaded.feed_forward is True and loaded.command == b.command and loaded.created == b.created
    # the on-disk format is the contract's plain dict, pickle protocol 4
    raw = path.read_bytes()
    assert raw[:2] == b"\x80\x04"
    data = pickle.loads(raw)
    assert type(data) is dict and data["format"] == FORMAT and data["format_version"] == 2
    assert set(data) == {"format", "format_version", "genome", "config_text", "layout", "scenario", "seed",
                         "fitness", "toolkit_version", "feed_forward", "generations", "command", "created", "spec"}
    # same network outputs before and after
    inputs = [0.1 * i for i in range(29)]
    assert b.network().activate(inputs) == loaded.network().activate(inputs)


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path: Path, population, indoor_text, default_layout,
                                                 monkeypatch) -> None:
    b = _bundle(population, indoor_text, default_layout)
    path = b.save(tmp_path / "champion.pkl")
    before = path.read_bytes()

    def boom(src, dst):  # the rename never happens: the old file must stay whole
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", boom)
    b.fitness = 999.0
    with pytest.raises(OSError, match="disk on fire"):
        b.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["champion.pkl"]
    assert ChampionBundle.load(path).fitness == 123.25


def test_refuses_non_bundles(tmp_path: Path, population, indoor_text, default_layout) -> None:
    genome = next(iter(population.population.values()))
    cases = {
        "bare-genome.pkl": pickle.dumps(genome, protocol=4),
        "wrong-format.pkl": pickle.dumps({"format": "something-else"}, protocol=4),
        "truncated.pkl": pickle.dumps(_bundle(population, indoor_text, default_layout).to_dict(), protocol=4)[:200],
        "text.pkl": b"hello, I am not a pickle",
    }
    good = _bundle(population, indoor_text, default_layout).to_dict()
    cases["missing-field.pkl"] = pickle.dumps({k: v for k, v in good.items() if k != "layout"}, protocol=4)
    cases["wrong-width.pkl"] = pickle.dumps(dict(good, layout=dict(default_layout, inputs=default_layout["inputs"][:5])),
                                            protocol=4)
    cases["bad-type.pkl"] = pickle.dumps(dict(good, seed="eleven"), protocol=4)
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(ToolkitError) as err:
            ChampionBundle.load(p)
        assert str(p) in str(err.value), name
    with pytest.raises(ToolkitError, match="no such file"):
        ChampionBundle.load(tmp_path / "absent.pkl")


def test_refuses_malicious_pickle_without_running_it(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps({"format": FORMAT, "x": Evil()}, protocol=4))
    with pytest.raises(ToolkitError, match="refused"):
        ChampionBundle.load(p)
    assert not marker.exists()
