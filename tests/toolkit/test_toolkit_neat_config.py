"""The shipped neat-python config loads in neat-python 2.x and carries the research's values."""

from __future__ import annotations

import configparser

import pytest

from toolkit.errors import ToolkitError
from toolkit.neat_config import config_from_text, render_config, scenario_config_path, set_items


def test_shipped_indoor_config_loads_as_is_with_research_values() -> None:
    text = scenario_config_path("indoor").read_text()
    config = config_from_text(text)
    g = config.genome_config
    assert config.pop_size == 100
    assert config.fitness_criterion == "max"
    assert config.no_fitness_termination is True
    assert config.reproduction_config.elitism == 2
    assert (g.conn_add_prob, g.conn_delete_prob, g.node_add_prob, g.node_delete_prob) == (0.5, 0.3, 0.2, 0.1)
    assert (g.weight_mutate_rate, g.weight_mutate_power) == (0.8, 0.5)
    assert g.activation_default == "tanh"
    assert g.activation_options == ["tanh", "relu", "sigmoid"]
    assert g.initial_connection == "full_direct"
    assert (g.num_hidden, g.num_outputs, g.feed_forward) == (0, 2, True)
    # No `seed` item: a config seed would make neat.Population reseed `random` on checkpoint restore.
    assert config.seed is None


def test_shipped_config_width_matches_default_layout(default_layout: dict) -> None:
    config = config_from_text(scenario_config_path("indoor").read_text())
    assert config.genome_config.num_inputs == len(default_layout["inputs"]) == 29


def test_every_item_is_written_out() -> None:
    """Complete file: every parameter neat-python knows appears explicitly (no library defaults)."""
    config = config_from_text(scenario_config_path("indoor").read_text())
    cp = configparser.ConfigParser()
    cp.read_string(scenario_config_path("indoor").read_text())
    written = set(cp["DefaultGenome"])
    known = {p.name for p in config.genome_config._params}
    assert known <= written, sorted(known - written)
    assert set(cp["NEAT"]) >= {"pop_size", "fitness_criterion", "fitness_threshold", "reset_on_extinction",
                               "no_fitness_termination"}


def test_render_fills_layout_width_and_pop_and_keeps_everything_else() -> None:
    shipped = scenario_config_path("indoor").read_text()
    text = render_config("indoor", num_inputs=725, pop_size=12)
    config = config_from_text(text)
    assert config.genome_config.num_inputs == 725
    assert config.pop_size == 12
    diff = [(a, b) for a, b in zip(shipped.splitlines(), text.splitlines(), strict=True) if a != b]
    assert len(diff) == 2  # only the two rewritten lines changed; comments and order survive


def test_set_items_refuses_items_the_text_lacks() -> None:
    text = scenario_config_path("indoor").read_text()
    assert "elitism            = 5" in set_items(text, {"elitism": 5})  # any item the shipped file has
    with pytest.raises(ValueError, match="found 0 times"):
        set_items(text, {"elitism_rate": 5})
    with pytest.raises(ValueError, match="found 0 times"):
        set_items("[NEAT]\nfoo = 1\n", {"pop_size": 5})
    # with its section named, an item of another section is refused too
    with pytest.raises(ToolkitError, match=r"\[NEAT\] elitism found 0 times"):
        render_config("indoor", 29, overrides={"NEAT": {"elitism": 5}})


def test_bad_config_text_is_a_toolkit_error() -> None:
    text = scenario_config_path("indoor").read_text().replace("no_fitness_termination = True\n", "")
    text = text.replace("fitness_threshold      = 1e12\n", "")
    with pytest.raises(ToolkitError, match="fitness_threshold"):
        config_from_text(text)
    with pytest.raises(ToolkitError, match="no neat-python config for scenario"):
        render_config("mars", 10)
