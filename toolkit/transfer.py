"""Transfer learning for `toolkit evolve --init-from CHAMPION`: start from a champion, not from scratch.

The first generation is `--init-clones` exact copies of the champion's genome (default 20, at
most the population) and, for the rest of the population, copies mutated once with neat-python's
own `mutate` (neat's seeded `random` stream: deterministic). Genome keys are the ones neat-python
gave the fresh population, so its genome indexer continues as usual.

Across scenarios: network inputs are matched **by name** through the two sensor layouts
(`lidar_3`, `heading_sin`, `target2_left`, `hazard`, ...). Every input the champion's genome reads
must exist in the new run's layout, else a `ToolkitError` names the missing inputs; inputs only the
new layout has start unconnected (mutation may connect them). Same layout (e.g. indoor -> indoor,
or any two runs with the same layout name) is the identity mapping.

With `search.transfer.match = "role"` the beacon inputs are matched by what they are instead:
the research's transfer (indoor A -> rescue B -> inspection C) crosses scenarios with different
target counts, so a champion of 5 target rooms reads `target4_*`, which a 4-survivor layout lacks.
By role, pair `target<i>` goes to pair `target<i>` where the new layout has it, and the links of a
pair it lacks are dropped (named in the run record: nothing is dropped silently); a pooled pair
(`beacon_left/right`, "any unvisited target") feeds every per-target pair of the new layout, the
same weights on each. The other direction (many pairs onto one pooled pair) has no one answer and
stays refused, as do LIDAR layouts of other widths and a beacon champion in a goal-vector run.

Innovation numbers are made consistent with the new run: a connection that is one of the new run's
initial connections (same input and output) takes that initial innovation number; every other
connection gets a fresh number above the tracker's counter. Hidden node keys stay; the node indexer
is moved past them so new nodes never reuse a champion's node id.
"""

from __future__ import annotations

import copy
import itertools
import re
import warnings
from pathlib import Path
from typing import Any

from toolkit.bundle import ChampionBundle
from toolkit.errors import ToolkitError


def input_names(layout: dict[str, Any]) -> list[str]:
    return [str(spec["name"]) if isinstance(spec, dict) else str(spec) for spec in layout.get("inputs", [])]


def input_map(src_layout: dict[str, Any], dst_layout: dict[str, Any], used: set[int], source: str) -> dict[int, int]:
    """{source input key: new input key} (neat's input keys are -1, -2, ...) for the inputs `used`."""
    src, dst = input_names(src_layout), input_names(dst_layout)
    where = {name: i for i, name in enumerate(dst)}
    missing = sorted({src[-k - 1] for k in used if src[-k - 1] not in where}, key=src.index)
    if missing:
        pooled = bool(src_layout.get("pooled_beacons", False))
        hint = ("" if pooled == bool(dst_layout.get("pooled_beacons", False)) else
                "; its beacons are pooled: pass --pooled-beacons" if pooled else
                "; it has a beacon pair per target: leave out --pooled-beacons")
        raise ToolkitError(
            f"--init-from {source}: sensor layouts differ: the champion ({src_layout.get('name', '?')}) reads "
            f"{', '.join(missing)}, which this run's layout ({dst_layout.get('name', '?')}) does not have{hint}"
        )
    _check_same_lidar_meaning(src_layout, dst_layout, {-k - 1 for k in used}, source)
    return {-(i + 1): -(where[name] + 1) for i, name in enumerate(src) if name in where}


_BEACON = re.compile(r"(?:target(\d+)|beacon)_(left|right)\Z")


def _beacon_role(name: str) -> tuple[int | None, str] | None:
    """(target index or None for the pooled pair, side) of a beacon input, else None."""
    m = _BEACON.match(name)
    return None if m is None else (None if m.group(1) is None else int(m.group(1)), m.group(2))


def role_map(src_layout: dict[str, Any], dst_layout: dict[str, Any], used: set[int],
             source: str) -> tuple[dict[int, tuple[int, ...]], list[str]]:
    """({source input key: new input keys}, dropped input names) for `search.transfer.match = "role"`.

    Inputs with the same name map to each other; beacon inputs follow the rules in the module's
    docstring. A used input with no counterpart and no beacon role is refused as in `input_map`.
    """
    src, dst = input_names(src_layout), input_names(dst_layout)
    where = {name: i for i, name in enumerate(dst)}
    dst_pairs: dict[str, list[int]] = {}
    for i, name in enumerate(dst):
        role = _beacon_role(name)
        if role is not None and role[0] is not None:
            dst_pairs.setdefault(role[1], []).append(i)
    mapping: dict[int, tuple[int, ...]] = {}
    dropped: list[str] = []
    unmatched: list[str] = []
    for i, name in enumerate(src):
        key = -(i + 1)
        if name in where:
            mapping[key] = (-(where[name] + 1),)
            continue
        role = _beacon_role(name)
        if role is not None and role[0] is None and dst_pairs.get(role[1]):
            mapping[key] = tuple(-(j + 1) for j in dst_pairs[role[1]])  # pooled -> every pair
        elif role is not None and role[0] is not None and dst_pairs and key in used:
            dropped.append(name)  # a pair of a target this scenario does not have
        elif key in used:
            unmatched.append(name)
    if unmatched:
        raise ToolkitError(
            f"--init-from {source}: sensor layouts differ: the champion ({src_layout.get('name', '?')}) reads "
            f"{', '.join(unmatched)}, which this run's layout ({dst_layout.get('name', '?')}) has no input "
            "for, by name or by role")
    _check_same_lidar_meaning(src_layout, dst_layout, {-k - 1 for k in used if k in mapping}, source)
    return mapping, dropped


