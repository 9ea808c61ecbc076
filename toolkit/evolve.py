"""`toolkit evolve`: a seeded neat-python run in the simulator, with its complete record on disk.

A run directory holds everything needed to audit or continue it:

    config.ini       the exact neat-python config text used (shipped file + num_inputs/pop_size)
    layout.json      the sensor layout (what each network input means)
    run.json         the resolved options, seed scheme and toolkit version
    stats.csv        one row per generation: best/mean/stdev fitness, species, sizes, timing, seeds
    fitness.png      best / mean / champion fitness per generation
    champion.pkl     the best genome so far as a champion bundle (rewritten atomically as it improves)
    checkpoints/     neat-python checkpoints (`--resume` continues from any of them)

Determinism: the run seed seeds neat-python (`Population(config, seed=...)`) and derives the episode
seeds of every generation; evaluation is a pure function of (genome, config, seeds) and results are
assigned in genome order (see `toolkit.evaluators`), so the champion does not depend on `--workers`,
and resuming from a checkpoint continues exactly as the uninterrupted run would have.

`--generations N` is the total for the run: resuming a checkpoint of generation k runs N - k more.
The champion is the genome with the highest training fitness (mean over that generation's episodes)
seen in any generation; `toolkit eval` then measures it on held-out seeds.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import neat
from neat.reporting import BaseReporter

from toolkit import __version__, neat_speedups
from toolkit.bundle import ChampionBundle
from toolkit.checkpoints import RunCheckpointer, restore_checkpoint
from toolkit.errors import ToolkitError
from toolkit.evaluators import EnvSpec, GenomeEvaluator, training_seeds, validation_seeds
from toolkit.neat_config import config_from_text, render_config
from toolkit.option_checks import Rule, check_rules, rules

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

# Options that define the experiment: on --resume they come from the checkpoint and may not differ.
RUN_KEYS = ("scenario", "seed", "episodes", "lidar_sectors", "goal_mode", "max_time_s", "control_dt", "pop",
            "validation_episodes", "validation_candidates", "lidar_range_m", "lidar_encoding",
            "pooled_beacons")
# The opt-in evolution features (docs/evolution.md), with their "off" values. Stored in the run
# metadata under "features" only when one is on, and restored from the checkpoint on --resume.
FEATURE_DEFAULTS: dict[str, Any] = {
    "recurrent": False,
    "hidden": 0,
    "aggregations": None,
    "activations": None,
    "bias_mutate_power": None,
    "bias_replace_rate": None,
    "weight_mutate_power": None,
    "weight_replace_rate": None,
    "initial_connection": None,
    "ignore_inputs": None,
    "novelty": False,
    "novelty_weight": 1.0,
    "novelty_k": 15,
    "no_exploration": False,
    "reinject_every": 0,
    "reinject": 0,
    "stagnation_boost": 0,
    "boost_generations": 20,
    "boost_conn_add": 0.6,
    "boost_node_add": None,
    "init_from": None,
    "init_clones": 20,
    "charge_early_end": False,
    "collision_penalty": None,
    "goal_progress": 0.0,
    "exploration_cap": None,
}
# The features' on/off options; the other FEATURE_DEFAULTS keys only tune a switched-on feature
# (--novelty-weight, --boost-generations, ...), so a plain run given one stays a plain run.
FEATURE_SWITCHES = ("recurrent", "hidden", "aggregations", "activations", "bias_mutate_power", "bias_replace_rate",
                    "weight_mutate_power", "weight_replace_rate", "initial_connection", "ignore_inputs",
                    "novelty", "no_exploration", "reinject_every", "stagnation_boost", "init_from",
                    "charge_early_end", "collision_penalty", "goal_progress", "exploration_cap")
# The mutation-step options (config items of the same names), written `--name-with-dashes VALUE`.
_MUTATION_STEPS = ("bias_mutate_power", "bias_replace_rate", "weight_mutate_power", "weight_replace_rate")
# Extra stats.csv columns, written only when a feature is on (a plain run's stats.csv is unchanged).
FEATURE_COLUMNS = ["objective_best", "objective_mean", "novelty_best", "novelty_mean", "archive_size",
                   "reinjected", "conn_add_prob", "node_add_prob", "boost_left"]


@dataclass
class EvolveOptions:
    """Resolved options of one run (the command line, minus argparse)."""

    out: Path
    scenario: str = "indoor"
    generations: int = 10
    pop: int = 100
    seed: int = 0
    workers: int = 1
    episodes: int = 3
    lidar_sectors: int = 16  # 0 = all 720 rays
    goal_mode: str = "beacons"
    lidar_range_m: float | None = None  # None = the scenario's (indoor 10 m, outside 20 m)
    lidar_encoding: str = "range"  # or "proximity": 1 - d/R (sim.layout.LIDAR_ENCODINGS)
    pooled_beacons: bool = False  # one beacon pair lit by any unvisited target (beacons only)
    max_time_s: float | None = None  # None = the scenario's task limit (sim.fitness.SCENARIO_MAX_TIME_S)
    control_dt: float = 0.1
    checkpoint_every: int = 1
    # Champion selection: each generation's top `validation_candidates` genomes are re-scored on
    # `validation_episodes` fixed maps and the best validation mean is the champion. 0 = keep the best
    # training fitness (noisy: new maps each generation reward lucky genomes).
    validation_episodes: int = 5
    validation_candidates: int = 3
    resume: Path | None = None
    progress: bool = True
    # neat-python's reproduction with toolkit.neat_speedups: the same offspring bit for bit,
    # ~17x less bookkeeping at 730 inputs. Off only to compare against stock neat-python.
    fast_neat: bool = True
    # ---- opt-in features (FEATURE_DEFAULTS; all off by default) ----
    recurrent: bool = False
    hidden: int = 0  # hidden nodes every first-generation genome starts with (config num_hidden)
    aggregations: str | None = None  # e.g. "sum,min,max": the config's aggregation_options (None = sum only)
    activations: str | None = None  # e.g. "tanh": the config's activation_options (None = the shipped three)
    bias_mutate_power: float | None = None  # the config's bias_mutate_power (None = the shipped 0.5)
    bias_replace_rate: float | None = None  # the config's bias_replace_rate (None = the shipped 0.1)
    weight_mutate_power: float | None = None  # the config's weight_mutate_power (None = the shipped 0.5)
    weight_replace_rate: float | None = None  # the config's weight_replace_rate (None = the shipped 0.1)
    initial_connection: str | None = None  # e.g. "partial_direct:0.3" (None = the shipped full_direct)
    ignore_inputs: str | None = None  # e.g. "heading_sin,heading_cos": inputs evolution may not connect
    novelty: bool = False
    novelty_weight: float = 1.0
    novelty_k: int = 15
    no_exploration: bool = False
    reinject_every: int = 0
    reinject: int = 0
    stagnation_boost: int = 0
    boost_generations: int = 20
    boost_conn_add: float | None = 0.6
    boost_node_add: float | None = None
    init_from: Path | None = None
    init_clones: int = 20
    charge_early_end: bool = False
    collision_penalty: float | None = None  # None = the scenario's (-500 per collision)
    goal_progress: float = 0.0  # reward per metre closed on the next goal (training only; 0 = off)
    exploration_cap: int | None = None  # new cells the exploration term pays (training only; None = scenario's)

    def features(self) -> dict[str, Any]:
        """The feature options as plain builtins (for run metadata / checkpoints)."""
        out = {k: getattr(self, k) for k in FEATURE_DEFAULTS}
        if out["init_from"] is not None:
            out["init_from"] = str(out["init_from"])
        return out

    def any_feature(self) -> bool:
        f = self.features()
        return any(f[k] != FEATURE_DEFAULTS[k] for k in FEATURE_SWITCHES)

    def feature_args(self) -> list[str]:
        """Command-line flags of the features that are on (empty for a plain run)."""
        parts: list[str] = []
        if self.recurrent:
            parts.append("--recurrent")
        if self.hidden:
            parts += ["--hidden", str(self.hidden)]
        if self.aggregations is not None:
            parts += ["--aggregations", self.aggregations]
        if self.activations is not None:
            parts += ["--activations", self.activations]
        for name in _MUTATION_STEPS:
            if (v := getattr(self, name)) is not None:
                parts += [f"--{name.replace('_', '-')}", f"{v:g}"]
        if self.initial_connection is not None:
            parts += ["--initial-connection", self.initial_connection]
        if self.ignore_inputs is not None:
            parts += ["--ignore-inputs", self.ignore_inputs]
        if self.novelty:
            parts += ["--novelty", "--novelty-weight", f"{self.novelty_weight:g}", "--novelty-k", str(self.novelty_k)]
        if self.no_exploration:
            parts.append("--no-exploration")
        if self.charge_early_end:
            parts.append("--charge-early-end")
        if self.collision_penalty is not None:
            parts += ["--collision-penalty", f"{self.collision_penalty:g}"]
        if self.goal_progress:
            parts += ["--goal-progress", f"{self.goal_progress:g}"]
        if self.exploration_cap is not None:
            parts += ["--exploration-cap", str(self.exploration_cap)]
        if self.reinject_every:
            parts += ["--reinject-every", str(self.reinject_every), "--reinject", str(self.reinject)]
        if self.stagnation_boost:
            parts += ["--stagnation-boost", str(self.stagnation_boost), "--boost-generations",
                      str(self.boost_generations)]
            if self.boost_conn_add is not None:
                parts += ["--boost-conn-add", f"{self.boost_conn_add:g}"]
            if self.boost_node_add is not None:
                parts += ["--boost-node-add", f"{self.boost_node_add:g}"]
        if self.init_from is not None:
            parts += ["--init-from", str(self.init_from), "--init-clones", str(self.init_clones)]
        return parts

    def command(self) -> str:
        """A canonical command line that reproduces this run (written into run.json and the bundle)."""
        parts = [
            "toolkit", "evolve",
            "--scenario", self.scenario,
            "--generations", str(self.generations),
            "--pop", str(self.pop),
            "--seed", str(self.seed),
            "--workers", str(self.workers),
            "--episodes", str(self.episodes),
            "--lidar-sectors", str(self.lidar_sectors),
            "--goal-mode", self.goal_mode,
            *(["--lidar-range", f"{self.lidar_range_m:g}"] if self.lidar_range_m is not None else []),
            *(["--lidar-encoding", self.lidar_encoding] if self.lidar_encoding != "range" else []),
            *(["--pooled-beacons"] if self.pooled_beacons else []),
            "--max-time", f"{self.max_time_s:g}",
            "--control-dt", f"{self.control_dt:g}",
            "--validation-episodes", str(self.validation_episodes),
            "--validation-candidates", str(self.validation_candidates),
            "--out", str(self.out),
        ]
        parts += self.feature_args()
        if self.resume is not None:
            parts += ["--resume", str(self.resume)]
        return shlex.join(parts)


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


def make_layout_for(scenario: str, lidar_sectors: int, goal_mode: str, lidar_range_m: float | None = None,
                    lidar_encoding: str = "range", pooled_beacons: bool = False) -> Any:
    """The sim's sensor layout for the CLI's `--lidar-sectors` (0 = full rays), `--goal-mode`, `--lidar-range`,
    `--lidar-encoding`, `--pooled-beacons`."""
    from sim.layout import make_layout

    try:
        return make_layout(scenario, lidar_sectors=None if lidar_sectors == 0 else lidar_sectors, goal_mode=goal_mode,
                           lidar_range_m=lidar_range_m, lidar_encoding=lidar_encoding,
                           pooled_beacons=pooled_beacons)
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
            from tqdm import tqdm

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
        self.columns = STATS_COLUMNS + FEATURE_COLUMNS if opts.any_feature() else STATS_COLUMNS
        # Features (None / empty when off): objective fitness per genome key of the current generation
        # (set by _FeatureFitness when neat's fitness is not the objective), novelty per key, boost, log.
        self.exclude: tuple[str, ...] = ("exploration",) if opts.no_exploration else ()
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
            from toolkit.features import evaluate_detailed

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
        if self.opts.validation_episodes > 0:
            ranked = sorted(population.values(), key=self.objective_of, reverse=True)
            candidates = ranked[: self.opts.validation_candidates]
            seeds = validation_seeds(self.opts.seed, self.opts.validation_episodes)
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
            scenario=self.opts.scenario,
            seed=self.opts.seed,
            fitness=self.champion_fitness,
            feed_forward=bool(config_from_text(self.config_text).genome_config.feed_forward),
            generations=self.generations_done,
            command=self.opts.command(),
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
    import matplotlib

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


def scenario_max_time(scenario: str) -> float:
    """The task's time limit for a scenario: 300 s indoors, longer on the big outdoor maps."""
    from sim.fitness import SCENARIO_MAX_TIME_S

    try:
        return float(SCENARIO_MAX_TIME_S[scenario])
    except KeyError:
        raise ToolkitError(f"unknown scenario {scenario!r}") from None


