"""`toolkit eval`: a champion against the baselines on held-out layouts (the research's Table 1).

Held-out means the seeds come from `toolkit.evaluators.heldout_seeds`, a range training never draws
from, so every layout here is one the champion has never seen. Champion and baselines run on the
*same* seeds, so the rows differ only by the controller. Two baselines (`sim.baselines`):

    heuristic  the research's rule-based comparison row, from the rover's own sensors only (the
               observation the network gets, plus its own odometry and memory)
    planner    privileged: reads the map, plans on a grid, knows the patrol schedule; an upper
               bound on this simulator, not a fair opponent

Columns, averaged over trials:
    success rate              fraction of episodes with every target visited and a return to start
                              (rescue: 3 of 4 survivors)
    avg collisions            collisions per episode
    avg time to complete (s)  simulated seconds, over successful episodes only (None if none succeeded)
    % area explored           reachable 5 m cells visited, percent
    avg reward                the shaped fitness of the episode (what evolution maximised)
plus, for rescue, survivors found and, for inspection, checkpoints visited (mean +- sd).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.bundle import ChampionBundle
from toolkit.errors import ToolkitError
from toolkit.evaluators import EnvSpec, GenomeEvaluator, NetworkPolicy, heldout_seeds, run_policy_episode
from toolkit.stats import mcnemar_exact, wilson_interval

COLUMNS = [
    ("success_rate", "success rate"),
    ("avg_collisions", "avg collisions"),
    ("avg_time_to_complete_s", "avg time to complete (s)"),
    ("area_explored_pct", "% area explored"),
    ("avg_reward", "avg reward"),
]
CONTROLLERS = ("champion", "heuristic", "planner")  # every row a report can have, in table order
BASELINES = ("heuristic", "planner")  # the rows besides the champion, `--baselines`' choices
DEFAULT_BASELINES = BASELINES
ROW_TITLES = {"champion": "NEAT champion", "heuristic": "heuristic (sensors only)",
              "planner": "planner (privileged map)"}
# the scenario's extra column: mean (and spread) of targets reached per episode
TARGET_COLUMNS = {"rescue": "survivors found", "inspection": "checkpoints (mean +- sd)"}

_CONFIG_CACHE: dict[str, Any] = {}


def parse_baselines(text: str | None) -> tuple[str, ...]:
    """`--baselines heuristic,planner` (or `none`) as a tuple of row names, checked."""
    if text is None:
        return DEFAULT_BASELINES
    names = tuple(n.strip() for n in text.split(",") if n.strip() and n.strip() != "none")
    unknown = [n for n in names if n not in BASELINES]
    if unknown:
        raise ToolkitError(f"--baselines: unknown {', '.join(unknown)} (choose from {', '.join(BASELINES)}, or none)")
    return tuple(dict.fromkeys(names))


def _episode_record(result: Any, keep_trajectory: bool) -> dict[str, Any]:
    rec = {
        "success": bool(result.success),
        "targets_visited": int(result.targets_visited),
        "num_targets": int(result.num_targets),
        "collisions": int(result.collisions),
        "time_s": float(result.time_s),
        "area_explored": float(result.area_explored),
        "fitness": float(result.fitness),
        "steps": int(result.steps),
        "terms": {k: float(v) for k, v in dict(result.terms).items()},
    }
    if keep_trajectory:
        rec["trajectory"] = np.asarray(result.trajectory, dtype=np.float64)[:, :3].tolist()
    return rec


def run_trial(env: Any, config_text: str, genome: Any, seed: int, keep_trajectory: bool,
              baselines: tuple[str, ...] = DEFAULT_BASELINES) -> dict[str, Any]:
    """Champion and the chosen baselines on one held-out seed (module-level so pool workers can run it)."""
    from sim.baselines import make_baseline
    from toolkit.neat_config import config_from_text

    config = _CONFIG_CACHE.get(config_text)
    if config is None:
        config = _CONFIG_CACHE.setdefault(config_text, config_from_text(config_text))
    trial: dict[str, Any] = {"seed": int(seed)}
    champion = run_policy_episode(env, NetworkPolicy(genome, config), seed)
    trial["champion"] = _episode_record(champion, keep_trajectory)
    base_env = _baseline_env(env) if baselines else env
    for kind in baselines:  # the scenario's sensor-only heuristic and its privileged planner
        result = run_policy_episode(base_env, make_baseline(base_env, kind), seed)
        trial[kind] = _episode_record(result, keep_trajectory)
    return trial


_TWIN_ENVS: dict[int, Any] = {}


def _baseline_env(env: Any) -> Any:
    """`env`, or beside a pooled-beacon champion the same env on the per-target twin layout.

    Same map, same seed, same episode length: only the beacon inputs differ, and in the
    heuristic's favour (`sim.layout.per_target_twin`). One twin per env, kept for the process.
    """
    from sim.layout import per_target_twin

    raw = env.unwrapped
    twin = per_target_twin(raw.layout)
    if twin is raw.layout:
        return env
    cached = _TWIN_ENVS.get(id(env))
    if cached is None or cached[0] is not env:
        cached = _TWIN_ENVS[id(env)] = (env, type(raw)(layout=twin, max_time_s=raw.max_time_s,
                                                        control_dt=raw.control_dt))
    return cached[1]


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """One table row from per-episode records."""
    n = len(episodes)
    wins = [e for e in episodes if e["success"]]
    reached = np.array([e.get("targets_visited", 0) for e in episodes], dtype=np.float64)
    return {
        "success_rate": len(wins) / n,
        "avg_collisions": sum(e["collisions"] for e in episodes) / n,
        "avg_time_to_complete_s": (sum(e["time_s"] for e in wins) / len(wins)) if wins else None,
        "area_explored_pct": 100.0 * sum(e["area_explored"] for e in episodes) / n,
        "avg_reward": sum(e["fitness"] for e in episodes) / n,
        "targets_mean": float(reached.mean()),
        "targets_sd": float(reached.std()),
        "num_targets": max((int(e.get("num_targets", 0)) for e in episodes), default=0),
        "successes": len(wins),
        "episodes": n,
        "success_ci95": list(wilson_interval(len(wins), n)),  # Wilson score interval (toolkit.stats)
    }


@dataclass
class EvalReport:
    """Everything `toolkit eval` measured; `to_json()` is the --json file."""

    champion_path: str
    scenario: str
    seed: int
    seeds: list[int]
    layout_name: str
    max_time_s: float
    rows: dict[str, dict[str, Any]]
    trials: list[dict[str, Any]] = field(default_factory=list)
    champion_meta: dict[str, Any] = field(default_factory=dict)
    row_titles: dict[str, str] = field(default_factory=dict)  # titles of rows added by `add_row`
    layout: dict[str, Any] = field(default_factory=dict)  # the champion's sensor layout (every row reads it)
    control_dt: float = 0.1  # the champion's control period (its run spec): every row runs at it

    @property
    def baseline_layout_name(self) -> str | None:
        """The layout the baselines ran on, when some ran and it is not the champion's (beside a pooled-beacon champion)."""
        from sim.layout import SensorLayout, per_target_twin

        if not self.layout.get("pooled_beacons") or not any(c in self.rows for c in BASELINES):
            return None
        return per_target_twin(SensorLayout.from_dict(self.layout)).name

    def champion_layout(self) -> dict[str, Any]:
        """The sensor layout every row runs with (read from the champion file if not recorded)."""
        return self.layout or ChampionBundle.load(self.champion_path).layout

    @property
    def controllers(self) -> list[str]:
        """The rows this report has, in table order: champion and baselines, then added rows."""
        return [c for c in CONTROLLERS if c in self.rows] + [c for c in self.rows if c not in CONTROLLERS]

    def title(self, name: str) -> str:
        """A row's title in the table, the JSON and the plot legend."""
        return self.row_titles.get(name) or ROW_TITLES.get(name, name)

    def add_row(self, name: str, title: str, episodes: list[dict[str, Any]]) -> dict[str, Any]:
        """Another controller run on this report's very seeds (one record per trial, in order).

        Rows compare only when they ran the same layouts for the same time, so the count must match
        and a name already in the table is refused rather than overwritten.
        """
        if name in self.rows:
            raise ToolkitError(f"the report already has a row {name!r}")
        if len(episodes) != len(self.trials):
            raise ToolkitError(f"row {name!r}: {len(episodes)} episodes for {len(self.trials)} held-out layouts")
        for trial, episode in zip(self.trials, episodes, strict=True):
            if "seed" in episode and int(episode["seed"]) != int(trial["seed"]):
                raise ToolkitError(f"row {name!r}: episode on seed {episode['seed']}, the table's is {trial['seed']}")
            trial[name] = {k: v for k, v in episode.items() if k != "seed"}
        self.rows[name] = summarise([t[name] for t in self.trials])
        self.row_titles[name] = title
        return self.rows[name]

    def paired_tests(self) -> dict[str, Any]:
        """Exact McNemar test of every other row against the champion, on the maps both ran.

        Why paired: every row runs the very same maps, so the maps where exactly one of the two
        succeeds are what tells them apart; `a_only` counts the champion's, `b_only` the row's.
        """
        if "champion" not in self.rows or not self.trials:
            return {}
        champ = [bool(t["champion"]["success"]) for t in self.trials]
        return {name: mcnemar_exact(champ, [bool(t[name]["success"]) for t in self.trials]).to_dict()
                for name in self.controllers if name != "champion"}

    def to_json(self) -> dict[str, Any]:
        trials = [{k: v for k, v in t.items()} for t in self.trials]
        for t in trials:
            for c in self.controllers:
                t[c] = {k: v for k, v in t[c].items() if k != "trajectory"}
        extra = {"targets": TARGET_COLUMNS[self.scenario]} if self.scenario in TARGET_COLUMNS else {}
        return {
            "champion": self.champion_path,
            "champion_meta": self.champion_meta,
            "scenario": self.scenario,
            "layout": self.layout_name,
            **({"baseline_layout": self.baseline_layout_name} if self.baseline_layout_name else {}),
            "seed": self.seed,
            "heldout_seeds": self.seeds,
            "trials": len(self.seeds),
            "max_time_s": self.max_time_s,
            "control_dt": self.control_dt,
            "columns": [key for key, _ in COLUMNS],
            "column_titles": {key: title for key, title in COLUMNS},
            "extra_columns": extra,  # the scenario's target count: rows' targets_mean / targets_sd
            "controllers": self.controllers,
            "row_titles": {c: self.title(c) for c in self.controllers},
            "rows": self.rows,
            # exact McNemar per row vs the champion: a_only = maps only the champion succeeded on
            "paired_tests": self.paired_tests(),
            "episodes": trials,
        }

    def table(self) -> str:
        """The side-by-side table, as printed: the champion, then each baseline."""
        extra = TARGET_COLUMNS.get(self.scenario)
        paired = self.paired_tests()
        head = (["controller"] + [title for _, title in COLUMNS] + ([extra] if extra else [])
                + (["vs champion (McNemar)"] if paired else []))
        body = []
        for name in self.controllers:
            r = self.rows[name]
            lo, hi = r.get("success_ci95") or wilson_interval(r["successes"], r["episodes"])
            row = [
                self.title(name),
                f"{100 * r['success_rate']:.0f}% ({r['successes']}/{r['episodes']}) [{100 * lo:.0f}-{100 * hi:.0f}]",
                f"{r['avg_collisions']:.2f}",
                "-" if r["avg_time_to_complete_s"] is None else f"{r['avg_time_to_complete_s']:.1f}",
                f"{r['area_explored_pct']:.1f}",
                f"{r['avg_reward']:.1f}",
            ]
            if extra:
                row.append(f"{r['targets_mean']:.2f} +- {r['targets_sd']:.2f} of {r['num_targets']}")
            if paired:
                t = paired.get(name)
                row.append("-" if t is None else f"p={t['p_value']:.2g} (+{t['a_only']}/-{t['b_only']})")
            body.append(row)
        widths = [max(len(row[i]) for row in [head] + body) for i in range(len(head))]

        def fmt(row: list[str]) -> str:
            return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True)))

        lines = [fmt(head), "  ".join("-" * w for w in widths)] + [fmt(row) for row in body]
        lines.append("success: rate (successes/maps) [95% Wilson interval]"
                     + ("; vs champion: exact McNemar p on the same maps (+maps only the champion "
                        "succeeded on / -maps only that row did)" if paired else ""))
        return "\n".join(lines)


