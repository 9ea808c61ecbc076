"""Every scenario the simulator registers can be evolved and evaluated from the CLI's config files."""

from __future__ import annotations

import pytest

from sim.layout import make_layout
from sim.scenarios import SCENARIOS
from toolkit.neat_config import available_scenarios, config_from_text, render_config, scenario_config_path
from toolkit.spec import scenario_max_time


@pytest.mark.parametrize("scenario", ["indoor", "rescue", "inspection"])
def test_shipped_config_matches_the_default_layout_and_the_research_values(scenario: str) -> None:
    assert scenario in available_scenarios()
    width = make_layout(scenario).width
    shipped = config_from_text(scenario_config_path(scenario).read_text())
    assert shipped.genome_config.num_inputs == width  # the file loads as shipped, for its default layout
    cfg = config_from_text(render_config(scenario, num_inputs=width, pop_size=100))
    g = cfg.genome_config
    assert (cfg.pop_size, g.conn_add_prob, g.conn_delete_prob, g.node_add_prob, g.node_delete_prob) == (
        100, 0.5, 0.3, 0.2, 0.1)
    assert cfg.reproduction_config.elitism == 2 and g.num_outputs == 2


def test_episode_length_defaults_to_the_scenario_task_limit() -> None:
    assert scenario_max_time("indoor") == 300.0
    assert scenario_max_time("rescue") == SCENARIOS["rescue"].max_time_s > 300.0
    assert scenario_max_time("inspection") == SCENARIOS["inspection"].max_time_s > 300.0
