"""Opt-in evolution features of `toolkit evolve` (docs/evolution.md), tiny runs in the real simulator.

Each test proves one claim: the feature does what its flag says, the run stays a pure function of
its seed (same result for any --workers, resume equals the uninterrupted run), and with no feature
given nothing changes (same stats.csv columns, same command line).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from toolkit.bundle import ChampionBundle
from toolkit.cli import main
from toolkit.errors import ToolkitError
from toolkit.evolve import FEATURE_COLUMNS, STATS_COLUMNS, EvolveOptions, read_stats, run_evolution
from toolkit.features import EVOLVABLE_AGGREGATIONS, evaluate_detailed
from toolkit.neat_config import render_config
from toolkit.novelty import NoveltySearch, knn_novelty
from toolkit.spec import from_kwargs

TINY = dict(pop=8, episodes=2, max_time_s=10.0, seed=3, progress=False, validation_episodes=2)


def _opts(out: Path, neat: dict | None = None, workers: int = 1, fast_neat: bool = True, **kw: object) -> EvolveOptions:
    """A tiny run's options: spec fields by their old keywords, neat-python items as `neat={item: value}`."""
    fields = {**{k: v for k, v in TINY.items() if k != "progress"}, **kw}
    spec = from_kwargs(**fields).replace({f"neat.DefaultGenome.{k}": v for k, v in (neat or {}).items()})
    return EvolveOptions(out, spec, workers=workers, progress=False, fast_neat=fast_neat)


def _assert_refused(tmp_path: Path, why: str, neat: dict | None = None, **opts: object) -> None:
    """The spec is refused with `why` before the run directory is created."""
    with pytest.raises(ToolkitError, match=why):
        run_evolution(_opts(tmp_path / "x", neat, generations=1, **opts))
    assert not (tmp_path / "x").exists()


def _sig(g) -> tuple:
    return (g.key, g.fitness, sorted((k, n.bias, n.activation) for k, n in g.nodes.items()),
            sorted((k, c.weight, c.enabled, c.innovation) for k, c in g.connections.items()))


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if "seconds" not in k and "per_s" not in k} for r in rows]


def _spec(run: Path) -> dict:
    return json.loads((run / "run.json").read_text())["spec"]


def _diff(a: str, b: str) -> list[str]:
    """The lines of config text `b` that differ from `a`, without spaces."""
    return sorted(y.replace(" ", "") for x, y in zip(a.splitlines(), b.splitlines(), strict=True) if x != y)


def _overridden(items: dict) -> str:
    return render_config("indoor", num_inputs=29, pop_size=6, overrides={"DefaultGenome": items})


# ---- neat-python items: any item of the shipped INI, unknown ones refused ----------------------
def test_neat_overrides_rewrite_only_their_items(indoor_text: str) -> None:
    assert _diff(indoor_text, _overridden({"feed_forward": False})) == ["feed_forward=False"]
    assert _diff(indoor_text, _overridden({"num_hidden": 4})) == ["num_hidden=4"]
    assert _diff(indoor_text, _overridden({"aggregation_options": ["sum", "min", "max"],
                                           "aggregation_mutate_rate": 0.1})) == [
        "aggregation_mutate_rate=0.1", "aggregation_options=summinmax"]
    assert _diff(indoor_text, _overridden({"bias_mutate_power": 0.05, "bias_replace_rate": 0.0})) == [
        "bias_mutate_power=0.05", "bias_replace_rate=0.0"]
    assert _diff(indoor_text, _overridden({"initial_connection": "partial_direct 0.25"})) == [
        "initial_connection=partial_direct0.25"]
    with pytest.raises(ToolkitError, match=r"\[DefaultGenome\] bias_mutate_powr found 0 times.*not an item"):
        _overridden({"bias_mutate_powr": 0.1})
    with pytest.raises(ToolkitError, match="invalid neat-python config"):
        _overridden({"num_hidden": "many"})