def progress_default() -> bool:
    """Progress bars by default only on a terminal: a log file or a pipe gets no carriage-return noise."""
    return sys.stderr.isatty()


def map_trials(ev: GenomeEvaluator, func: Callable[..., Any], tasks: list[tuple[Any, ...]],
               progress: bool = False, desc: str = "eval") -> list[Any]:
    """`ev.map_env(func, tasks)` (same results, same order), with a tqdm bar of finished trials.

    Why: a 50-map eval runs for minutes with nothing on screen. The pool is started before the bar
    exists (forking while tqdm's monitor thread holds a lock can deadlock a child, as in evolve).
    With workers, trials go through the pool's `imap` (ordered, one trial per task, like `map_env`);
    serially each trial is its own `map_env` call, which keeps map_env's random-state guarantees.
    """
    if not progress or not tasks:
        return ev.map_env(func, tasks)
    from tqdm import tqdm

    from toolkit import evaluators

    ev.start()
    pool = getattr(ev, "_pool", None)
    worker_call = getattr(evaluators, "_worker_call", None)
    out: list[Any] = []
    with tqdm(total=len(tasks), desc=desc, unit="map", dynamic_ncols=True, leave=False, file=sys.stderr) as bar:
        if pool is not None and worker_call is not None:
            for result in pool.imap(worker_call, [(func, tuple(t)) for t in tasks], chunksize=1):
                out.append(result)
                bar.update(1)
        else:
            for t in tasks:
                out.extend(ev.map_env(func, [t]))
                bar.update(1)
    return out


