"""`toolkit evolve`: a seeded neat-python run in the simulator, with its complete record on disk.

A run is described by a `toolkit.spec.RunSpec` (env, sensor layout, search features, neat-python
overrides, run control). A run directory holds everything needed to audit or continue it:

    spec.toml        the run's spec, every field (`toolkit evolve DIR/spec.toml --out NEW` reruns it)
    config.ini       the exact neat-python config text used (shipped file + the spec's items)
    layout.json      the sensor layout (what each network input means)
    run.json         the spec's record, the invocation (workers, out), a command line and versions; with
                     --init-from, the champion it started from (and what role matching dropped)
    stats.csv        one row per generation: best/mean/stdev fitness, species, sizes, timing, seeds
    fitness.png      best / mean / champion fitness per generation
    champion.pkl     the best genome so far as a champion bundle (rewritten atomically as it improves)
    checkpoints/     neat-python checkpoints (`--resume` continues from any of them)

Determinism: the run seed seeds neat-python (`Population(config, seed=...)`) and derives the episode
seeds of every generation; evaluation is a pure function of (genome, config, seeds) and results are
assigned in genome order (see `toolkit.evaluators`), so the champion does not depend on `--workers`,
and resuming from a checkpoint continues exactly as the uninterrupted run would have.

`run.generations` is the total for the run: resuming a checkpoint of generation k runs N - k more.
The champion is the genome with the best validation score (or training fitness with validation
off) seen in any generation; `toolkit eval` then measures it on held-out seeds.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import neat
from neat.reporting import BaseReporter

from toolkit import __version__, neat_speedups
from toolkit.bundle import ChampionBundle
from toolkit.checkpoints import RunCheckpointer, restore_checkpoint
from toolkit.errors import ToolkitError
from toolkit.evaluators import EnvSpec, GenomeEvaluator
from toolkit.features import (
    InputMask,
    Reinjector,
    StagnationBoost,
    checked_neat_overrides,
    evaluate_detailed,
    initial_innovations,
    parse_ignored_inputs,
)
from toolkit.neat_config import config_from_text, render_config
from toolkit.novelty import NoveltySearch
from toolkit.seeds import training_seeds, validation_seeds
from toolkit.spec import BY_KW, RunSpec, SensorSettings, from_kwargs, from_legacy, kw_value
from toolkit.spec import scenario_max_time as scenario_max_time  # noqa: F401  (its old home; toolkit.rl imports it)
from toolkit.transfer import seed_population

STATS_COLUMNS = [
    "generation",
    "best_fitness",
    "mean_fitness",
    "stdev_fitness",
    "num_species",
    "best_genome_key",
    "best_nodes",
    "best_connections",
    "champion_fitness",
    "validation_fitness",
    "eval_seconds",
    "generation_seconds",
    "env_steps",
    "env_steps_per_s",
    "episode_seeds",
]

# Extra stats.csv columns, written only when a feature is on (a plain run's stats.csv is unchanged).
FEATURE_COLUMNS = ["objective_best", "objective_mean", "novelty_best", "novelty_mean", "archive_size",
                   "reinjected", "conn_add_prob", "node_add_prob", "boost_left"]


class EvolveOptions:
    """One invocation: a `RunSpec` plus what does not change the result (where, how many workers).

    `EvolveOptions(out, spec)` is the form the command uses. The old keyword form,
    `EvolveOptions(out=..., pop=8, max_time_s=10.0, novelty=True)`, still works: each keyword is a
    spec field's declared `kw` (`toolkit.spec.from_kwargs`), so there is no second list of options,
    and reading `opts.max_time_s` reads the spec.
    """

    def __init__(self, out: str | Path, spec: RunSpec | None = None, *, workers: int = 1, checkpoint_every: int = 1,
                 resume: str | Path | None = None, progress: bool = True, fast_neat: bool = True,
                 **fields: Any) -> None:
        self.out = Path(out)
        self.spec = from_kwargs(spec, **fields) if fields or spec is None else spec.validate()
        self.workers = workers
        self.checkpoint_every = checkpoint_every
        self.resume = Path(resume) if resume is not None else None
        self.progress = progress
        # neat-python's reproduction with toolkit.neat_speedups: the same offspring bit for bit,
        # ~17x less bookkeeping at 730 inputs. Off only to compare against stock neat-python.
        self.fast_neat = fast_neat

    def __getattr__(self, name: str) -> Any:
        if name not in BY_KW or name.startswith("_"):
            raise AttributeError(name)
        return kw_value(self.__dict__["spec"], name)

    def command(self) -> str:
        """A command line that reproduces this run (written into run.json and the bundle)."""
        words = self.spec.command(self.out, self.workers)
        return words + (f" --resume {self.resume}" if self.resume is not None else "")


@dataclass
class EvolveResult:
    """What a finished run produced (paths and headline numbers)."""

    out: Path
    champion: ChampionBundle
    champion_path: Path
    generations: int
    rows: list[dict[str, Any]] = field(default_factory=list)  # every generation of the run, resumed ones too
    seconds: float = 0.0
    new_generations: int = 0

    @property
    def this_run(self) -> list[dict[str, Any]]:
        """Rows evaluated by this invocation (after a resume, only the new generations)."""
        return self.rows[len(self.rows) - self.new_generations:] if self.new_generations else []

    @property
    def env_steps(self) -> int:
        return sum(int(r["env_steps"]) for r in self.this_run)

    @property
    def env_steps_per_s(self) -> float:
        """Env steps per second of evaluation wall time, all workers together."""
        eval_s = sum(float(r["eval_seconds"]) for r in self.this_run)
        return self.env_steps / eval_s if eval_s > 0 else 0.0

    @property
    def seconds_per_generation(self) -> float:
        rows = self.this_run
        return sum(float(r["generation_seconds"]) for r in rows) / max(1, len(rows))


def make_layout_for(sensors: SensorSettings, scenario: str) -> Any:
    """The sim's sensor layout for the spec's `sensors` table (`lidar_sectors` 0 = all rays)."""
    from sim.layout import make_layout  # lazy: importing sim registers the Gymnasium envs (~130 ms)

    try:
        return make_layout(scenario, lidar_sectors=None if sensors.lidar_sectors == 0 else sensors.lidar_sectors,
                           goal_mode=sensors.goal_mode, lidar_range_m=sensors.lidar_range,
                           lidar_encoding=sensors.lidar_encoding, pooled_beacons=sensors.pooled_beacons,
                           home_vector=sensors.home_vector, mission_clock=sensors.mission_clock,
                           targets_left=sensors.targets_left)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None


class RunReporter(BaseReporter):
    """Per generation: tells the evaluator which seeds to use, writes stats.csv, keeps the champion.

    Not pickled into checkpoints (see `toolkit.checkpoints`), so it may hold a progress bar and files.
    """

    def __init__(self, run: _Run, start_generation: int, total: int, progress: bool) -> None:
        self.run = run
        self.generation = start_generation
        self.t_start = time.perf_counter()
        self.bar = None
        if progress:
            from tqdm import tqdm  # lazy: only runs with a progress bar pay for it

            self.bar = tqdm(total=total, initial=start_generation, desc="evolve", unit="gen", dynamic_ncols=True,
                            file=sys.stderr)

    def start_generation(self, generation: int) -> None:
        self.generation = generation
        self.run.evaluator.generation = generation
        self.t_start = time.perf_counter()
        self.t_eval = time.perf_counter()

    def post_evaluate(self, config: Any, population: dict[int, Any], species: Any, best_genome: Any) -> None:
        eval_s = time.perf_counter() - self.t_eval
        fits = [g.fitness for g in population.values()]
        mean = sum(fits) / len(fits)
        stdev = math.sqrt(sum((f - mean) ** 2 for f in fits) / len(fits))
        validation = self.run.offer_champion(best_genome, self.generation, population)
        extra = self.run.feature_cells(config, self.generation, population) if self.run.columns != STATS_COLUMNS else {}
        steps = self.run.evaluator.last_steps
        row = {
            "generation": self.generation,
            "best_fitness": best_genome.fitness,
            "mean_fitness": mean,
            "stdev_fitness": stdev,
            "num_species": len(species.species),
            "best_genome_key": best_genome.key,
            "best_nodes": len(best_genome.nodes),
            "best_connections": sum(1 for c in best_genome.connections.values() if c.enabled),
            "champion_fitness": self.run.champion_fitness,
            "validation_fitness": validation,
            "eval_seconds": round(eval_s, 4),
            "generation_seconds": None,  # filled at end_generation
            "env_steps": steps,
            "env_steps_per_s": round(steps / eval_s, 1) if eval_s > 0 else 0.0,
            "episode_seeds": ";".join(str(s) for s in self.run.evaluator.last_seeds),
        }
        row.update(extra)
        self.pending = row
        if self.bar is not None:
            self.bar.set_postfix(best=f"{best_genome.fitness:.1f}", mean=f"{mean:.1f}", species=len(species.species),
                                 champ=f"{self.run.champion_fitness:.1f}", refresh=False)

    def end_generation(self, config: Any, population: dict[int, Any], species_set: Any) -> None:
        row = self.pending
        row["generation_seconds"] = round(time.perf_counter() - self.t_start, 4)
        self.run.append_row(row)
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _Run:
    """State shared by the reporter and the checkpointer of one run."""

    def __init__(self, opts: EvolveOptions, config_text: str, layout: dict[str, Any], evaluator: GenomeEvaluator,
                 meta: dict[str, Any]) -> None:
        self.opts = opts
        self.spec = opts.spec
        self.config_text = config_text
        self.layout = layout
        self.evaluator = evaluator
        self.meta = meta  # shared with RunCheckpointer: champion travels inside every checkpoint
        self.rows: list[dict[str, Any]] = []
        self.champion_genome: Any = None
        self.champion_fitness = -math.inf
        self.champion_generation = -1
        self.generations_done = 0
        champ = meta.get("champion")
        if champ:
            self.champion_genome = champ["genome"]
            self.champion_fitness = float(champ["fitness"])
            self.champion_generation = int(champ["generation"])
        self.champion_path = opts.out / "champion.pkl"
        self.stats_path = opts.out / "stats.csv"
        self.columns = STATS_COLUMNS + FEATURE_COLUMNS if self.spec.any_feature() else STATS_COLUMNS
        # Features (None / empty when off): objective fitness per genome key of the current generation
        # (set by _FeatureFitness when neat's fitness is not the objective), novelty per key, boost, log.
        self.exclude: tuple[str, ...] = () if self.spec.env.shaping.exploration else ("exploration",)
        self.objective: dict[int, float] | None = None
        self.novelty: dict[int, float] = {}
        self.archive_size = 0
        self.boost: Any = None
        self.reinjected: dict[int, int] = {}

    def objective_of(self, genome: Any) -> float:
        """The genome's objective fitness (neat's fitness unless novelty replaced it)."""
        if self.objective is not None and genome.key in self.objective:
            return self.objective[genome.key]
        return float(genome.fitness)

    def score(self, genomes: list[Any], seeds: list[int]) -> list[float]:
        """Objective fitness of `genomes` on `seeds` (validation maps)."""
        if self.exclude:
            return [float(f) for f, _s, _d in evaluate_detailed(self.evaluator, self.config_text, genomes, seeds,
                                                                 self.exclude)]
        return [float(f) for f, _steps in self.evaluator.evaluate(genomes, seeds)]

    def feature_cells(self, config: Any, generation: int, population: dict[int, Any]) -> dict[str, Any]:
        """The FEATURE_COLUMNS cells of one generation's stats row (and the stagnation boost's decision)."""
        objs = [self.objective_of(g) for g in population.values()]
        cells: dict[str, Any] = {
            "objective_best": max(objs),
            "objective_mean": sum(objs) / len(objs),
            "novelty_best": max(self.novelty.values()) if self.novelty else None,
            "novelty_mean": sum(self.novelty.values()) / len(self.novelty) if self.novelty else None,
            "archive_size": self.archive_size if self.novelty else None,
            "reinjected": self.reinjected.get(generation, 0),
        }
        gc = config.genome_config
        if self.boost is not None:
            cells.update(self.boost.update(gc, generation, self.champion_fitness))
        else:
            cells.update(conn_add_prob=gc.conn_add_prob, node_add_prob=gc.node_add_prob, boost_left=0)
        return cells

    def offer_champion(self, genome: Any, generation: int, population: dict[int, Any]) -> float | None:
        """Keep the best genome so far (ties keep the earlier one, like neat-python).

        With validation on, "best" is the mean fitness over the run's fixed validation maps of the
        generation's top training genomes; returns that generation's best validation fitness.
        The validation episodes never touch neat-python's random stream, so they do not change
        the course of evolution, only which genome is kept.
        """
        self.generations_done = generation + 1
        if self.objective is not None:  # novelty: neat's "best" is the most novel, the champion is the best objective
            genome = max(population.values(), key=lambda g: (self.objective_of(g), -g.key))
        score, validation = self.objective_of(genome), None
        run = self.spec.run
        if run.validation_episodes > 0:
            ranked = sorted(population.values(), key=self.objective_of, reverse=True)
            candidates = ranked[: run.validation_candidates]
            seeds = validation_seeds(run.seed, run.validation_episodes)
            scores = self.score(candidates, seeds)
            best = max(range(len(candidates)), key=lambda i: (scores[i], -i))
            genome, score = candidates[best], scores[best]
            validation = score
        if score > self.champion_fitness:
            self.champion_genome = copy.deepcopy(genome)
            self.champion_fitness = score
            self.champion_generation = generation
            self.meta["champion"] = {"genome": self.champion_genome, "fitness": self.champion_fitness,
                                     "generation": generation}
            self.bundle().save(self.champion_path)
        elif not self.champion_path.exists():
            self.bundle().save(self.champion_path)
        return validation

    def bundle(self) -> ChampionBundle:
        return ChampionBundle(
            genome=self.champion_genome,
            config_text=self.config_text,
            layout=self.layout,
            scenario=self.spec.env.scenario,
            seed=self.spec.run.seed,
            fitness=self.champion_fitness,
            feed_forward=bool(config_from_text(self.config_text).genome_config.feed_forward),
            generations=self.generations_done,
            command=self.opts.command(),
            spec=self.spec.to_dict(),
        )

    def append_row(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        new = not self.stats_path.exists()
        with self.stats_path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            if new:
                w.writeheader()
            w.writerow(row)


def read_stats(path: str | Path) -> list[dict[str, Any]]:
    """stats.csv rows with numeric fields converted (for plots and tests)."""
    rows = []
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            out: dict[str, Any] = {}
            for k, v in r.items():
                if k == "episode_seeds":
                    out[k] = [int(s) for s in v.split(";") if s]
                elif k in ("generation", "num_species", "best_genome_key", "best_nodes", "best_connections",
                           "env_steps") or (k in ("archive_size", "reinjected", "boost_left") and v != ""):
                    out[k] = int(v)
                else:
                    out[k] = float(v) if v != "" else None  # e.g. validation_fitness with validation off
            rows.append(out)
    return rows


def plot_fitness(rows: list[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Fitness curve PNG (matplotlib Agg: works without a display)."""
    import matplotlib  # lazy: ~0.3 s, paid only when a plot is written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    gens = [r["generation"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    # novelty runs: neat's fitness is a scaled novelty mix; plot the objective (shaped reward) instead
    best, mean = ("objective_best", "objective_mean") if rows and rows[0].get("novelty_best") is not None else (
        "best_fitness", "mean_fitness")
    ax.plot(gens, [r[best] for r in rows], label="best of generation", marker=".")
    ax.plot(gens, [r[mean] for r in rows], label="population mean", marker=".")
    val = [r.get("validation_fitness") for r in rows]
    if any(v is not None for v in val):
        ax.plot(gens, [v if v is not None else float("nan") for v in val], label="best on validation maps",
                marker="x", linestyle=":")
    ax.plot(gens, [r["champion_fitness"] for r in rows], label="champion so far", linestyle="--")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (mean over episodes)")
    ax.set_title(title or "NEAT fitness")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def _check_out_dir(out: Path, resuming: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ToolkitError(f"--out {out} exists and is not a directory")
    if not resuming and out.is_dir() and any((out / n).exists() for n in ("stats.csv", "champion.pkl", "checkpoints")):
        raise ToolkitError(f"--out {out} already holds a run; choose a new directory or continue it with --resume")


def run_evolution(opts: EvolveOptions, make_evaluator: Callable[..., GenomeEvaluator] | None = None) -> EvolveResult:
    """Run (or resume) evolution as `opts.spec` says; returns the champion and the per-generation rows.

    On resume the checkpoint's spec is the experiment (the command refuses a different one before
    calling this); only `run.generations`, the run's total, comes from `opts`.
    `make_evaluator(config_text, spec, seeds_for, workers=...)` may supply another evaluator with
    `GenomeEvaluator`'s interface (e.g. `toolkit.dask_evaluator`); the default is the process pool.
    """
    for name in ("workers", "checkpoint_every"):
        if getattr(opts, name) < 1:
            raise ToolkitError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(opts, name)}")
    resuming = opts.resume is not None
    _check_out_dir(opts.out, resuming)

    if resuming:
        pop, meta = restore_checkpoint(opts.resume)
        spec = checkpoint_spec(meta).replace({"run.generations": opts.spec.run.generations}).validate()
        config_text = meta["config_text"]
        layout_dict = meta["layout"]
        meta["spec"] = spec.to_dict()
        start = pop.generation
        if start >= spec.run.generations:
            raise ToolkitError(f"checkpoint is at generation {start}; --generations {spec.run.generations} is already "
                               "done (it is the run's total, not the number of extra generations)")
    else:
        spec = opts.spec.resolved().validate()
        env, search = spec.env, spec.search
        layout = make_layout_for(spec.sensors, env.scenario)
        layout_dict = layout.to_dict()
        ignored = parse_ignored_inputs(search.ignore_inputs, layout.names) if search.ignore_inputs else ()
        config_text = render_config(env.scenario, num_inputs=layout.width, pop_size=spec.run.pop,
                                    overrides=checked_neat_overrides({k: dict(v) for k, v in spec.neat.items()}))
        config = config_from_text(config_text)
        init_from = search.transfer.init_from
        if init_from is not None and not Path(init_from).is_file():
            raise ToolkitError(f"--init-from {init_from}: no such champion file")
        pop = neat.Population(config, seed=spec.run.seed)
        start = 0
        meta = {"spec": spec.to_dict(), "config_text": config_text, "layout": layout_dict,
                "toolkit_version": __version__}
        if spec.any_feature():
            meta["feature_state"] = {"initial_innovations": initial_innovations(pop.reproduction.innovation_tracker)}
            if init_from is not None:
                meta["feature_state"]["transfer"] = seed_population(
                    pop, Path(init_from), layout_dict, min(search.transfer.clones, spec.run.pop),
                    feed_forward=bool(config.genome_config.feed_forward), match=search.transfer.match)
            if ignored:  # the first generation is evaluated without them too
                InputMask.for_layout(layout_dict, ignored).prune(pop.population)
    opts.spec = spec
    out = opts.out
    run_cfg = spec.run

    out.mkdir(parents=True, exist_ok=True)
    (out / "config.ini").write_text(config_text)
    (out / "layout.json").write_text(json.dumps(layout_dict, indent=1) + "\n")
    (out / "spec.toml").write_text(spec.to_toml(header="The run's spec, every field (toolkit.spec.RunSpec); "
                                                "docs/spec.md says what each one does."))
    run_info = {"spec": spec.to_dict(), "command": opts.command(), "out": str(out), "workers": opts.workers,
                "checkpoint_every": opts.checkpoint_every, "resume": str(opts.resume) if resuming else None,
                "fast_neat": opts.fast_neat, "toolkit_version": __version__, "neat_python_version": _neat_version(),
                "seed_scheme": "toolkit.seeds.training_seeds(seed, generation, episodes)"}
    transfer = meta.get("feature_state", {}).get("transfer")
    if transfer:  # where the first generation came from, and what role matching dropped
        run_info["transfer"] = transfer
    (out / "run.json").write_text(json.dumps(run_info, indent=1) + "\n")
    stats_path = out / "stats.csv"
    if resuming and stats_path.exists():  # drop rows the checkpoint does not include (they will be redone)
        kept = [r for r in _read_raw_rows(stats_path) if int(r["generation"]) < start]
        columns = STATS_COLUMNS + FEATURE_COLUMNS if spec.any_feature() else STATS_COLUMNS
        with stats_path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
    elif stats_path.exists():
        stats_path.unlink()

    env_spec = env_spec_of(spec, layout_dict)
    seeds_for = _SeedsFor(run_cfg.seed, run_cfg.episodes)
    t0 = time.perf_counter()
    factory = make_evaluator or GenomeEvaluator
    with factory(config_text, env_spec, seeds_for, workers=opts.workers) as evaluator:
        evaluator.start()
        run = _Run(opts, config_text, layout_dict, evaluator, meta)
        fitness_function = _install_features(spec, run, pop, meta, evaluator)
        reporter = RunReporter(run, start, run_cfg.generations, opts.progress)
        checkpointer = RunCheckpointer(out / "checkpoints", opts.checkpoint_every, meta)
        checkpointer.last_generation_checkpoint = start
        pop.add_reporter(reporter)
        pop.add_reporter(checkpointer)
        try:
            with neat_speedups.installed(opts.fast_neat):
                pop.run(fitness_function, run_cfg.generations - start)
        except neat.population.CompleteExtinctionException:
            raise ToolkitError("every species went extinct; use a larger --pop") from None
        finally:
            reporter.close()
            rows = read_stats(stats_path) if stats_path.exists() else []
            if rows:
                plot_fitness(rows, out / "fitness.png", title=f"{spec.env.scenario}: pop {run_cfg.pop}, "
                             f"{run_cfg.episodes} episodes/genome, seed {run_cfg.seed}")
    seconds = time.perf_counter() - t0
    champion = run.bundle()
    champion.save(run.champion_path)
    return EvolveResult(
        out=out,
        champion=champion,
        champion_path=run.champion_path,
        generations=run.generations_done,
        rows=rows,
        seconds=seconds,
        new_generations=sum(1 for r in rows if r["generation"] >= start),
    )


