"""Opt-in evolution features of `toolkit evolve` (see docs/evolution.md).

Each feature is off unless the run spec turns it on, and with every feature off `toolkit evolve` runs the
exact code path it ran before, so a seeded run's result does not change. All of them keep the
toolkit's determinism rule: whatever decides the course of evolution runs in the parent process,
from values that are pure functions of (genome, config, episode seeds), in genome order, so the
result is the same for any `--workers` and a resumed run equals the uninterrupted one (their state
travels in the checkpoint's run metadata).

* `env.shaping.exploration = false`: fitness = episode fitness minus its `exploration` term (`Objective`).
* `search.novelty`: see `toolkit.novelty`.
* `search.reinject`: `Reinjector` (fresh minimal genomes through neat's own `create_new`, with the
  run's initial-connection innovation numbers).
* `search.boost`: `StagnationBoost` (structural mutation rates raised for a while).
* `search.transfer`: see `toolkit.transfer`.
* `search.ignore_inputs`: `InputMask` (connections from those inputs are deleted as they appear).
* neat-python items (`neat.DefaultGenome.*`): rewritten in the config text by the spec
  (`toolkit.neat_config.render_config`); `checked_neat_overrides` checks the three the toolkit gives
  a meaning (aggregations, activations, initial connection).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import ToolkitError
from toolkit.evaluators import NetworkPolicy, run_policy_episode
from toolkit.neat_config import config_from_text

_CONFIG_CACHE: dict[str, Any] = {}


# ---- neat-python items with a meaning beyond neat-python -----------------------------------------
# Aggregations a spec may offer (neat.DefaultGenome.aggregation_options): neat-python's built-ins that
# every target compiles, fixed-point included (median is left out: codegen.numerics.fixed refuses it;
# a test checks the set against codegen's).
EVOLVABLE_AGGREGATIONS = ("sum", "product", "min", "max", "maxabs", "mean")


# Activations a spec may keep (neat.DefaultGenome.activation_options): the shipped configs' own
# options (the research's), so an override only narrows the choice. tanh is the activation_default.
EVOLVABLE_ACTIVATIONS = ("tanh", "relu", "sigmoid")


def _parse_names(item: str, text: object, allowed: tuple[str, ...], why_allowed: str,
                 default: str) -> tuple[str, ...]:
    """A name list (space- or comma-separated, or a list) checked: each in `allowed`, `default` among them."""
    words = text if isinstance(text, list | tuple) else str(text).replace(",", " ").split()
    names = tuple(str(n).strip() for n in words if str(n).strip())
    bad = [n for n in names if n not in allowed]
    if bad:
        raise ToolkitError(f"{item}: {', '.join(bad)} not among {', '.join(allowed)} ({why_allowed})")
    if default not in names:
        raise ToolkitError(f"{item} must include {default}: the config's default, which new "
                           "and first-generation nodes start with")
    if len(set(names)) != len(names):
        raise ToolkitError(f"{item} lists a name twice: {text}")
    return names


def parse_activations(text: object) -> tuple[str, ...]:
    """activation_options as names, checked: among the shipped options, tanh (the default) among them.

    Why narrow only: the outputs are nodes too, and an output whose activation mutates to relu or
    sigmoid can no longer go negative (a turn that only turns one way).
    """
    return _parse_names("neat.DefaultGenome.activation_options", text, EVOLVABLE_ACTIVATIONS,
                        "the shipped configs' options; an override narrows them", "tanh")


def parse_aggregations(text: object) -> tuple[str, ...]:
    """aggregation_options as names, checked: known, compilable by every target, `sum` among them."""
    return _parse_names("neat.DefaultGenome.aggregation_options", text, EVOLVABLE_AGGREGATIONS,
                        "the neat-python built-ins every export target compiles", "sum")


# neat-python's own `initial_connection` values; a partial mode's fraction may also be written
# MODE:F (one shell word). fs_neat means fs_neat_nohidden.
INITIAL_CONNECTIONS = ("full_direct", "full_nodirect", "partial_direct", "partial_nodirect",
                       "fs_neat_nohidden", "fs_neat_hidden", "unconnected")


def parse_initial_connection(text: str) -> str:
    """`partial_direct 0.3` (or `partial_direct:0.3`) in neat-python's spelling, checked (mode known,
    a partial mode's fraction in (0, 1], no fraction on the others)."""
    item = "neat.DefaultGenome.initial_connection"
    raw = " ".join(str(text).strip().replace("=", ":").replace(":", " ").split())
    mode, _, frac = raw.partition(" ")
    mode = "fs_neat_nohidden" if mode == "fs_neat" else mode
    if mode not in INITIAL_CONNECTIONS:
        raise ToolkitError(f"{item}: {text!r} is not one of {', '.join(INITIAL_CONNECTIONS)} "
                           "(fs_neat = fs_neat_nohidden; a partial mode takes a FRACTION)")
    if not mode.startswith("partial"):
        if frac:
            raise ToolkitError(f"{item} {mode} takes no fraction, got {text!r}")
        return mode
    try:
        fraction = float(frac)
    except ValueError:
        raise ToolkitError(f"{item} {mode} needs a FRACTION, e.g. '{mode} 0.3'; got {text!r}") from None
    if not 0.0 < fraction <= 1.0:
        raise ToolkitError(f"{item} {mode}: the fraction must be in (0, 1], got {frac}")
    return f"{mode} {fraction:g}"