def test_hidden_run_starts_from_fully_connected_hidden_nodes(tmp_path: Path) -> None:
    r = run_evolution(_opts(tmp_path / "h", {"num_hidden": 3}, generations=1))
    g = r.champion.genome  # a first-generation genome: neat-python's initial wiring, unmutated
    n_in = len(r.champion.layout["inputs"])
    hidden = [k for k in g.nodes if k not in (0, 1)]
    assert len(hidden) == 3
    # full_direct with hidden nodes: inputs -> hidden, hidden -> outputs, and inputs -> outputs
    assert len(g.connections) == n_in * 3 + 3 * 2 + n_in * 2
    assert {(a, b) for (a, b) in g.connections if b in hidden} == {(-i, h) for i in range(1, n_in + 1) for h in hidden}
    assert "--set neat.DefaultGenome.num_hidden=3" in r.champion.command
    assert r.champion.spec["neat"] == {"DefaultGenome": {"num_hidden": 3}}
    assert "num_hidden              = 3" in (tmp_path / "h" / "config.ini").read_text()
    _assert_refused(tmp_path, "num_hidden must be a non-negative integer, got -1", {"num_hidden": -1})


# ---- aggregations ------------------------------------------------------------------------------
def test_evolvable_aggregations_are_builtins_every_target_compiles() -> None:
    import neat

    from codegen.numerics.fixed import SUPPORTED_AGGREGATIONS

    assert set(EVOLVABLE_AGGREGATIONS) <= SUPPORTED_AGGREGATIONS
    assert set(EVOLVABLE_AGGREGATIONS) <= set(neat.aggregations.AggregationFunctionSet().functions)


AGG = {"num_hidden": 2, "aggregation_options": "sum min max", "aggregation_mutate_rate": 0.1}


def test_aggregations_run_evolves_min_and_max_nodes(tmp_path: Path, capsys) -> None:
    from toolkit.checkpoints import restore_checkpoint

    out = tmp_path / "agg"
    r = run_evolution(_opts(out, AGG, generations=3))
    assert "--set 'neat.DefaultGenome.aggregation_options=sum min max'" in r.champion.command
    assert _spec(out)["neat"]["DefaultGenome"]["aggregation_options"] == "sum min max"
    pop, _ = restore_checkpoint(out / "checkpoints" / "neat-checkpoint-3")
    used = {n.aggregation for g in pop.population.values() for n in g.nodes.values()}
    assert used <= {"sum", "min", "max"} and used & {"min", "max"}
    # a min/max genome's network is neat-python's own arithmetic in the native evaluator as well
    from toolkit import native_net
    from toolkit.neat_config import make_network

    config = r.champion.config()
    genome = next(g for g in pop.population.values() if any(n.aggregation != "sum" for n in g.nodes.values()))
    if native_net.library() is not None:
        nat = native_net.NativeNetwork(make_network(genome, config))
        ref = make_network(genome, config)
        rng = np.random.default_rng(0)
        for x in rng.uniform(-1.0, 1.0, size=(50, config.genome_config.num_inputs)):
            assert list(nat.activate(list(x))) == list(ref.activate(list(x)))
    # on --resume the run's own items, spelled as a list, are no conflict; another list is
    resume = ["evolve", "--resume", str(out / "checkpoints" / "neat-checkpoint-2"), "--generations", "3",
              "--workers", "1", "--no-progress"]
    assert main([*resume, "--set", "neat.DefaultGenome.aggregation_options=sum max"]) == 2
    assert "neat.DefaultGenome.aggregation_options='sum max' (checkpoint: 'sum min max')" in capsys.readouterr().err
    assert main([*resume, "--set", 'neat.DefaultGenome.aggregation_options=["sum", "min", "max"]']) == 0
    assert _sig(ChampionBundle.load(out / "champion.pkl").genome) == _sig(r.champion.genome)
    for bad, why in (("sum median", "median not among"), ("min max", "must include sum"),
                     ("sum sum", "a name twice"), ("sum softmax", "softmax not among")):
        _assert_refused(tmp_path, why, {"aggregation_options": bad})