def env_spec_of(spec: RunSpec, layout: dict[str, Any]) -> EnvSpec:
    """The training env of a (resolved) run spec on `layout`: episode time, control period, shaping."""
    env, shaping = spec.env, spec.env.shaping
    max_time = env.max_time if env.max_time is not None else scenario_max_time(env.scenario)
    return EnvSpec(env.scenario, layout, max_time_s=float(max_time), control_dt=float(env.control_dt),
                   charge_early_end=bool(shaping.charge_early_end), collision_penalty=shaping.collision_penalty,
                   goal_progress=float(shaping.goal_progress), exploration_cap=shaping.exploration_cap)


def checkpoint_spec(meta: dict[str, Any]) -> RunSpec:
    """The spec a checkpoint's run metadata records (derived once for checkpoints older than the spec)."""
    if "spec" in meta:
        return RunSpec.from_dict(meta["spec"], source="checkpoint")
    return from_legacy(meta.get("options", {}), meta.get("features", {}), meta["config_text"]).resolved()


def _install_features(spec: RunSpec, run: _Run, pop: Any, meta: dict[str, Any], evaluator: Any) -> Any:
    """Wire the opt-in features into this run; returns the fitness function for `Population.run`.

    With no feature on this returns `evaluator` itself and touches nothing (the plain code path).
    """
    if not spec.any_feature():
        return evaluator
    search = spec.search
    state = meta.setdefault("feature_state", {})
    if search.reinject.every:
        run.reinjected = state.setdefault("reinjected", {})  # in the checkpoint: a resumed stats.csv matches
        Reinjector(search.reinject.every, search.reinject.count, state.get("initial_innovations", []),
                   run.reinjected, search.reinject.replace).install(pop)
    if search.ignore_inputs:  # after Reinjector: its fresh genomes are pruned too
        InputMask.for_layout(run.layout, search.ignore_inputs).install(pop)
    boost = search.boost
    if boost.patience:
        run.boost = StagnationBoost(boost.patience, boost.generations, boost.conn_add, boost.node_add,
                                    state.setdefault("stagnation", {}))
    if search.novelty.on or not spec.env.shaping.exploration:
        return _FeatureFitness(spec, run, state)
    return evaluator