def _check_number(path: str, item: str, value: Any) -> None:
    """Bounds neat-python does not check, read from its naming: `*_rate`/`*_prob` are probabilities,
    `*_power` a mutation's standard deviation, `num_hidden` a count (neat-python would take -1)."""
    if isinstance(value, bool):
        return
    try:
        v = float(value)
    except (TypeError, ValueError):
        return
    if item.endswith(("_rate", "_prob")) and not 0.0 <= v <= 1.0:
        raise ToolkitError(f"{path} must be a probability in [0, 1], got {value}")
    if item.endswith("_power") and not (math.isfinite(v) and v >= 0.0):
        raise ToolkitError(f"{path} must be finite and non-negative, got {value}")
    if item == "num_hidden" and not (v >= 0 and v == int(v)):
        raise ToolkitError(f"{path} must be a non-negative integer, got {value}")


def checked_neat_overrides(overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The spec's neat-python overrides with the items the toolkit gives a meaning checked and spelled
    canonically (the rest neat-python checks when the config text is loaded).

    Why these three: node aggregations and activations must stay ones every export target compiles
    and that keep the outputs signed, and `initial_connection` accepts the toolkit's MODE:F spelling.
    """
    out = {s: dict(items) for s, items in overrides.items()}
    for section, items in out.items():
        for item, value in items.items():
            _check_number(f"neat.{section}.{item}", item, value)
    genome = out.get("DefaultGenome", {})
    if "aggregation_options" in genome:
        genome["aggregation_options"] = " ".join(parse_aggregations(genome["aggregation_options"]))
    if "activation_options" in genome:
        genome["activation_options"] = " ".join(parse_activations(genome["activation_options"]))
    if "initial_connection" in genome:
        genome["initial_connection"] = parse_initial_connection(genome["initial_connection"])
    return out


# ---- objective and detailed evaluation ---------------------------------------------------------
@dataclass(frozen=True)
class Objective:
    """What a genome's objective fitness is: the episode fitness minus `exclude` terms (per episode, mean)."""

    exclude: tuple[str, ...] = ()

    def episode_fitness(self, result: Any) -> float:
        fitness = float(result.fitness)
        for term in self.exclude:
            fitness -= float(result.terms.get(term, 0.0))
        return fitness


def episode_descriptor(env: Any, result: Any) -> list[float]:
    """Behaviour of one episode: final displacement from the start (x, y, over the map size) and coverage."""
    traj = np.asarray(result.trajectory, dtype=np.float64)
    world = getattr(env.unwrapped, "world", None)
    w = float(getattr(world, "width", 1.0) or 1.0)
    h = float(getattr(world, "height", 1.0) or 1.0)
    dx, dy = (traj[-1, 0] - traj[0, 0]) / w, (traj[-1, 1] - traj[0, 1]) / h
    return [float(dx), float(dy), float(result.area_explored)]


def detailed_task(env: Any, config_text: str, genome: Any, seeds: tuple[int, ...],
                  exclude: tuple[str, ...]) -> tuple[float, int, list[float]]:
    """(objective fitness, env steps, behaviour descriptor) of one genome: module level, for pool workers.

    The descriptor concatenates `episode_descriptor` over the episodes (same seeds for every genome
    of a generation, so descriptors of one generation are compared on the same maps).
    """
    config = _CONFIG_CACHE.get(config_text)
    if config is None:
        config = _CONFIG_CACHE.setdefault(config_text, config_from_text(config_text))
    objective = Objective(tuple(exclude))
    policy = NetworkPolicy(genome, config)
    total, steps, desc = 0.0, 0, []
    for seed in seeds:
        result = run_policy_episode(env, policy, seed)
        total += objective.episode_fitness(result)
        steps += int(result.steps)
        desc.extend(episode_descriptor(env, result))
    return total / len(seeds), steps, desc


def evaluate_detailed(evaluator: Any, config_text: str, genomes: Sequence[Any], seeds: Sequence[int],
                      exclude: tuple[str, ...]) -> list[tuple[float, int, list[float]]]:
    """`detailed_task` for each genome, in order, in the evaluator's processes (pool, serial or Dask)."""
    seeds = tuple(int(s) for s in seeds)
    return evaluator.map_env(detailed_task, [(config_text, g, seeds, tuple(exclude)) for g in genomes])


# ---- inputs evolution may not connect -----------------------------------------------------------
def parse_ignored_inputs(text: str | Sequence[str], names: Sequence[str]) -> tuple[str, ...]:
    """`search.ignore_inputs` (`--ignore-inputs heading_sin,heading_cos`) as layout input names in layout
    order, checked."""
    given = list(text) if isinstance(text, list | tuple) else [n.strip() for n in str(text).split(",") if n.strip()]
    if not given:
        raise ToolkitError("--ignore-inputs needs at least one input name")
    unknown = [n for n in given if n not in names]
    if unknown:
        raise ToolkitError(f"--ignore-inputs: {', '.join(unknown)} not in this run's sensor layout "
                           f"(its inputs: {', '.join(_abbreviated(names))})")
    if len(set(given)) != len(given):
        raise ToolkitError(f"--ignore-inputs lists a name twice: {text}")
    if len(given) == len(names):
        raise ToolkitError("--ignore-inputs would leave the network no input at all")
    return tuple(n for n in names if n in given)


def _abbreviated(names: Sequence[str]) -> list[str]:
    """Layout names with runs of LIDAR sectors/rays shown as first..last (730-input layouts)."""
    out: list[str] = []
    run: list[str] = []
    for n in [*names, ""]:
        if n.startswith(("sector_", "ray_")) and (not run or n.split("_")[0] == run[0].split("_")[0]):
            run.append(n)
            continue
        if run:
            out.append(run[0] if len(run) == 1 else f"{run[0]}..{run[-1]}")
            run = []
        if n.startswith(("sector_", "ray_")):
            run.append(n)
        elif n:
            out.append(n)
    return out


class InputMask:
    """Keeps every genome of the run free of connections from some layout inputs (`--ignore-inputs`).

    Why: on rescue every evolved champion of the pooled-beacon runs drove straight by cancelling a
    turn bias against the compass (`heading_cos`/`heading_sin`), a local optimum that stops
    selection from walking the bias to 0, where the balance network that beats the heuristic sits
    (champions/rescue.md). The layout, the wire format and the firmware keep the input (the
    firmware reads it, the network ignores it), so a champion still exports and transfers; only
    evolution may not use it.

    How: neat-python's `mutate_add_connection` may still draw such a pair; the connection is deleted
    right after `reproduce` (this wraps it, outermost, like `Reinjector`), before speciation and
    fitness, and from the first generation before it is evaluated. So no evaluated genome ever has
    one; node-add splits only existing connections, so no hidden node gets one either. Deleting
    runs in the parent, in genome order, and draws no random numbers: determinism is kept.
    """

    def __init__(self, input_keys: Sequence[int]) -> None:
        self.keys = frozenset(int(k) for k in input_keys)

    @classmethod
    def for_layout(cls, layout: dict[str, Any], names: Sequence[str]) -> InputMask:
        index = {s["name"]: i for i, s in enumerate(layout["inputs"])}
        return cls([-(index[n] + 1) for n in names])  # neat-python's input keys are -1, -2, ...

    def prune(self, genomes: Any) -> int:
        """Delete the masked inputs' connections from `genomes` (a {key: genome} map); returns how many."""
        gone = 0
        for g in genomes.values():
            doomed = [k for k in g.connections if k[0] in self.keys]
            for k in doomed:
                del g.connections[k]
            gone += len(doomed)
        return gone

    def install(self, pop: Any) -> None:
        repro = pop.reproduction
        inner = repro.reproduce

        def reproduce(config: Any, species: Any, pop_size: int, generation: int) -> dict[int, Any]:
            new_pop = inner(config, species, pop_size, generation)
            self.prune(new_pop)
            return new_pop

        repro.reproduce = reproduce


# ---- diversity re-injection --------------------------------------------------------------------
def initial_innovations(tracker: Any) -> list[list[int]]:
    """[[in, out, innovation], ...] of the initial connections the tracker handed out (sorted)."""
    return sorted([int(i), int(o), int(n)] for (i, o, kind), n in tracker.generation_innovations.items()
                  if kind == "initial_connection")


class Reinjector:
    """Every `every` generations, `count` fresh minimal genomes replace the weakest offspring.

    `replace="lowest"` is the research's variant: the `count` lowest-fitness genomes of the
    evaluated generation are taken out of their species before neat-python reproduces (so they
    neither breed nor survive as elites; a species' last member stays, the next-lowest goes
    instead), reproduction fills `pop_size - count` places, and the fresh genomes take the rest.

    Runs right after neat-python's `reproduce` (which it wraps on the population's reproduction
    object) and before speciation, so the fresh genomes are speciated like any other. "Weakest":
    the non-elite offspring whose parents had the lowest mean fitness (ties: the newest genome
    first); elites are never replaced. The fresh genomes come from neat's own `create_new` (new
    genome keys from its indexer, `random` from neat's stream), with the run's initial-connection
    innovation numbers put back into the tracker first, so a fresh genome's (input, output)
    connection carries the same innovation number as the same connection in the first generation
    and crossover aligns them.
    """

    def __init__(self, every: int, count: int, initial: list[list[int]], log: dict[int, int],
                 replace: str = "offspring") -> None:
        self.every = every
        self.count = count
        self.replace = replace
        self.initial = initial
        self.log = log  # generation of the new population -> genomes re-injected (goes into stats.csv)

    def install(self, pop: Any) -> None:
        repro = pop.reproduction
        genome_type = pop.config.genome_type

        def reproduce(config: Any, species: Any, pop_size: int, generation: int) -> dict[int, Any]:
            due = (generation + 1) % self.every == 0
            if due and self.replace == "lowest":
                removed = self._remove_lowest(species)
                new_pop = type(repro).reproduce(repro, config, species, pop_size - removed, generation)
                return self._add_fresh(repro, genome_type, config, new_pop, removed, generation) if new_pop else new_pop
            parents = {gid: g.fitness for s in species.species.values() for gid, g in s.members.items()}
            new_pop = type(repro).reproduce(repro, config, species, pop_size, generation)
            if not due or not new_pop:
                return new_pop
            offspring = [gid for gid in new_pop if gid not in parents]

            def parent_score(gid: int) -> tuple[float, int]:
                fits = [parents[p] for p in repro.ancestors.get(gid, ()) if parents.get(p) is not None]
                return (sum(fits) / len(fits) if fits else -np.inf, -gid)

            victims = sorted(offspring, key=parent_score)[: self.count]
            if not victims:
                return new_pop
            for gid in victims:
                del new_pop[gid]
            return self._add_fresh(repro, genome_type, config, new_pop, len(victims), generation)

        repro.reproduce = reproduce

    def _remove_lowest(self, species: Any) -> int:
        """Take the `count` lowest-fitness genomes out of their species (ties: the newest first)."""
        members = sorted(((g.fitness if g.fitness is not None else -np.inf, -gid, sid)
                          for sid, s in species.species.items() for gid, g in s.members.items()))
        removed = 0
        for _fit, neg_gid, sid in members:
            if removed == self.count:
                break
            s = species.species[sid]
            if len(s.members) > 1:  # an empty species would break neat's fitness sharing
                del s.members[-neg_gid]
                removed += 1
        return removed

    def _add_fresh(self, repro: Any, genome_type: Any, config: Any, new_pop: dict[int, Any], n: int,
                   generation: int) -> dict[int, Any]:
        """`n` fresh minimal genomes, whose initial connections carry the first generation's innovations."""
        if n <= 0:
            return new_pop
        tracker = repro.innovation_tracker
        for i, o, innovation in self.initial:
            tracker.generation_innovations[(i, o, "initial_connection")] = innovation
        fresh = repro.create_new(genome_type, config.genome_config, n)
        new_pop.update(fresh)
        self.log[generation + 1] = len(fresh)
        return new_pop


# ---- stagnation response -----------------------------------------------------------------------
class StagnationBoost:
    """When the champion's fitness has not improved for `patience` generations, raise structural
    mutation rates (conn_add_prob, node_add_prob) for `duration` generations, then restore them.

    Decided in the parent after each generation's evaluation from the champion fitness (validation
    score with validation on), i.e. from values that do not depend on `--workers`. The rates live
    on `config.genome_config`, which neat's `reproduce` reads and checkpoints pickle; the counters
    live in `state` (run metadata, also in every checkpoint), so a resume continues the boost.
    """

    def __init__(self, patience: int, duration: int, conn_add: float | None, node_add: float | None,
                 state: dict[str, Any]) -> None:
        self.patience = patience
        self.duration = duration
        self.conn_add = conn_add
        self.node_add = node_add
        self.state = state

    def update(self, genome_config: Any, generation: int, champion_fitness: float) -> dict[str, Any]:
        """After generation `generation`'s evaluation: set the rates its reproduction uses; return the stats cells."""
        st = self.state
        st.setdefault("base_conn_add", float(genome_config.conn_add_prob))
        st.setdefault("base_node_add", float(genome_config.node_add_prob))
        st.setdefault("best", None)
        st.setdefault("best_generation", generation)
        st.setdefault("boost_left", 0)
        st.setdefault("boosts", 0)
        st.setdefault("since", generation)  # plateau counted from here (after a boost ends)
        if st["best"] is None or champion_fitness > st["best"]:
            st["best"], st["best_generation"] = float(champion_fitness), generation
        if st["boost_left"] > 0:
            st["boost_left"] -= 1
            if st["boost_left"] == 0:
                st["since"] = generation
        elif generation - max(st["best_generation"], st["since"]) >= self.patience:
            st["boost_left"] = self.duration
            st["boosts"] += 1
        boosted = st["boost_left"] > 0
        genome_config.conn_add_prob = (self.conn_add if boosted and self.conn_add is not None
                                       else st["base_conn_add"])
        genome_config.node_add_prob = (self.node_add if boosted and self.node_add is not None
                                       else st["base_node_add"])
        return {"conn_add_prob": genome_config.conn_add_prob, "node_add_prob": genome_config.node_add_prob,
                "boost_left": st["boost_left"]}