# ---- activations -------------------------------------------------------------------------------
def test_activations_run_keeps_every_node_tanh(tmp_path: Path, capsys) -> None:
    from toolkit.checkpoints import restore_checkpoint

    out = tmp_path / "act"
    r = run_evolution(_opts(out, {"num_hidden": 2, "activation_options": "tanh"}, generations=3))
    assert "--set neat.DefaultGenome.activation_options=tanh" in r.champion.command

    def activations(run: Path) -> set[str]:
        pops = [restore_checkpoint(run / "checkpoints" / f"neat-checkpoint-{g}")[0] for g in (1, 2, 3)]
        return {n.activation for pop in pops for g in pop.population.values() for n in g.nodes.values()}

    assert activations(out) == {"tanh"}
    # the shipped options mutate activations at 0.1: in the same run without the item some node is not tanh
    plain = run_evolution(_opts(tmp_path / "plain", {"num_hidden": 2}, generations=3))
    assert activations(tmp_path / "plain") > {"tanh"}
    assert "activation_options" not in plain.champion.command
    resume = ["evolve", "--resume", str(out / "checkpoints" / "neat-checkpoint-2"), "--generations", "3",
              "--workers", "1", "--no-progress"]
    assert main([*resume, "--set", "neat.DefaultGenome.activation_options=tanh relu"]) == 2
    assert "activation_options='tanh relu' (checkpoint: 'tanh')" in capsys.readouterr().err
    assert main([*resume, "--set", "neat.DefaultGenome.activation_options= tanh "]) == 0
    for bad, why in (("tanh elu", "elu not among"), ("relu", "must include tanh"), ("tanh tanh", "a name twice")):
        _assert_refused(tmp_path, why, {"activation_options": bad})


# ---- bias and weight mutation ------------------------------------------------------------------
def test_bias_mutation_items_slow_the_biases(tmp_path: Path) -> None:
    from toolkit.checkpoints import restore_checkpoint

    r = run_evolution(_opts(tmp_path / "bias", {"bias_mutate_power": 0.0, "bias_replace_rate": 0.0}, generations=3))
    assert "neat.DefaultGenome.bias_mutate_power=0.0 --set neat.DefaultGenome.bias_replace_rate=0.0" in r.champion.command
    assert _spec(tmp_path / "bias")["neat"]["DefaultGenome"] == {"bias_mutate_power": 0.0, "bias_replace_rate": 0.0}
    # with neither moves nor redraws, every output bias of every later genome is one of generation 1's
    first, _ = restore_checkpoint(tmp_path / "bias" / "checkpoints" / "neat-checkpoint-1")
    known = {round(g.nodes[n].bias, 12) for g in first.population.values() for n in (0, 1)}
    last, _ = restore_checkpoint(tmp_path / "bias" / "checkpoints" / "neat-checkpoint-3")
    assert {round(g.nodes[n].bias, 12) for g in last.population.values() for n in (0, 1)} <= known
    # with the shipped rates they move
    run_evolution(_opts(tmp_path / "plain", generations=3))
    first, _ = restore_checkpoint(tmp_path / "plain" / "checkpoints" / "neat-checkpoint-1")
    known = {round(g.nodes[n].bias, 12) for g in first.population.values() for n in (0, 1)}
    last, _ = restore_checkpoint(tmp_path / "plain" / "checkpoints" / "neat-checkpoint-3")
    assert not {round(g.nodes[n].bias, 12) for g in last.population.values() for n in (0, 1)} <= known
    for items, why in (({"bias_mutate_power": -0.1}, "bias_mutate_power must be finite and non-negative"),
                       ({"bias_replace_rate": 1.5}, "bias_replace_rate must be a probability"),
                       ({"weight_mutate_power": float("nan")}, "weight_mutate_power must be finite")):
        _assert_refused(tmp_path, why, items)


def test_weight_mutation_items_hold_the_weights(tmp_path: Path) -> None:
    from toolkit.checkpoints import restore_checkpoint

    def inherited(run: Path) -> float:
        """Share of the last generation's weights that some first-generation genome had on that link."""
        first, _ = restore_checkpoint(run / "checkpoints" / "neat-checkpoint-1")
        known = {(k, round(c.weight, 12)) for g in first.population.values() for k, c in g.connections.items()}
        last, _ = restore_checkpoint(run / "checkpoints" / "neat-checkpoint-3")
        pairs = [(k, round(c.weight, 12)) for g in last.population.values() for k, c in g.connections.items()]
        return sum(p in known for p in pairs) / len(pairs)

    run_evolution(_opts(tmp_path / "w", {"weight_mutate_power": 0.0, "weight_replace_rate": 0.0}, generations=3))
    # only links added by a mutation bring new weights; with the shipped rates most weights move
    assert inherited(tmp_path / "w") > 0.9
    run_evolution(_opts(tmp_path / "plain", generations=3))
    assert inherited(tmp_path / "plain") < 0.5


