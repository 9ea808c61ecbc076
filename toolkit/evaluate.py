"""`toolkit eval`: a champion against the baselines on held-out layouts (the research's Table 1).

Held-out means the maps come from a seed space training and validation never draw from
(`toolkit.seeds`): `maps="report"` (the default, `report_seeds`, the maps a result is reported on)
or `maps="screening"` (`screening_seeds`, the maps that choose between candidates, so that the
report maps stay unseen by every choice). Champion and baselines run on the *same* seeds, so the
rows differ only by the controller.

Engines (`engine`): "batch" (default) runs the champion's episodes on all maps of a row at once on
`sim.batch.BatchEngine` (one env per map, all networks in one native call per step, as
`toolkit.lockstep` does for evolution); "reference" runs them one by one through
`run_policy_episode`. The engine is bit-exact, so the JSON is the same either way except the
`engine` / `row_engines` fields. The baselines are Python controllers and always run on the
reference path (`row_engines` says so).

Two baselines (`sim.baselines`):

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
from toolkit.evaluators import EnvSpec, GenomeEvaluator, NetworkPolicy, run_policy_episode
from toolkit.failures import format_taxonomy, taxonomy
from toolkit.seeds import MAP_BLOCKS, map_seeds, seed_globals, spent_warning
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
ENGINES = ("batch", "reference")  # `--engine`: the champion rows' episodes all at once, or one by one
DEFAULT_ENGINE = "batch"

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
              baselines: tuple[str, ...] = DEFAULT_BASELINES, champion: bool = True) -> dict[str, Any]:
    """Champion and the chosen baselines on one held-out seed (module-level so pool workers can run it).

    `champion` False runs only the baselines (the batch engine ran the champion's episodes already).
    """
    from sim.baselines import make_baseline
    from toolkit.neat_config import config_from_text

    config = _CONFIG_CACHE.get(config_text)
    if config is None:
        config = _CONFIG_CACHE.setdefault(config_text, config_from_text(config_text))
    trial: dict[str, Any] = {"seed": int(seed)}
    if champion:
        result = run_policy_episode(env, NetworkPolicy(genome, config), seed)
        trial["champion"] = _episode_record(result, keep_trajectory)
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


def _info_record(info: dict[str, Any], steps: int, poses: list[Any] | None) -> dict[str, Any]:
    """`_episode_record` of the episode whose last step returned `info` (the batch engine's path).

    The same fields from the same info entries as `sim.episode.run_episode` reads, so a record is
    the reference's bit for bit.
    """
    rec = {
        "success": bool(info["success"]),
        "targets_visited": int(info["targets_visited"]),
        "num_targets": int(info["num_targets"]),
        "collisions": int(info["collisions"]),
        "time_s": float(info["sim_time"]),
        "area_explored": float(info["area_explored"]),
        "fitness": float(info["fitness"]),
        "steps": int(steps),
        "terms": {k: float(v) for k, v in dict(info["fitness_terms"]).items()},
    }
    if poses is not None:
        rec["trajectory"] = np.asarray(poses, dtype=np.float64).reshape(-1, 3)[:, :3].tolist()
    return rec


def run_champion_batch(env: Any, spec: EnvSpec, config_text: str, genome: Any, seeds: list[int],
                       keep: list[bool], on_done: Callable[[int], Any] | None = None) -> list[dict[str, Any]]:
    """The champion on every map of `seeds` at once: one env per map, one `BatchEngine` step for all.

    Why: a row's maps are independent episodes of one genome, so they batch like a population's
    (`toolkit.lockstep`): all networks in one native call per step (`LockstepNetworks`, one fresh
    network per map, as `NetworkPolicy` is per trial) and physics, LIDAR and observations of all
    rovers in one native call each. Maps whose trajectory is kept (`keep`) need every step's pose,
    so they run on `BatchEngine.step` (per-step infos); the others on `step_lean` (no per-step
    info, only each episode's last). Records are `run_trial`'s champion records bit for bit (the
    engine is exact; every env is reset with its map seed after `seed_globals`, as
    `run_policy_episode` does). `env` (the evaluator's) is the first map's env; `on_done(k)` is
    called as k more episodes end (the progress bar, in-process only). Module-level for pool workers.
    """
    from toolkit.neat_config import config_from_text

    n = len(seeds)
    if n == 0:
        return []
    config = _CONFIG_CACHE.get(config_text)
    if config is None:
        config = _CONFIG_CACHE.setdefault(config_text, config_from_text(config_text))
    own = [spec.make() for _ in range(n - 1)]
    envs = [env, *own]
    records: list[dict[str, Any] | None] = [None] * n
    try:
        for group, lean in (([i for i in range(n) if keep[i]], False), ([i for i in range(n) if not keep[i]], True)):
            if group:
                out = _batch_group([envs[i] for i in group], config, genome, [seeds[i] for i in group], lean, on_done)
                for i, rec in zip(group, out, strict=True):
                    records[i] = rec
    finally:
        for e in own:
            e.close()
    return [r for r in records if r is not None]


def _batch_group(envs: list[Any], config: Any, genome: Any, seeds: list[int], lean: bool,
                 on_done: Callable[[int], Any] | None) -> list[dict[str, Any]]:
    """`run_champion_batch` for one engine: every map of `seeds`, with poses unless `lean`."""
    from sim.batch import BatchEngine  # lazy: sim registers the Gymnasium envs on import
    from toolkit.lockstep import LockstepNetworks

    n = len(seeds)
    nets = LockstepNetworks.from_genomes([genome] * n, config)
    engine = BatchEngine(envs)
    obs = np.empty((n, nets.num_inputs), dtype=np.float64)
    poses: list[list[Any]] = [[] for _ in range(n)]  # (lean: left empty, no per-step pose)
    for g, seed in enumerate(seeds):
        seed_globals(int(seed))
        first, info = engine.reset(g, seed=int(seed))
        obs[g] = first
        if not lean:
            poses[g].append(info["pose"])
    if not config.genome_config.feed_forward:
        nets.reset()  # NetworkPolicy.reset at the episode start (fresh networks are reset anyway)
    running = list(range(n))
    nets.select(running)
    steps = [0] * n
    records: list[dict[str, Any] | None] = [None] * n
    full = np.zeros((n, 2), dtype=np.float64)
    while running:
        actions = np.clip(nets.activate(obs), -1.0, 1.0).reshape(len(running), 2)
        full[running] = actions
        ended: list[int] = []
        if lean:
            res = engine.step_lean(full)
            for r, g in enumerate(running):
                steps[g] += 1
                if res.terminated[g] or res.truncated[g]:
                    ended.append(r)
                    records[g] = _info_record(res.infos[g], steps[g], None)
        else:
            full_res = engine.step(full)
            for r, g in enumerate(running):
                info = full_res.infos[g]
                steps[g] += 1
                poses[g].append(info["pose"])
                if full_res.terminated[g] or full_res.truncated[g]:
                    ended.append(r)
                    records[g] = _info_record(info, steps[g], poses[g])
                else:
                    obs[r] = full_res.obs[g]
        if ended:
            alive = np.ones(len(running), dtype=bool)
            alive[ended] = False
            running = [g for g, a in zip(running, alive.tolist(), strict=True) if a]
            nets.select(running)
            if not lean:
                obs = np.ascontiguousarray(obs[alive])
            if on_done is not None:
                on_done(len(ended))
        if lean and running:
            obs = np.ascontiguousarray(res.obs[running])  # the engine's buffer: rows of the rovers still running
    return [r for r in records if r is not None]


def _chunks(items: list[Any], parts: int) -> list[list[Any]]:
    """`items` in `parts` contiguous, near-equal, non-empty slices, in order."""
    parts = max(1, min(parts, len(items)))
    size, extra = divmod(len(items), parts)
    out, start = [], 0
    for i in range(parts):
        stop = start + size + (1 if i < extra else 0)
        out.append(items[start:stop])
        start = stop
    return out


def champion_episodes(ev: GenomeEvaluator, spec: EnvSpec, config_text: str, genome: Any, seeds: list[int],
                      keep: list[bool], engine: str, progress: bool = False,
                      desc: str = "eval") -> list[dict[str, Any]]:
    """The champion's episode record on each of `seeds` (in order), on `engine`.

    batch: the maps split into one contiguous chunk per worker, each chunk one `run_champion_batch`;
    reference: one `run_trial` per map. Both give the same records.
    """
    if engine == "reference":
        tasks = [(config_text, genome, s, k, ()) for s, k in zip(seeds, keep, strict=True)]
        return [r["champion"] for r in map_trials(ev, run_trial, tasks, progress, desc=desc)]
    if engine != "batch":
        raise ToolkitError(f"--engine: unknown {engine!r} (choose from {', '.join(ENGINES)})")
    chunks = _chunks(list(range(len(seeds))), ev.workers)
    tasks = [(spec, config_text, genome, [seeds[i] for i in c], [keep[i] for i in c]) for c in chunks]
    if not progress:
        parts = ev.map_env(run_champion_batch, tasks)
    else:
        from tqdm import tqdm

        ev.start()
        with tqdm(total=len(seeds), desc=desc, unit="map", dynamic_ncols=True, leave=False, file=sys.stderr) as bar:
            if ev.workers > 1:
                parts = []
                for part in _imap(ev, run_champion_batch, tasks):
                    parts.append(part)
                    bar.update(len(part))
            else:  # in-process: the bar moves as each episode ends
                parts = ev.map_env(run_champion_batch, [(*t, bar.update) for t in tasks])
    return [rec for part in parts for rec in part]


def _imap(ev: GenomeEvaluator, func: Callable[..., Any], tasks: list[tuple[Any, ...]]) -> Any:
    """`ev.map_env(func, tasks)` as results come in (the pool's ordered imap), for a progress bar."""
    from toolkit import evaluators

    pool = getattr(ev, "_pool", None)
    worker_call = getattr(evaluators, "_worker_call", None)
    if pool is None or worker_call is None:
        yield from ev.map_env(func, tasks)
        return
    yield from pool.imap(worker_call, [(func, tuple(t)) for t in tasks], chunksize=1)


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
    maps: str = "report"  # the seed space `seed` picks from (toolkit.seeds.MAP_BLOCKS)
    engine: str = DEFAULT_ENGINE  # what the champion rows ran on (`--engine`)
    row_engines: dict[str, str] = field(default_factory=dict)  # per row: "batch" or "reference"

    @property
    def spent(self) -> str | None:
        """Why this report's block is spent for choosing (`toolkit.seeds.SPENT_REPORT_BLOCKS`), or None."""
        return spent_warning(self.maps, self.seed)

    def heading(self, limit: str | None = None) -> str:
        """The table's title: which maps (space, block, count), how long (`limit`: why), which layout, which engine."""
        engines = sorted(set(self.row_engines.get(c, "reference") for c in self.controllers))
        per_row = ", ".join(f"{c} {self.row_engines.get(c, 'reference')}" for c in self.controllers)
        return (f"{self.scenario}: {len(self.seeds)} {self.maps} maps (--maps {self.maps} --seed {self.seed}), "
                f"{self.max_time_s:g} s episodes{f' ({limit})' if limit else ''}, layout {self.layout_name}, engine "
                + (engines[0] if len(engines) == 1 else f"{self.engine} ({per_row})"))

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

    def add_row(self, name: str, title: str, episodes: list[dict[str, Any]],
                engine: str = "reference") -> dict[str, Any]:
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
        self.row_engines[name] = engine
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
            "maps": self.maps,  # which seed space `seed` picked from: report or screening (toolkit.seeds)
            **({"spent": self.spent} if self.spent else {}),
            "heldout_seeds": self.seeds,
            "trials": len(self.seeds),
            "max_time_s": self.max_time_s,
            "control_dt": self.control_dt,
            "engine": self.engine,  # --engine; the rows' own in row_engines (baselines: reference)
            "row_engines": {c: self.row_engines.get(c, "reference") for c in self.controllers},
            "columns": [key for key, _ in COLUMNS],
            "column_titles": {key: title for key, title in COLUMNS},
            "extra_columns": extra,  # the scenario's target count: rows' targets_mean / targets_sd
            "controllers": self.controllers,
            "row_titles": {c: self.title(c) for c in self.controllers},
            "rows": self.rows,
            # exact McNemar per row vs the champion: a_only = maps only the champion succeeded on
            "paired_tests": self.paired_tests(),
            # failed episodes by class (stuck, crashed, no_return, partial, nothing): toolkit.failures
            "failures": self.failures() if self.trials else {},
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
        if self.trials:
            lines += ["", format_taxonomy(self.failures(), {c: self.title(c) for c in self.controllers},
                                          len(self.trials))]
        return "\n".join(lines)

    def failures(self) -> dict[str, dict[str, int]]:
        """{row: {failure class: episodes}} (toolkit.failures): why the failed episodes failed."""
        return {c: taxonomy([t[c] for t in self.trials], self.scenario, self.max_time_s, self.control_dt)
                for c in self.controllers}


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
    maps: str = "report",
    engine: str = DEFAULT_ENGINE,
) -> EvalReport:
    """Run the champion and `baselines` on `trials` held-out seeds; the first `keep_trajectories` keep paths.

    `maps` picks the seed space (report: the maps results are reported on; screening: the maps
    choices are made on), `seed` the block in it. `engine` runs the champion's episodes all at
    once ("batch") or one by one ("reference"): the same records either way. `progress` draws a
    bar of finished maps on stderr (`toolkit eval` turns it on on a terminal).
    """
    baselines = tuple(baselines)
    unknown = [b for b in baselines if b not in BASELINES]
    if unknown:
        raise ToolkitError(f"unknown baseline {', '.join(unknown)} (choose from {', '.join(BASELINES)})")
    bundle = check_eval_request(champion_path, scenario, trials, workers, seed, maps=maps, engine=engine)
    scenario = bundle.scenario
    if max_time_s is None:  # the task's limit, not the (often shorter) training episodes: the mission as set
        from toolkit.spec import scenario_max_time

        max_time_s = scenario_max_time(scenario)
    if not max_time_s > 0:
        raise ToolkitError(f"--max-time must be positive, got {max_time_s}")
    # the champion's control period (its run spec), so it is judged at the rate it was evolved for
    control_dt = float(((bundle.spec or {}).get("env") or {}).get("control_dt") or 0.1)
    spec = EnvSpec(scenario, bundle.layout, max_time_s=float(max_time_s), control_dt=control_dt)
    seeds = map_seeds(maps, seed, trials)
    keep = [i < keep_trajectories for i in range(trials)]
    with GenomeEvaluator(bundle.config_text, spec, seeds_for=lambda g: [], workers=min(workers, trials)) as ev:
        if engine == "reference":  # as before the batch engine: champion and baselines trial by trial
            tasks = [(bundle.config_text, bundle.genome, s, k, baselines) for s, k in zip(seeds, keep, strict=True)]
            results = map_trials(ev, run_trial, tasks, progress, desc=f"eval {scenario}")
        else:
            champ = champion_episodes(ev, spec, bundle.config_text, bundle.genome, seeds, keep, engine,
                                      progress, desc=f"eval {scenario}")
            results = [{"seed": int(s), "champion": c} for s, c in zip(seeds, champ, strict=True)]
            if baselines:  # Python controllers: the reference path, trial by trial
                tasks = [(bundle.config_text, bundle.genome, s, k, baselines, False)
                         for s, k in zip(seeds, keep, strict=True)]
                for trial, base in zip(results, map_trials(ev, run_trial, tasks, progress,
                                                           desc=f"eval {scenario} baselines"), strict=True):
                    trial.update({k: v for k, v in base.items() if k != "seed"})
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
        maps=maps,
        engine=engine,
        row_engines={c: engine if c == "champion" else "reference" for c in rows},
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
                       seed: int, maps: str = "report", engine: str = DEFAULT_ENGINE) -> ChampionBundle:
    """The champion, once the numbers, the maps, the engine and the scenario asked for are known to be usable."""
    if maps not in MAP_BLOCKS:
        raise ToolkitError(f"--maps: unknown {maps!r} (choose from {', '.join(MAP_BLOCKS)})")
    if engine not in ENGINES:
        raise ToolkitError(f"--engine: unknown {engine!r} (choose from {', '.join(ENGINES)})")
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
                     progress: bool = False, engine: str | None = None) -> dict[str, Any]:
    """Another champion bundle (e.g. `toolkit finetune`'s) as a row of `report`, on its very seeds.

    It must be for the report's scenario and read the same sensor layout, since rows compare only
    on the same observations; the first trial keeps its path when the report's does. `engine`
    (default: the report's) as for the champion row.
    """
    engine = report.engine if engine is None else engine
    bundle = ChampionBundle.load(path)
    check_same_observations(bundle, path, report.scenario, report.champion_layout())
    spec = EnvSpec(report.scenario, bundle.layout, max_time_s=report.max_time_s, control_dt=report.control_dt)
    keep = [i == 0 and "trajectory" in t["champion"] for i, t in enumerate(report.trials)]
    seeds = list(report.seeds)
    with GenomeEvaluator(bundle.config_text, spec, seeds_for=lambda g: [], workers=min(workers, len(seeds))) as ev:
        episodes = champion_episodes(ev, spec, bundle.config_text, bundle.genome, seeds, keep, engine,
                                     progress, desc=f"eval {name}")
    return report.add_row(name, title, episodes, engine=engine)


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
        # --maps/--seed is what the user typed; the map's own seed is derived from it (toolkit.seeds).
        ax.set_title(f"{report.scenario}: {report.maps} map {trial + 1} of {len(report.seeds)} for --maps "
                     f"{report.maps} --seed {report.seed} (map seed {t['seed']}), {report.max_time_s:g} s episodes")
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