# one line per numeric option, so each error names the flag a user typed and the rule it broke
_BOUNDS: tuple[Rule, ...] = (
    *rules("at least 1", "generations"),
    *rules("at least 2", "pop"),
    *rules("at least 1", "workers", "episodes"),
    *rules("0 (all rays) or positive", "lidar_sectors"),
    *rules("positive", "max_time_s", "control_dt"),
    *rules("finite and positive", "lidar_range_m", optional=True),
    *rules("0 (off) or positive", "validation_episodes"),
    *rules("at least 1", "validation_candidates", "checkpoint_every"),
    *rules("non-negative", "seed", "init_clones", "hidden"),
    *rules("at least 1", "novelty_k"),
    *rules("0 (off) or positive", "stagnation_boost"),
    *rules("finite and non-negative", "collision_penalty", optional=True),
    *rules("finite and non-negative", "goal_progress"),
    *rules("non-negative", "exploration_cap", optional=True),
    *rules("finite and non-negative", *_MUTATION_STEPS, optional=True),
)


def _validate(opts: EvolveOptions) -> None:
    if opts.max_time_s is None:
        opts.max_time_s = scenario_max_time(opts.scenario)
    check_rules(opts, _BOUNDS)
    if not 0.0 <= opts.novelty_weight <= 1.0:
        raise ToolkitError(f"--novelty-weight must be in [0, 1], got {opts.novelty_weight}")
    if opts.reinject_every < 0 or opts.reinject < 0:
        raise ToolkitError("--reinject-every and --reinject must be non-negative")
    if bool(opts.reinject_every) != bool(opts.reinject):
        raise ToolkitError("--reinject-every K and --reinject N go together (both positive)")
    if opts.reinject >= opts.pop:
        raise ToolkitError(f"--reinject {opts.reinject} must be smaller than --pop {opts.pop}")
    if opts.stagnation_boost and opts.boost_generations < 1:
        raise ToolkitError(f"--boost-generations must be at least 1, got {opts.boost_generations}")
    if opts.aggregations is not None:
        from toolkit.features import parse_aggregations

        opts.aggregations = ",".join(parse_aggregations(opts.aggregations))
    if opts.activations is not None:
        from toolkit.features import parse_activations

        opts.activations = ",".join(parse_activations(opts.activations))
    if opts.initial_connection is not None:
        from toolkit.features import parse_initial_connection

        opts.initial_connection = parse_initial_connection(opts.initial_connection)
    for name in ("boost_conn_add", "boost_node_add", "bias_replace_rate", "weight_replace_rate"):
        v = getattr(opts, name)
        if v is not None and not 0.0 <= v <= 1.0:
            raise ToolkitError(f"--{name.replace('_', '-')} must be a probability in [0, 1], got {v}")