# ---- initial connection ------------------------------------------------------------------------
def test_initial_connection_item_wires_the_first_generation_sparsely(tmp_path: Path) -> None:
    from toolkit.features import parse_initial_connection

    assert parse_initial_connection("partial_direct:0.250") == "partial_direct 0.25"
    assert parse_initial_connection("fs_neat") == "fs_neat_nohidden"
    r = run_evolution(_opts(tmp_path / "p", {"initial_connection": "partial_direct:0.25"}, generations=1))
    n_in = len(r.champion.layout["inputs"])
    assert len(r.champion.genome.connections) == round(0.25 * 2 * n_in)  # neat-python's partial_direct count
    assert "partial_direct 0.25" in (tmp_path / "p" / "config.ini").read_text()
    r = run_evolution(_opts(tmp_path / "u", {"initial_connection": "unconnected"}, generations=1))
    assert not r.champion.genome.connections
    # the fast reproduction still breeds stock neat-python's offspring from sparse parents
    fast = run_evolution(_opts(tmp_path / "f", {"initial_connection": "fs_neat"}, generations=3))
    slow = run_evolution(_opts(tmp_path / "s", {"initial_connection": "fs_neat"}, generations=3, fast_neat=False))
    assert _sig(fast.champion.genome) == _sig(slow.champion.genome)
    assert _strip(fast.rows) == _strip(slow.rows)
    for bad, why in (("dense", "not one of"), ("partial_direct", "needs a FRACTION"),
                     ("partial_direct:1.5", "must be in"), ("full_direct:0.5", "takes no fraction")):
        _assert_refused(tmp_path, why, {"initial_connection": bad})


# ---- ignored inputs ----------------------------------------------------------------------------
def test_ignored_inputs_never_reach_an_evaluated_genome(tmp_path: Path) -> None:
    from toolkit.checkpoints import restore_checkpoint

    r = run_evolution(_opts(tmp_path / "m", generations=3, reinject_every=1, reinject=2,
                            ignore_inputs="heading_cos, heading_sin"))
    names = [s["name"] for s in r.champion.layout["inputs"]]
    masked = {-(names.index("heading_sin") + 1), -(names.index("heading_cos") + 1)}
    assert "--ignore-inputs heading_cos,heading_sin" in r.champion.command
    assert _spec(tmp_path / "m")["search"]["ignore_inputs"] == ["heading_cos", "heading_sin"]
    seen = 0
    for n in (1, 2, 3):  # every population, re-injected genomes included; full_direct wired them at first
        pop, _ = restore_checkpoint(tmp_path / "m" / "checkpoints" / f"neat-checkpoint-{n}")
        for g in pop.population.values():
            assert not {i for i, _o in g.connections} & masked
            seen += len(g.connections)
    assert seen and not {i for i, _o in r.champion.genome.connections} & masked
    # a plain run with the same seed does use them
    plain = run_evolution(_opts(tmp_path / "p", generations=1))
    assert {i for i, _o in plain.champion.genome.connections} & masked
    for bad, why in (("compass", "not in this run's sensor layout"), ("hazard,hazard", "twice")):
        _assert_refused(tmp_path, why, ignore_inputs=bad)