def evaluate_champion(
    champion_path: str | Path,
    scenario: str | None = None,
    trials: int = 50,
    seed: int = 0,
    workers: int = 1,
    max_time_s: float | None = None,
    keep_trajectories: int = 1,
    baselines: tuple[str, ...] | list[str] = DEFAULT_BASELINES,
    progress: bool = False,
) -> EvalReport:
    """Run the champion and `baselines` on `trials` held-out seeds; the first `keep_trajectories` keep paths.

    `progress` draws a bar of finished maps on stderr (`toolkit eval` turns it on on a terminal).
    """
    baselines = tuple(baselines)
    unknown = [b for b in baselines if b not in BASELINES]
    if unknown:
        raise ToolkitError(f"unknown baseline {', '.join(unknown)} (choose from {', '.join(BASELINES)})")
    bundle = check_eval_request(champion_path, scenario, trials, workers, seed)
    scenario = bundle.scenario
    if max_time_s is None:  # the task's limit, not the (often shorter) training episodes: the mission as set
        from toolkit.spec import scenario_max_time

        max_time_s = scenario_max_time(scenario)
    if not max_time_s > 0:
        raise ToolkitError(f"--max-time must be positive, got {max_time_s}")
    # the champion's control period (its run spec), so it is judged at the rate it was evolved for
    control_dt = float(((bundle.spec or {}).get("env") or {}).get("control_dt") or 0.1)
    spec = EnvSpec(scenario, bundle.layout, max_time_s=float(max_time_s), control_dt=control_dt)
    seeds = heldout_seeds(seed, trials)
    tasks = [(bundle.config_text, bundle.genome, s, i < keep_trajectories, baselines) for i, s in enumerate(seeds)]
    with GenomeEvaluator(bundle.config_text, spec, seeds_for=lambda g: [], workers=min(workers, trials)) as ev:
        results = map_trials(ev, run_trial, tasks, progress, desc=f"eval {scenario}")
    rows = {c: summarise([r[c] for r in results]) for c in CONTROLLERS if c == "champion" or c in baselines}
    return EvalReport(
        champion_path=str(champion_path),
        scenario=scenario,
        seed=seed,
        seeds=seeds,
        layout_name=str(bundle.layout.get("name", "?")),
        layout=bundle.layout,
        max_time_s=float(max_time_s),
        control_dt=control_dt,
        rows=rows,
        trials=results,
        champion_meta={
            "fitness": bundle.fitness,
            "seed": bundle.seed,
            "generations": bundle.generations,
            "command": bundle.command,
            "toolkit_version": bundle.toolkit_version,
            "nodes": len(bundle.genome.nodes),
            "enabled_connections": sum(1 for c in bundle.genome.connections.values() if c.enabled),
        },
    )


