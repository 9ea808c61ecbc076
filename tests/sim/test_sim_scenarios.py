"""The scenario registry is the one source of scenario facts, and registering the env ids waits for gymnasium."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim.layout import default_lidar_range_m, make_layout
from sim.scenarios import ENV_IDS, SCENARIOS, UnknownScenario, get_scenario, max_time_s, scenario_of_env_id


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_consumer_reads_the_registry(name: str) -> None:
    """Env class, defaults, layout and baselines all agree with the one entry."""
    entry = get_scenario(name)
    cls = entry.env_class()
    env = cls()
    assert cls.scenario == name and env.max_time_s == entry.max_time_s
    assert env.fitness_constants is entry.fitness
    layout = make_layout(name)
    assert layout.num_targets == entry.targets and layout.tilt == entry.tilt
    assert default_lidar_range_m(name) == entry.lidar_range_m
    from sim.baselines import baseline_class

    assert baseline_class(name, "heuristic") is entry.heuristic_class()
    assert baseline_class(name, "planner") is entry.planner_class()
    assert scenario_of_env_id(entry.env_id) is entry


def test_unknown_scenarios_name_the_known_ones() -> None:
    with pytest.raises(UnknownScenario, match="known: indoor, rescue, inspection"):
        max_time_s("volcano")
    with pytest.raises(UnknownScenario):
        get_scenario(["indoor"])  # not a string: the same clear error, not a TypeError


def test_importing_the_layout_does_not_import_gymnasium() -> None:
    """The CLI, codegen and hil read the layout; gymnasium (~130 ms) is only for making envs."""
    assert _python("import sys, sim.layout, sim.scenarios; print('gymnasium' in sys.modules)") == "False"


def test_ids_are_registered_whichever_is_imported_first() -> None:
    ids = repr(ENV_IDS)
    check = f"print(all(i in gymnasium.registry for i in {ids}))"
    assert _python(f"import sim, gymnasium; {check}") == "True"  # the hook registers them on import
    assert _python(f"import gymnasium, sim; {check}") == "True"  # already imported: at once
    assert _python(f"import sim\nfrom gymnasium.vector import SyncVectorEnv\nimport gymnasium; {check}") == "True"
    made = _python("import sim, gymnasium; print(gymnasium.make('RoverInspection-v0').unwrapped.max_time_s)")
    assert float(made) == SCENARIOS["inspection"].max_time_s
    # the hook is one-shot: nothing of ours stays on the import path
    assert _python("import sys, sim, gymnasium; print(any('sim.registration' in type(f).__module__ "
                   "for f in sys.meta_path))") == "False"