def test_recurrent_champion_exports_and_verifies(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rec"
    assert main(["evolve", "--set", "neat.DefaultGenome.feed_forward=false", "--generations", "2", "--pop", "6", "--episodes", "1", "--max-time", "8",
                 "--seed", "2", "--workers", "1", "--validation-episodes", "1", "--no-progress", "--out", str(out)]) == 0
    champ = ChampionBundle.load(out / "champion.pkl")
    assert champ.feed_forward is False and champ.config().genome_config.feed_forward is False
    assert "neat.DefaultGenome.feed_forward=False" in champ.command
    from codegen.ir import compile_genome

    assert compile_genome(champ.genome, champ.config().genome_config).recurrent  # state + reset() in the code

    rep = tmp_path / "verify.json"
    assert main(["verify", str(out / "champion.pkl"), "--target", "c", "--opt-levels=-O0,-O2", "--compilers", "gcc",
                 "--random", "100", "--steps", "60", "--episodes", "1", "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    assert report["bit_identical"] is True
    assert "bit-identical" in capsys.readouterr().out


# ---- defaults unchanged ------------------------------------------------------------------------
def test_a_plain_run_has_no_feature_columns_or_flags(serial_run: Path) -> None:
    rows = read_stats(serial_run / "stats.csv")
    assert list(rows[0]) == STATS_COLUMNS
    run = json.loads((serial_run / "run.json").read_text())
    for flag in ("--set", "--novelty", "--reinject", "--stagnation-boost", "--init-from", "--no-exploration"):
        assert flag not in run["command"]
    assert (serial_run / "spec.toml").is_file()


# ---- re-injection ------------------------------------------------------------------------------
def test_reinjection_replaces_offspring_with_fresh_genomes_on_schedule(tmp_path: Path) -> None:
    r = run_evolution(EvolveOptions(out=tmp_path / "ri", generations=5, workers=1, reinject_every=2, reinject=3,
                                    **TINY))
    rows = r.rows
    assert list(rows[0]) == STATS_COLUMNS + FEATURE_COLUMNS
    assert [row["reinjected"] for row in rows] == [0, 0, 3, 0, 3]
    assert [row["reinjected"] for row in read_stats(tmp_path / "ri" / "stats.csv")] == [0, 0, 3, 0, 3]


def test_reinjected_genomes_reuse_the_initial_innovation_numbers(tmp_path: Path) -> None:
    import neat

    from toolkit.features import Reinjector, initial_innovations
    from toolkit.neat_config import config_from_text, render_config

    config = config_from_text(render_config("indoor", num_inputs=29, pop_size=6))
    pop = neat.Population(config, seed=1)
    initial = initial_innovations(pop.reproduction.innovation_tracker)
    first = {k: c.innovation for k, c in next(iter(pop.population.values())).connections.items()}
    assert {(i, o): n for i, o, n in initial} == first
    log: dict[int, int] = {}
    Reinjector(1, 2, initial, log).install(pop)
    for g in pop.population.values():
        g.fitness = float(g.key)
    new = pop.reproduction.reproduce(config, pop.species, 6, 0)
    fresh = [g for k, g in new.items() if k > max(pop.population)][-2:]
    assert log == {1: 2} and len(new) == 6
    for g in fresh:
        assert {k: c.innovation for k, c in g.connections.items()} == first


def test_research_reinjection_replaces_the_lowest_fitness_genomes() -> None:
    """replace="lowest": the research's rule - the worst genomes neither breed nor survive; fresh ones take their places."""
    import neat

    from toolkit.features import Reinjector, initial_innovations
    from toolkit.neat_config import config_from_text, render_config

    config = config_from_text(render_config("indoor", num_inputs=29, pop_size=20))
    pop = neat.Population(config, seed=2)
    initial = initial_innovations(pop.reproduction.innovation_tracker)
    first = {k: c.innovation for k, c in next(iter(pop.population.values())).connections.items()}
    log: dict[int, int] = {}
    Reinjector(1, 5, initial, log, replace="lowest").install(pop)
    for g in pop.population.values():
        g.fitness = float(g.key)  # genome 1..5 are the lowest
    lowest = sorted(pop.population)[:5]
    old = set(pop.population)
    new = pop.reproduction.reproduce(config, pop.species, 20, 0)
    assert log == {1: 5} and len(new) == 20
    assert not set(lowest) & set(new)  # not kept as elites ...
    ancestors = {p for k in new if k not in old for p in pop.reproduction.ancestors.get(k, ())}
    assert not set(lowest) & ancestors  # ... and no child of theirs
    fresh = sorted(new)[-5:]
    assert all(not pop.reproduction.ancestors.get(k) for k in fresh)
    for k in fresh:
        assert {key: c.innovation for key, c in new[k].connections.items()} == first
    assert max(ancestors) > 5


# ---- stagnation boost --------------------------------------------------------------------------
def test_stagnation_boost_raises_conn_add_then_restores_it(tmp_path: Path) -> None:
    r = run_evolution(EvolveOptions(out=tmp_path / "sb", generations=6, workers=1, stagnation_boost=1,
                                    boost_generations=2, **TINY))
    cells = [(row["champion_fitness"], row["conn_add_prob"], row["boost_left"]) for row in r.rows]
    boosted = [c for c in cells if c[2] > 0]
    assert boosted and all(c[1] == 0.6 for c in boosted)
    assert all(c[1] == 0.5 for c in cells if c[2] == 0)
    # a boost starts only after the champion went `patience` generations without improving
    first = next(i for i, c in enumerate(cells) if c[2] > 0)
    assert first >= 1 and cells[first][0] == cells[first - 1][0]


# ---- novelty and the exploration ablation -------------------------------------------------------
def test_knn_novelty_and_archive() -> None:
    d = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    assert knn_novelty(d, np.zeros((0, 2)), k=1).tolist() == [1.0, 1.0, 3.0]
    ns = NoveltySearch(weight=1.0, k=1, add_per_generation=1)
    fit, nov = ns.assign([1, 2, 3], [5.0, 0.0, 1.0], d.tolist())
    assert nov == [1.0, 1.0, 3.0] and fit == [0.0, 0.0, 1.0]  # pure novelty, min-max scaled
    assert ns.state["archive"] == [[0.0, 3.0]]
    fit, nov = NoveltySearch(weight=0.0, k=1).assign([1, 2, 3], [5.0, 0.0, 1.0], d.tolist())
    assert fit == [1.0, 0.0, 0.2]  # weight 0 = the objective alone


def test_novelty_run_is_worker_independent_and_resumes_exactly(tmp_path: Path) -> None:
    opts = dict(generations=3, novelty=True, novelty_weight=0.5, stagnation_boost=1, boost_generations=1,
                reinject_every=1, reinject=1, **TINY)
    a = run_evolution(EvolveOptions(out=tmp_path / "n1", workers=1, **opts))
    b = run_evolution(EvolveOptions(out=tmp_path / "n2", workers=2, **opts))
    assert _strip(a.rows) == _strip(b.rows)
    assert _sig(a.champion.genome) == _sig(b.champion.genome)
    assert [r["archive_size"] for r in a.rows] == [2, 4, 6]
    assert [r["reinjected"] for r in a.rows] == [0, 1, 1]  # gen 1 was re-injected before checkpoint 1
    assert all(0.0 <= r["best_fitness"] <= 1.0 for r in a.rows)  # neat sees the scaled mix
    # the champion is chosen on the objective, not on novelty
    assert a.champion.fitness == max(r["validation_fitness"] for r in a.rows)

    c_dir = tmp_path / "n3"
    shutil.copytree(tmp_path / "n1", c_dir)
    assert main(["evolve", "--resume", str(c_dir / "checkpoints" / "neat-checkpoint-1"), "--generations", "3",
                 "--workers", "1", "--no-progress"]) == 0
    assert _strip(read_stats(c_dir / "stats.csv")) == _strip(a.rows)
    assert _sig(ChampionBundle.load(c_dir / "champion.pkl").genome) == _sig(a.champion.genome)


def test_no_exploration_subtracts_the_exploration_term(tmp_path: Path) -> None:
    from toolkit.evaluators import EnvSpec, GenomeEvaluator, validation_seeds

    r = run_evolution(EvolveOptions(out=tmp_path / "ne", generations=2, workers=1, no_exploration=True, **TINY))
    champ = r.champion
    spec = EnvSpec("indoor", champ.layout, max_time_s=10.0)
    with GenomeEvaluator(champ.config_text, spec, seeds_for=lambda g: [], workers=1) as ev:
        seeds = validation_seeds(3, 2)
        (with_expl, _s), = ev.evaluate([champ.genome], seeds)
        (without, _s2, _d), = evaluate_detailed(ev, champ.config_text, [champ.genome], seeds, ("exploration",))
        env = ev._env
        from toolkit.evaluators import NetworkPolicy, run_policy_episode

        expl = np.mean([run_policy_episode(env, NetworkPolicy(champ.genome, champ.config()), s).terms["exploration"]
                        for s in seeds])
    assert champ.fitness == without
    assert abs(with_expl - expl - without) < 1e-9
    assert "--no-exploration" in champ.command


def test_feature_options_are_validated(tmp_path: Path) -> None:
    with pytest.raises(ToolkitError, match="go together"):
        run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, reinject_every=2, **TINY))
    with pytest.raises(ToolkitError, match="novelty-weight"):
        run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, novelty=True, novelty_weight=2.0, **TINY))
    with pytest.raises(ToolkitError, match="no such champion"):
        run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, init_from=tmp_path / "nope.pkl", **TINY))


