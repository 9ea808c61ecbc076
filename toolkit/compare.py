"""`toolkit compare RUN... --out report.md`: a markdown report over evolution runs, PNGs beside it.

Per run directory (what `toolkit evolve --out` wrote) the report shows:

* a summary table (scenario, features, generations, champion fitness and size, seconds/generation)
  and, where an eval JSON (`toolkit eval --json`) lies in the run directory, the eval columns for
  every row it holds: the champion, the sensor-only heuristic, the privileged planner and any added
  rows (success %, % area explored, collisions, time, reward);
* fitness curves: best and mean per generation, every run on one plot (e.g. transfer vs fresh);
  runs with novelty search plot their objective (the shaped reward), not the novelty score;
* trajectories of the champion, the heuristic and the planner on one held-out map (`toolkit.evaluate`);
* exploration heatmaps: the fraction of held-out episodes in which the champion visited each 5 m
  cell, one panel per run (with and without novelty / exploration reward, when such runs are given);
* the champion's network drawn with Graphviz (`codegen.graph.to_dot` of the compiled program).

Everything simulated uses held-out seeds (`toolkit.evaluators.heldout_seeds`), as `toolkit eval`.
"""

from __future__ import annotations

import json
import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.bundle import ChampionBundle
from toolkit.errors import ToolkitError

_CONFIG_CACHE: dict[str, Any] = {}


@dataclass
class RunInfo:
    """What the report needs from one run directory."""

    path: Path
    label: str
    run: dict[str, Any]
    rows: list[dict[str, Any]]
    champion: ChampionBundle
    eval: dict[str, Any] | None = None
    eval_path: Path | None = None
    figures: dict[str, Path] = field(default_factory=dict)
    heat: dict[str, Any] = field(default_factory=dict)

    @property
    def features(self) -> str:
        """The research features the run used, read from its run spec (the command's words for old runs)."""
        spec = self.champion.spec or self.run.get("spec")
        if isinstance(spec, dict):
            search, shaping = spec.get("search") or {}, (spec.get("env") or {}).get("shaping") or {}
            used = [("recurrent", not self.champion.feed_forward),
                    ("novelty", bool((search.get("novelty") or {}).get("on"))),
                    ("no exploration reward", shaping.get("exploration") is False),
                    ("re-injection", bool((search.get("reinject") or {}).get("every"))),
                    ("stagnation boost", bool((search.get("boost") or {}).get("patience"))),
                    ("transfer", bool((search.get("transfer") or {}).get("init_from")))]
            names = [name for name, on in used if on]
            return ", ".join(names) if names else "plain"
        cmd = self.run.get("command", "") or self.champion.command
        words = cmd.split()
        names = {"--recurrent": "recurrent", "--novelty": "novelty", "--no-exploration": "no exploration reward",
                 "--reinject-every": "re-injection", "--stagnation-boost": "stagnation boost",
                 "--init-from": "transfer"}
        flags = [name for flag, name in names.items() if flag in words]
        return ", ".join(flags) if flags else "plain"

    @property
    def scenario(self) -> str:
        return self.champion.scenario


def _find_eval(run_dir: Path) -> tuple[dict[str, Any] | None, Path | None]:
    candidates = [run_dir / "eval.json"] + sorted(p for p in run_dir.glob("*.json")
                                                   if p.name not in ("eval.json", "run.json", "layout.json"))
    for p in candidates:
        if not p.is_file():
            continue
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and isinstance(data.get("rows"), dict) and "column_titles" in data:
            return data, p
    return None, None


def load_run(path: str | Path, label: str | None = None) -> RunInfo:
    from toolkit.evolve import read_stats

    path = Path(path)
    if path.is_file() and path.name == "champion.pkl":
        path = path.parent
    if not path.is_dir():
        raise ToolkitError(f"{path}: not a run directory")
    if not (path / "champion.pkl").is_file():
        raise ToolkitError(f"{path}: no champion.pkl (not a `toolkit evolve` run directory?)")
    run = json.loads((path / "run.json").read_text()) if (path / "run.json").is_file() else {}
    rows = read_stats(path / "stats.csv") if (path / "stats.csv").is_file() else []
    info = RunInfo(path=path, label=label or path.name, run=run, rows=rows,
                   champion=ChampionBundle.load(path / "champion.pkl"))
    info.eval, info.eval_path = _find_eval(path)
    return info


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "run"


# ---- figures -------------------------------------------------------------------------------------
def _curve_keys(rows: list[dict[str, Any]]) -> tuple[str, str]:
    if rows and rows[0].get("objective_best") is not None and rows[0].get("novelty_best") is not None:
        return "objective_best", "objective_mean"
    return "best_fitness", "mean_fitness"