def run_evolution(opts: EvolveOptions, make_evaluator: Callable[..., GenomeEvaluator] | None = None) -> EvolveResult:
    """Run (or resume) evolution as `opts` says; returns the champion and the per-generation rows.

    `make_evaluator(config_text, spec, seeds_for, workers=...)` may supply another evaluator with
    `GenomeEvaluator`'s interface (e.g. `toolkit.dask_evaluator`); the default is the process pool.
    """
    _validate(opts)
    opts.out = Path(opts.out)
    resuming = opts.resume is not None
    _check_out_dir(opts.out, resuming)

    if resuming:
        pop, meta = restore_checkpoint(opts.resume)
        run_cfg = meta["options"]
        for key in RUN_KEYS:  # checkpoints older than an option carry its default
            setattr(opts, key, run_cfg.get(key, getattr(EvolveOptions, key)))
        for key, default in FEATURE_DEFAULTS.items():  # features are part of the experiment too
            setattr(opts, key, meta.get("features", {}).get(key, default))
        if opts.init_from is not None:
            opts.init_from = Path(opts.init_from)
        config_text = meta["config_text"]
        layout_dict = meta["layout"]
        start = pop.generation
        if start >= opts.generations:
            raise ToolkitError(f"checkpoint is at generation {start}; --generations {opts.generations} is already done "
                               "(it is the run's total, not the number of extra generations)")
    else:
        layout = make_layout_for(opts.scenario, opts.lidar_sectors, opts.goal_mode, opts.lidar_range_m,
                                 opts.lidar_encoding, opts.pooled_beacons)
        layout_dict = layout.to_dict()
        if opts.ignore_inputs is not None:
            from toolkit.features import parse_ignored_inputs

            opts.ignore_inputs = ",".join(parse_ignored_inputs(opts.ignore_inputs, layout.names))
        config_text = render_config(opts.scenario, num_inputs=layout.width, pop_size=opts.pop)
        if opts.recurrent:
            from toolkit.features import recurrent_config

            config_text = recurrent_config(config_text)
        if opts.hidden:
            from toolkit.features import hidden_config

            config_text = hidden_config(config_text, opts.hidden)
        if opts.aggregations is not None:
            from toolkit.features import aggregations_config

            config_text = aggregations_config(config_text, opts.aggregations)
        if opts.activations is not None:
            from toolkit.features import activations_config

            config_text = activations_config(config_text, opts.activations)
        if any(getattr(opts, name) is not None for name in _MUTATION_STEPS):
            from toolkit.features import bias_mutation_config, weight_mutation_config

            config_text = bias_mutation_config(config_text, opts.bias_mutate_power, opts.bias_replace_rate)
            config_text = weight_mutation_config(config_text, opts.weight_mutate_power, opts.weight_replace_rate)
        if opts.initial_connection is not None:
            from toolkit.features import initial_connection_config

            config_text = initial_connection_config(config_text, opts.initial_connection)
        config = config_from_text(config_text)
        if opts.init_from is not None and not Path(opts.init_from).is_file():
            raise ToolkitError(f"--init-from {opts.init_from}: no such champion file")
        pop = neat.Population(config, seed=opts.seed)
        start = 0
        meta = {"options": {k: getattr(opts, k) for k in RUN_KEYS}, "config_text": config_text, "layout": layout_dict,
                "toolkit_version": __version__}
        if opts.any_feature():
            from toolkit.features import initial_innovations

            meta["features"] = opts.features()
            meta["feature_state"] = {"initial_innovations": initial_innovations(pop.reproduction.innovation_tracker)}
            if opts.init_from is not None:
                from toolkit.transfer import seed_population

                meta["feature_state"]["transfer"] = seed_population(
                    pop, opts.init_from, layout_dict, min(opts.init_clones, opts.pop),
                    feed_forward=bool(config.genome_config.feed_forward))
            if opts.ignore_inputs is not None:  # the first generation is evaluated without them too
                from toolkit.features import InputMask

                InputMask.for_layout(layout_dict, opts.ignore_inputs.split(",")).prune(pop.population)

    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "config.ini").write_text(config_text)
    (opts.out / "layout.json").write_text(json.dumps(layout_dict, indent=1) + "\n")
    run_info = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()}
    run_info.update(command=opts.command(), toolkit_version=__version__, neat_python_version=_neat_version(),
                    seed_scheme="toolkit.evaluators.training_seeds(seed, generation, episodes)")
    (opts.out / "run.json").write_text(json.dumps(run_info, indent=1) + "\n")
    stats_path = opts.out / "stats.csv"
    if resuming and stats_path.exists():  # drop rows the checkpoint does not include (they will be redone)
        kept = [r for r in _read_raw_rows(stats_path) if int(r["generation"]) < start]
        columns = STATS_COLUMNS + FEATURE_COLUMNS if opts.any_feature() else STATS_COLUMNS
        with stats_path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept)
    elif stats_path.exists():
        stats_path.unlink()

    spec = EnvSpec(opts.scenario, layout_dict, max_time_s=float(opts.max_time_s), control_dt=float(opts.control_dt),
                   charge_early_end=bool(opts.charge_early_end), collision_penalty=opts.collision_penalty,
                   goal_progress=float(opts.goal_progress), exploration_cap=opts.exploration_cap)
    seeds_for = _SeedsFor(opts.seed, opts.episodes)
    t0 = time.perf_counter()
    factory = make_evaluator or GenomeEvaluator
    with factory(config_text, spec, seeds_for, workers=opts.workers) as evaluator:
        evaluator.start()
        run = _Run(opts, config_text, layout_dict, evaluator, meta)
        fitness_function = _install_features(opts, run, pop, meta, evaluator)
        reporter = RunReporter(run, start, opts.generations, opts.progress)
        checkpointer = RunCheckpointer(opts.out / "checkpoints", opts.checkpoint_every, meta)
        checkpointer.last_generation_checkpoint = start
        pop.add_reporter(reporter)
        pop.add_reporter(checkpointer)
        try:
            with neat_speedups.installed(opts.fast_neat):
                pop.run(fitness_function, opts.generations - start)
        except neat.population.CompleteExtinctionException:
            raise ToolkitError("every species went extinct; use a larger --pop") from None
        finally:
            reporter.close()
            rows = read_stats(stats_path) if stats_path.exists() else []
            if rows:
                plot_fitness(rows, opts.out / "fitness.png",
                             title=f"{opts.scenario}: pop {opts.pop}, {opts.episodes} episodes/genome, seed {opts.seed}")
    seconds = time.perf_counter() - t0
    champion = run.bundle()
    champion.save(run.champion_path)
    return EvolveResult(
        out=opts.out,
        champion=champion,
        champion_path=run.champion_path,
        generations=run.generations_done,
        rows=rows,
        seconds=seconds,
        new_generations=sum(1 for r in rows if r["generation"] >= start),
    )