def test_charge_early_end_reaches_the_training_env_and_the_command(tmp_path: Path) -> None:
    from toolkit.evaluators import EnvSpec

    assert EnvSpec("rescue", _rescue_layout(), max_time_s=30.0).make().unwrapped.charge_early_end is False
    env = EnvSpec("rescue", _rescue_layout(), max_time_s=30.0, charge_early_end=True).make()
    assert env.unwrapped.charge_early_end is True
    r = run_evolution(EvolveOptions(out=tmp_path / "ce", generations=1, workers=1, charge_early_end=True, **TINY))
    assert "--charge-early-end" in r.champion.command
    assert _spec(tmp_path / "ce")["env"]["shaping"]["charge_early_end"] is True
    # the charge changes training fitness only: a genome that stops dead scores -100 - 10 s (the whole
    # 10 s episode at -1/s) rather than -105, so every mean is at most the plain run's
    plain = run_evolution(EvolveOptions(out=tmp_path / "pl", generations=1, workers=1, **TINY))
    assert float(r.rows[0]["best_fitness"]) <= float(plain.rows[0]["best_fitness"])


def _rescue_layout() -> dict:
    from sim.layout import make_layout

    return make_layout("rescue").to_dict()


def test_collision_penalty_reaches_the_training_env_and_the_command(tmp_path: Path) -> None:
    from toolkit.evaluators import EnvSpec

    env = EnvSpec("rescue", _rescue_layout(), max_time_s=30.0, collision_penalty=50.0).make()
    env.reset(seed=0)
    assert env.unwrapped.fitness.constants.collision == -50.0
    r = run_evolution(EvolveOptions(out=tmp_path / "cp", generations=1, workers=1, collision_penalty=50.0, **TINY))
    assert "--collision-penalty 50" in r.champion.command
    for bad in (-5.0, float("inf"), float("nan")):  # refused before the run directory is written
        with pytest.raises(ToolkitError, match="--collision-penalty must be finite and non-negative"):
            run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, collision_penalty=bad, **TINY))
        assert not (tmp_path / "x").exists()