def check_eval_request(champion_path: str | Path, scenario: str | None, trials: int, workers: int,
                       seed: int) -> ChampionBundle:
    """The champion, once the numbers and the scenario asked for are known to be usable."""
    if trials < 1:
        raise ToolkitError(f"--trials must be at least 1, got {trials}")
    if workers < 1:
        raise ToolkitError(f"--workers must be at least 1, got {workers}")
    if seed < 0:
        raise ToolkitError(f"--seed must be non-negative, got {seed}")
    bundle = ChampionBundle.load(champion_path)
    if scenario is not None and scenario != bundle.scenario:
        raise ToolkitError(f"{champion_path}: champion was evolved for scenario {bundle.scenario!r}, not {scenario!r}")
    return bundle


def check_same_observations(bundle: ChampionBundle, path: str | Path, scenario: str, layout: dict[str, Any]) -> None:
    """A second bundle compares with the champion only on the same scenario and sensor layout."""
    if bundle.scenario != scenario:
        raise ToolkitError(f"{path}: champion was evolved for scenario {bundle.scenario!r}, not {scenario!r}")
    if bundle.layout != layout:
        raise ToolkitError(f"{path}: sensor layout {bundle.layout.get('name', '?')!r} differs from the "
                           f"champion's {layout.get('name', '?')!r}")