def _install_features(opts: EvolveOptions, run: _Run, pop: Any, meta: dict[str, Any], evaluator: Any) -> Any:
    """Wire the opt-in features into this run; returns the fitness function for `Population.run`.

    With no feature on this returns `evaluator` itself and touches nothing (the plain code path).
    """
    if not opts.any_feature():
        return evaluator
    from toolkit.features import Reinjector, StagnationBoost

    state = meta.setdefault("feature_state", {})
    if opts.reinject_every:
        run.reinjected = state.setdefault("reinjected", {})  # in the checkpoint: a resumed stats.csv matches
        Reinjector(opts.reinject_every, opts.reinject, state.get("initial_innovations", []),
                   run.reinjected).install(pop)
    if opts.ignore_inputs is not None:  # after Reinjector: its fresh genomes are pruned too
        from toolkit.features import InputMask

        InputMask.for_layout(run.layout, opts.ignore_inputs.split(",")).install(pop)
    if opts.stagnation_boost:
        run.boost = StagnationBoost(opts.stagnation_boost, opts.boost_generations, opts.boost_conn_add,
                                    opts.boost_node_add, state.setdefault("stagnation", {}))
    if opts.novelty or opts.no_exploration:
        return _FeatureFitness(opts, run, state)
    return evaluator


class _FeatureFitness:
    """Fitness function for `--novelty` / `--no-exploration`: objective (minus excluded terms) and novelty.

    Episodes run in the evaluator's processes (`toolkit.features.detailed_task`, in genome order);
    novelty is computed here, in the parent, so the run is the same for any `--workers`.
    """

    def __init__(self, opts: EvolveOptions, run: _Run, state: dict[str, Any]) -> None:
        self.run = run
        self.novelty = None
        if opts.novelty:
            from toolkit.novelty import NoveltySearch

            self.novelty = NoveltySearch(weight=opts.novelty_weight, k=opts.novelty_k,
                                         state=state.setdefault("novelty", {}))

    def __call__(self, genomes: list[tuple[int, Any]], config: Any) -> None:
        from toolkit.features import evaluate_detailed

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