class _FeatureFitness:
    """Fitness function for novelty search / the exploration ablation: objective (minus excluded terms)
    and novelty.

    Episodes run in the evaluator's processes (`toolkit.features.detailed_task`, in genome order);
    novelty is computed here, in the parent, so the run is the same for any `--workers`.
    """

    def __init__(self, spec: RunSpec, run: _Run, state: dict[str, Any]) -> None:
        self.run = run
        self.novelty = None
        if spec.search.novelty.on:
            self.novelty = NoveltySearch(weight=spec.search.novelty.weight, k=spec.search.novelty.k,
                                         state=state.setdefault("novelty", {}))

    def __call__(self, genomes: list[tuple[int, Any]], config: Any) -> None:
        ev = self.run.evaluator
        seeds = ev.seeds_for(ev.generation)
        results = evaluate_detailed(ev, self.run.config_text, [g for _, g in genomes], seeds, self.run.exclude)
        objectives = [float(f) for f, _s, _d in results]
        self.run.objective = {gid: f for (gid, _), f in zip(genomes, objectives, strict=True)}
        if self.novelty is not None:
            fitness, novelty = self.novelty.assign([gid for gid, _ in genomes], objectives,
                                                   [d for _f, _s, d in results])
            self.run.novelty = {gid: v for (gid, _), v in zip(genomes, novelty, strict=True)}
            self.run.archive_size = len(self.novelty.state["archive"])
        else:
            fitness = objectives
        for (_, genome), f in zip(genomes, fitness, strict=True):
            genome.fitness = float(f)
        ev.last_seeds = list(seeds)
        ev.last_steps = sum(int(s) for _f, s, _d in results)


class _SeedsFor:
    """Picklable seeds-of-generation function."""

    def __init__(self, seed: int, episodes: int) -> None:
        self.seed = seed
        self.episodes = episodes

    def __call__(self, generation: int) -> list[int]:
        return training_seeds(self.seed, generation, self.episodes)


def _read_raw_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _neat_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("neat-python")
    except PackageNotFoundError:
        return "unknown"