def test_goal_progress_reaches_the_training_env_and_the_command(tmp_path: Path) -> None:
    from toolkit.evaluators import EnvSpec

    assert EnvSpec("rescue", _rescue_layout(), max_time_s=30.0).make().unwrapped.goal_progress == 0.0
    assert EnvSpec("rescue", _rescue_layout(), max_time_s=30.0, goal_progress=5.0).make().unwrapped.goal_progress == 5.0
    r = run_evolution(EvolveOptions(out=tmp_path / "gp", generations=1, workers=1, goal_progress=5.0, **TINY))
    assert "--goal-progress 5" in r.champion.command
    assert _spec(tmp_path / "gp")["env"]["shaping"]["goal_progress"] == 5.0
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ToolkitError, match="--goal-progress must be finite and non-negative"):
            run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, goal_progress=bad, **TINY))
        assert not (tmp_path / "x").exists()


def test_exploration_cap_reaches_the_training_env_and_the_command(tmp_path: Path) -> None:
    from toolkit.evaluators import EnvSpec

    plain = EnvSpec("rescue", _rescue_layout(), max_time_s=30.0).make().unwrapped
    plain.reset(seed=0)
    assert plain.exploration_cap is None and plain.fitness.constants.exploration_cap_cells == 60
    capped = EnvSpec("rescue", _rescue_layout(), max_time_s=30.0, exploration_cap=400).make().unwrapped
    capped.reset(seed=0)
    assert capped.fitness.constants.exploration_cap_cells == 400
    r = run_evolution(EvolveOptions(out=tmp_path / "ec", generations=1, workers=1, exploration_cap=400, **TINY))
    assert "--exploration-cap 400" in r.champion.command
    assert _spec(tmp_path / "ec")["env"]["shaping"]["exploration_cap"] == 400
    with pytest.raises(ToolkitError, match="--exploration-cap must be non-negative"):
        run_evolution(EvolveOptions(out=tmp_path / "x", generations=1, exploration_cap=-1, **TINY))
    assert not (tmp_path / "x").exists()