def plot_curves(runs: list[RunInfo], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    for i, r in enumerate(runs):
        if not r.rows:
            continue
        colour = f"C{i % 10}"
        best, mean = _curve_keys(r.rows)
        gens = [row["generation"] for row in r.rows]
        ax.plot(gens, [row[best] for row in r.rows], color=colour, marker=".", label=f"{r.label}: best")
        ax.plot(gens, [row[mean] for row in r.rows], color=colour, ls="--", label=f"{r.label}: mean")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (mean over episodes)")
    ax.set_title("fitness per generation")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def heatmap_task(env: Any, config_text: str, genome: Any, seed: int) -> tuple[list[list[bool]], float, float, float]:
    """(visited cells, area explored, map width, map height) of one champion episode (pool workers)."""
    from toolkit.evaluators import NetworkPolicy, run_policy_episode
    from toolkit.neat_config import config_from_text

    config = _CONFIG_CACHE.get(config_text)
    if config is None:
        config = _CONFIG_CACHE.setdefault(config_text, config_from_text(config_text))
    result = run_policy_episode(env, NetworkPolicy(genome, config), seed)
    u = env.unwrapped
    cells = np.asarray(u.cells, dtype=bool)
    return cells.tolist(), float(result.area_explored), float(u.world.width), float(u.world.height)


def exploration_heat(run: RunInfo, seeds: list[int], max_time_s: float, workers: int) -> dict[str, Any]:
    from toolkit.evaluators import EnvSpec, GenomeEvaluator

    c = run.champion
    spec = EnvSpec(c.scenario, c.layout, max_time_s=max_time_s)
    with GenomeEvaluator(c.config_text, spec, seeds_for=lambda g: [], workers=max(1, min(workers, len(seeds)))) as ev:
        results = ev.map_env(heatmap_task, [(c.config_text, c.genome, s) for s in seeds])
    grids = [np.asarray(cells, dtype=float) for cells, *_ in results]
    shapes = {g.shape for g in grids}
    freq = np.mean(grids, axis=0) if len(shapes) == 1 else None
    return {"freq": freq, "area": float(np.mean([a for _c, a, _w, _h in results])),
            "width": results[0][2], "height": results[0][3], "episodes": len(seeds)}


def plot_heatmaps(runs: list[RunInfo], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.0), dpi=110, squeeze=False)
    im = None
    for ax, r in zip(axes[0], runs, strict=True):
        h = r.heat
        if h.get("freq") is None:
            ax.set_axis_off()
            continue
        im = ax.imshow(h["freq"], origin="lower", extent=(0, h["width"], 0, h["height"]), vmin=0.0, vmax=1.0,
                       cmap="magma", interpolation="nearest")
        ax.set_title(f"{r.label}\n{textwrap.fill(r.features, 40)}\n{h['area'] * 100:.1f}% explored", fontsize=8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    if im is not None:
        fig.colorbar(im, ax=list(axes[0]), shrink=0.8, label="fraction of held-out episodes visiting the cell")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def draw_network(run: RunInfo, path: Path) -> Path | None:
    """The champion's compiled program drawn by Graphviz; None when `dot` is not installed."""
    from codegen.graph import render_picture, to_dot
    from codegen.ir import compile_genome

    c = run.champion
    program = compile_genome(c.genome, c.config().genome_config)
    names = [spec["name"] if isinstance(spec, dict) else str(spec) for spec in c.layout.get("inputs", [])]
    try:
        return render_picture(to_dot(program, names), path)
    except RuntimeError:
        return None


def trajectory_figure(run: RunInfo, path: Path, seed: int, max_time_s: float) -> Path:
    from toolkit.evaluate import evaluate_champion, plot_trajectories

    report = evaluate_champion(run.path / "champion.pkl", trials=1, seed=seed, workers=1, max_time_s=max_time_s,
                               keep_trajectories=1)
    return plot_trajectories(report, path)


# ---- report --------------------------------------------------------------------------------------
def _fmt(v: Any, spec: str = ".1f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def _summary_table(runs: list[RunInfo]) -> list[str]:
    lines = ["| run | scenario | features | generations | champion fitness | best training fitness | nodes | "
             "enabled connections | recurrent | s/generation |",
             "|---|---|---|---:|---:|---:|---:|---:|---|---:|"]
    for r in runs:
        c = r.champion
        best = max((row["best_fitness"] for row in r.rows), default=None)
        if r.rows and _curve_keys(r.rows)[0] == "objective_best":
            best = max(row["objective_best"] for row in r.rows)
        spg = (sum(row["generation_seconds"] for row in r.rows) / len(r.rows)) if r.rows else None
        lines.append(f"| {r.label} | {c.scenario} | {r.features} | {c.generations} | {_fmt(c.fitness)} | "
                     f"{_fmt(best)} | {len(c.genome.nodes)} | "
                     f"{sum(1 for g in c.genome.connections.values() if g.enabled)} | "
                     f"{'yes' if not c.feed_forward else 'no'} | {_fmt(spg, '.2f')} |")
    return lines


def _eval_table(runs: list[RunInfo]) -> list[str]:
    from toolkit.evaluate import COLUMNS

    with_eval = [r for r in runs if r.eval]
    if not with_eval:
        return []
    lines = ["| run | controller | " + " | ".join(t for _k, t in COLUMNS) + " | held-out episodes |",
             "|---|---|" + "---:|" * (len(COLUMNS) + 1)]
    for r in with_eval:
        titles = r.eval.get("row_titles", {})
        for key, row in r.eval["rows"].items():
            name = titles.get(key, key)
            cells = [f"{100 * row['success_rate']:.0f}%", _fmt(row["avg_collisions"], ".2f"),
                     _fmt(row["avg_time_to_complete_s"]), _fmt(row["area_explored_pct"]), _fmt(row["avg_reward"])]
            lines.append(f"| {r.label} | {name} | " + " | ".join(cells) + f" | {row.get('episodes', '-')} |")
    return lines


def write_report(run_paths: list[str | Path], out: str | Path, labels: list[str] | None = None, seed: int = 0,
                 heatmap_trials: int = 5, max_time_s: float | None = None, workers: int = 1,
                 trajectories: bool = True, network: bool = True) -> Path:
    """Write the markdown report `out` and its PNGs (named after `out`'s stem) beside it."""
    from toolkit.evaluators import heldout_seeds

    if not run_paths:
        raise ToolkitError("give at least one run directory")
    if labels is not None and len(labels) != len(run_paths):
        raise ToolkitError(f"--labels has {len(labels)} names for {len(run_paths)} runs")
    if heatmap_trials < 0:
        raise ToolkitError(f"--heatmap-trials must be non-negative, got {heatmap_trials}")
    runs = [load_run(p, labels[i] if labels else None) for i, p in enumerate(run_paths)]
    seen: dict[str, int] = {}
    for r in runs:  # unique labels (two runs called "w1" in different folders)
        if r.label in seen:
            r.label = f"{r.path.parent.name}/{r.label}"
        seen[r.label] = 1
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.stem
    fig_dir = out.parent

    def fig(name: str) -> Path:
        return fig_dir / f"{stem}-{_slug(name)}.png"

    curves = plot_curves(runs, fig("fitness")) if any(r.rows for r in runs) else None
    for r in runs:
        t = max_time_s if max_time_s is not None else r.champion.trained_max_time_s
        if trajectories:
            r.figures["trajectory"] = trajectory_figure(r, fig(f"trajectory-{r.label}"), seed, t)
        if heatmap_trials:
            r.heat = exploration_heat(r, heldout_seeds(seed, heatmap_trials), t, workers)
        if network:
            pic = draw_network(r, fig(f"network-{r.label}"))
            if pic is not None:
                r.figures["network"] = pic
    heat = plot_heatmaps(runs, fig("heatmaps")) if heatmap_trials else None

    rel = lambda p: Path(p).name  # noqa: E731  (figures sit beside the report)
    md = ["# Evolution runs compared", "",
          f"{len(runs)} run(s): " + ", ".join(f"`{r.path}`" for r in runs) + ". Held-out seeds from "
          f"`--seed {seed}` (never a training map).", "", "## Runs", ""]
    md += _summary_table(runs)
    md += ["", "Champion fitness: the run's champion score (mean over its fixed validation maps, or its best "
           "training mean with validation off). Novelty runs list the objective (shaped reward), not novelty.", ""]
    ev = _eval_table(runs)
    md += ["## Held-out evaluation (`toolkit eval --json`)", ""]
    if ev:
        md += ev + [""] + [f"- {r.label}: `{r.eval_path}`" for r in runs if r.eval] + [""]
    else:
        md += ["No eval JSON next to these runs (write one with `toolkit eval RUN/champion.pkl --json "
               "RUN/eval.json`); the run summaries above stand in.", ""]
    if curves is not None:
        md += ["## Fitness per generation", "", "Best (solid) and population mean (dashed) per generation, all runs "
               "on one plot.", "", f"![fitness curves]({rel(curves)})", ""]
    if trajectories:
        md += ["## Trajectories: NEAT champion, heuristic (sensors only) and planner (privileged map)", ""]
        for r in runs:
            md += [f"### {r.label}", "", f"![trajectories {r.label}]({rel(r.figures['trajectory'])})", ""]
    if heat is not None:
        md += ["## Exploration heatmaps", "",
               f"Fraction of {heatmap_trials} held-out episodes in which the champion visited each 5 m cell.", "",
               "| run | features | mean % area explored |", "|---|---|---:|"]
        md += [f"| {r.label} | {r.features} | {100 * r.heat['area']:.1f} |" for r in runs]
        md += ["", f"![exploration heatmaps]({rel(heat)})", ""]
    if network:
        md += ["## Champion networks (Graphviz)", ""]
        for r in runs:
            if "network" in r.figures:
                md += [f"### {r.label}", "", f"![network {r.label}]({rel(r.figures['network'])})", ""]
            else:
                md += [f"### {r.label}", "", "Graphviz `dot` is not installed; no picture.", ""]
    out.write_text("\n".join(md).rstrip() + "\n")
    return out
