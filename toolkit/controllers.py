"""A SITL controller from a file: the command layer's half of `toolkit sitl` (and `make soak`).

Why here and not in hil/: loading a file means the toolkit's safe loader and validation, and hil
does not import the command layer. hil receives the finished `hil.sitl.Controller` (generated
sources, a reference network factory, the layout, scenario and episode settings) from here.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from codegen.interface import command_control_dt
from hil.sitl import DEFAULT_CONTROL_DT_S, Controller, controller_from_genome, scenario_max_time
from toolkit.bundle import ChampionBundle
from toolkit.sources import load_source

__all__ = ["controller_from_source", "trained_episode"]


def trained_episode(loaded: Any, scenario: str) -> tuple[float, float, dict[str, str]]:
    """(max_time_s, control_dt, where each came from) for a loaded source.

    A champion bundle runs the episode it was trained on (ChampionBundle.trained_max_time_s, and
    the control period of its run: the spec's env.control_dt where the bundle has one, else its
    command's --control-dt), so a 600 s rescue champion is not cut off at 300 s. Other sources
    get the scenario's defaults.
    """
    if getattr(loaded, "kind", None) == "bundle" and getattr(loaded, "path", ""):
        bundle = ChampionBundle.load(loaded.path)
        spec_env = (getattr(bundle, "spec", None) or {}).get("env") or {}
        dt = spec_env.get("control_dt")
        if not isinstance(dt, int | float) or isinstance(dt, bool) or not (math.isfinite(dt) and dt > 0):
            dt = command_control_dt(bundle.command)  # a version-1 bundle without a derived spec
        return (
            float(bundle.trained_max_time_s),
            float(dt) if dt is not None else DEFAULT_CONTROL_DT_S,
            {"max_time_s": "bundle", "control_dt": "bundle" if dt is not None else "default"},
        )
    return (
        scenario_max_time(scenario),
        DEFAULT_CONTROL_DT_S,
        {"max_time_s": "scenario default", "control_dt": "default"},
    )


def controller_from_source(path: str | Path, config_path: str | Path | None = None) -> Controller:
    """A champion bundle, pickled genome or network JSON, loaded by the toolkit's safe loader."""
    loaded = load_source(path, config_path)
    layout = loaded.layout
    if layout is None:
        from sim.layout import make_layout

        layout = make_layout().to_dict()
    meta = getattr(loaded, "meta", {}) or {}
    scenario = str(meta.get("scenario") or layout.get("scenario") or "indoor")
    max_time_s, control_dt, source = trained_episode(loaded, scenario)
    ctrl = controller_from_genome(
        loaded.genome, loaded.config, loaded.feed_forward, layout, scenario, max_time_s, control_dt
    )
    ctrl.episode_from = source
    ctrl.source_kind = str(getattr(loaded, "kind", ""))
    return ctrl