def add_champion_row(report: EvalReport, path: str | Path, name: str = "finetuned",
                     title: str = "NEAT + PPO (fine-tuned)", workers: int = 1,
                     progress: bool = False) -> dict[str, Any]:
    """Another champion bundle (e.g. `toolkit finetune`'s) as a row of `report`, on its very seeds.

    It must be for the report's scenario and read the same sensor layout, since rows compare only
    on the same observations; the first trial keeps its path when the report's does.
    """
    bundle = ChampionBundle.load(path)
    check_same_observations(bundle, path, report.scenario, report.champion_layout())
    spec = EnvSpec(report.scenario, bundle.layout, max_time_s=report.max_time_s, control_dt=report.control_dt)
    keep = [i == 0 and "trajectory" in t["champion"] for i, t in enumerate(report.trials)]
    tasks = [(bundle.config_text, bundle.genome, s, k, ()) for s, k in zip(report.seeds, keep, strict=True)]
    with GenomeEvaluator(bundle.config_text, spec, seeds_for=lambda g: [], workers=min(workers, len(tasks))) as ev:
        results = map_trials(ev, run_trial, tasks, progress, desc=f"eval {name}")
    return report.add_row(name, title, [r["champion"] for r in results])


def write_json(report: EvalReport, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_json(), indent=1, allow_nan=False, default=_json_default) + "\n")
    return path


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def plot_trajectories(report: EvalReport, path: str | Path, trial: int = 0) -> Path:
    """Every controller's path on the map of one held-out trial (walls, debris, targets, fire, start)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    t = report.trials[trial]
    if "trajectory" not in t["champion"]:
        raise ToolkitError(f"trial {trial} was run without trajectories")
    spec = EnvSpec(report.scenario, report.champion_layout(), max_time_s=report.max_time_s,
                   control_dt=report.control_dt)
    env = spec.make()
    try:
        env.reset(seed=t["seed"])
        world = getattr(env.unwrapped, "world", None)
        space = getattr(env.unwrapped, "space", None)
        fig, ax = plt.subplots(figsize=(9, 7), dpi=110)
        if world is not None:
            _draw_world(ax, world, mpatches)
        elif space is not None:
            _draw_space(ax, space)
        colours = {"champion": "tab:blue", "heuristic": "tab:orange", "planner": "tab:gray"}
        spare = iter(["tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"])
        names = report.controllers
        first = np.asarray(t["champion"]["trajectory"], dtype=np.float64)
        if len(first):
            ax.plot(first[0, 0], first[0, 1], "ko", ms=6, mec="white", label="start / exit", zorder=40)
        for rank, name in enumerate(names):
            if name not in colours:
                colours[name] = next(spare, "black")
            if "trajectory" not in t[name]:
                continue
            rec = t[name]
            xy = np.asarray(rec["trajectory"], dtype=np.float64)
            if len(xy) == 0:
                continue
            # Earlier rows (the champion first) are drawn on top and wider: a failing champion's short
            # path used to vanish under the baselines' lines and the start marker.
            z = 10 + 2 * (len(names) - rank)
            outcome = "success" if rec["success"] else "fail"
            ax.plot(xy[:, 0], xy[:, 1], color=colours[name], lw=2.4 if rank == 0 else 1.4, alpha=0.95, zorder=z,
                    label=(f"{report.title(name)}: {outcome} after {rec['time_s']:.0f} s, reward "
                           f"{rec['fitness']:.0f}, {rec['collisions']} coll."))
            ax.plot(xy[-1, 0], xy[-1, 1], marker="X", color=colours[name], mec="white", mew=1.0,
                    ms=11 if rank == 0 else 9, ls="none", zorder=z + 1)
        if world is not None:
            for colour, alpha, text in (("tab:green", 0.3, "target room"), ("tab:red", 0.25, "fire"),
                                        ("saddlebrown", 0.7, "debris")):
                ax.add_patch(mpatches.Rectangle((0, 0), 0, 0, color=colour, alpha=alpha, lw=0, label=text))
            ax.plot([], [], color="purple", ls=":", label="moving obstacle path")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        # --seed is what the user typed; the map's own seed is derived from it (heldout_seeds).
        ax.set_title(f"{report.scenario}: held-out map {trial + 1} of {len(report.seeds)} for --seed {report.seed} "
                     f"(map seed {t['seed']}), {report.max_time_s:g} s episodes")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8, frameon=False)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
    finally:
        env.close()
    return path


def _rect_patch(mpatches: Any, r: Any, **kw: Any) -> Any:
    return mpatches.Rectangle((r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, **kw)


def _draw_world(ax: Any, world: Any, mpatches: Any) -> None:
    for r in getattr(world, "hazards", []):
        ax.add_patch(_rect_patch(mpatches, r, color="tab:red", alpha=0.25, lw=0))
    for i, r in enumerate(getattr(world, "targets", [])):
        ax.add_patch(_rect_patch(mpatches, r, color="tab:green", alpha=0.3, lw=0))
        ax.text(*r.centre, f"T{i}", ha="center", va="center", fontsize=8, color="darkgreen")
    sz = getattr(world, "start_zone", None)
    if sz is not None:
        ax.add_patch(_rect_patch(mpatches, sz, fill=False, ec="black", ls="--", lw=1))
    for r in getattr(world, "debris", []):
        ax.add_patch(_rect_patch(mpatches, r, color="saddlebrown", alpha=0.7, lw=0))
    walls = np.asarray(getattr(world, "walls", np.zeros((0, 4))))
    for ax_, ay, bx, by in walls:
        ax.plot([ax_, bx], [ay, by], color="black", lw=1.5)
    for ob in getattr(world, "obstacles", []):
        xs = [ob.a[0], ob.b[0]]
        ys = [ob.a[1], ob.b[1]]
        ax.plot(xs, ys, color="purple", lw=1, ls=":", alpha=0.8)
    ax.set_xlim(-1, float(world.width) + 1)
    ax.set_ylim(-1, float(world.height) + 1)


def _draw_space(ax: Any, space: Any) -> None:
    import pymunk

    for shape in space.shapes:
        if shape.body.body_type != pymunk.Body.STATIC:
            continue
        if isinstance(shape, pymunk.Segment):
            a = shape.body.local_to_world(shape.a)
            b = shape.body.local_to_world(shape.b)
            ax.plot([a.x, b.x], [a.y, b.y], color="black", lw=1.5)
        elif isinstance(shape, pymunk.Poly):
            pts = [shape.body.local_to_world(v) for v in shape.get_vertices()]
            pts.append(pts[0])
            ax.plot([p.x for p in pts], [p.y for p in pts], color="black", lw=1)