def _check_same_lidar_meaning(src_layout: dict[str, Any], dst_layout: dict[str, Any], read: set[int],
                            source: str) -> None:
    """Warn when the champion's LIDAR inputs (`read`) are fractions of another range; refuse another encoding.

    Same names, other distances: indoors a weight sees fractions of 10 m, outside of 20 m. Transfer
    across scenarios has always worked that way (the weights then fire at twice the distance, and
    evolution adapts them), so it stays allowed; the warning says how to match (`--lidar-range`).
    Which inputs are LIDAR the layout itself says (`SensorLayout.lidar_width`, the leading ones).
    Another `lidar_encoding` (range d/R against proximity 1 - d/R) is refused instead: there every
    LIDAR weight would turn the rover towards what it learnt to avoid.
    """
    from sim.layout import SensorLayout, lidar_meaning_differences  # lazy: sim registers the Gymnasium envs

    try:
        lidar_width = SensorLayout.from_dict(src_layout).lidar_width
    except (KeyError, TypeError, ValueError):  # a bare or hand-made layout: nothing recorded to compare
        return
    if not any(i < lidar_width for i in read):
        return
    differ = lidar_meaning_differences(src_layout, dst_layout)
    if "lidar_encoding" in differ:  # not a matter of scale: every LIDAR weight would act the other way round
        src_e, dst_e = differ["lidar_encoding"]
        raise ToolkitError(f"--init-from {source}: the champion's LIDAR inputs are encoded as {src_e}, this run's "
                           f"as {dst_e}; pass --lidar-encoding {src_e} to transfer it")
    src_m, dst_m = differ.get("lidar_range_m", (None, None))
    if src_m is not None and dst_m is not None:
        warnings.warn(f"--init-from {source}: the champion's LIDAR inputs are fractions of {src_m:g} m, this run's "
                      f"of {dst_m:g} m; pass --lidar-range {src_m:g} to keep the distances its weights learnt",
                      stacklevel=3)


def transferred_genome(bundle: Any, dst_layout: dict[str, Any], genome_config: Any, tracker: Any,
                       source: str, match: str = "name", report: dict[str, Any] | None = None) -> Any:
    """The champion's genome re-keyed for the new run's inputs and innovation numbers.

    `report` (if given) receives what role matching dropped and fanned out.
    """
    src = bundle.genome
    if bundle.config().genome_config.num_outputs != genome_config.num_outputs:
        raise ToolkitError(f"--init-from {source}: champion has {bundle.config().genome_config.num_outputs} outputs, "
                           f"this run {genome_config.num_outputs}")
    used = {a for (a, _b) in src.connections if a < 0}
    if match == "role":
        fan, dropped = role_map(bundle.layout, dst_layout, used, source)
    else:
        fan, dropped = {k: (v,) for k, v in input_map(bundle.layout, dst_layout, used, source).items()}, []
    if report is not None:
        names = input_names(bundle.layout)
        report["dropped_inputs"] = dropped
        report["fanned_out"] = {names[-k - 1]: len(v) for k, v in sorted(fan.items(), reverse=True)
                                if len(v) > 1 and k in used}
    g = type(src)(src.key)
    g.nodes = {k: copy.deepcopy(n) for k, n in src.nodes.items()}
    initial = {(i, o): n for (i, o, kind), n in tracker.generation_innovations.items() if kind == "initial_connection"}
    for (a, b), conn in sorted(src.connections.items(), key=lambda kv: (kv[1].innovation, kv[0])):
        for new_a in (fan.get(a, ()) if a < 0 else (a,)):  # an input with no counterpart: its links are dropped
            key = (new_a, b)
            c = copy.deepcopy(conn)
            c.key = key
            if key in initial:
                c.innovation = initial[key]
            else:
                tracker.global_counter += 1
                c.innovation = tracker.global_counter
            g.connections[key] = c
    hidden = [k for k in g.nodes if k not in genome_config.output_keys]
    if hidden:
        nxt = max(hidden) + 1
        current = genome_config.node_indexer
        if current is not None:
            peek = next(current)
            nxt = max(nxt, peek)
        genome_config.node_indexer = itertools.count(nxt)
    g.fitness = None
    return g


def seed_population(pop: Any, champion_path: str | Path, dst_layout: dict[str, Any], clones: int,
                    feed_forward: bool, match: str = "name") -> dict[str, Any]:
    """Replace `pop`'s fresh first generation with clones and mutated copies of the champion; re-speciate."""
    source = str(champion_path)
    bundle = ChampionBundle.load(champion_path)
    if not bundle.feed_forward and feed_forward:
        raise ToolkitError(f"--init-from {source}: the champion is recurrent; evolve with --recurrent")
    config = pop.config
    gc = config.genome_config
    tracker = pop.reproduction.innovation_tracker
    report: dict[str, Any] = {}
    base = transferred_genome(bundle, dst_layout, gc, tracker, source, match, report)
    keys = sorted(pop.population)
    for idx, key in enumerate(keys):
        g = copy.deepcopy(base)
        g.key = key
        if idx >= clones:
            g.mutate(gc)
        g.fitness = None
        pop.population[key] = g
    pop.species = config.species_set_type(config.species_set_config, pop.reporters)
    pop.species.speciate(config, pop.population, pop.generation)
    record = {"init_from": source, "init_scenario": bundle.scenario, "init_layout": bundle.layout.get("name"),
              "init_fitness": bundle.fitness}
    if match != "name":
        record.update(match=match, **report)
    return record
