"""One validation of loaded material, shared by every command.

Why one: champion bundles, pickled genomes, network JSON files and checkpoints are files people
download and share, so every field in them is untrusted. `inspect`, `export`, `verify`, `eval`,
`sitl`, `finetune`, `compare`, `--init-from` and `--resume` must refuse exactly the same files
(`eval` once scored a NaN-weight genome that `export` refused), and nothing downstream may see a
value this module has not checked. The checks:

* **genes** (`validate_genome`): neat-python gene classes with int keys, finite bias, response and
  weight, built-in activation and aggregation functions (not remapped by the config), links
  between existing nodes, inputs within the config's count, no cycle in a feed-forward genome, the
  network type it was evolved as (CTRNN time constants are refused by name), and a size within
  `LIMITS` (raise with ``toolkit --max-nodes N --max-links N``);
* **sensor layouts** (`validate_layout`): the layout must be exactly the one the toolkit builds for
  its parameters (`sim.layout.make_layout`), so every string in it (the layout name, input names,
  units, descriptions) is one the toolkit wrote, not one the file chose;
* **strings** (`checked_text`): scenario names from the scenario registry, and free text (stored
  command, creation date, version) as short printable ASCII. Generated code receives file strings
  only through `codegen.text`'s escaping functions besides.

Everything here raises `ToolkitError` with one line naming the file and the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import neat

from toolkit.errors import ToolkitError

__all__ = [
    "Limits", "LIMITS", "set_limits", "BUILTIN_ACTIVATIONS", "BUILTIN_AGGREGATIONS", "validate_genome",
    "validate_layout", "checked_text", "checked_strings", "checked_scenario", "find_cycle", "refuse_ctrnn",
]

# The built-in function objects, by name: a config that maps a name to anything else is custom.
BUILTIN_ACTIVATIONS: dict[str, Any] = dict(neat.activations.ActivationFunctionSet().functions)
BUILTIN_AGGREGATIONS: dict[str, Any] = dict(neat.aggregations.AggregationFunctionSet().functions)


@dataclass
class Limits:
    """Sizes a loaded file may have. Why: a 50,000-link genome or a 2 GB checkpoint is a denial of
    service when it arrives unannounced; a user who means it raises the limit explicitly."""

    max_nodes: int = 10_000
    max_links: int = 100_000
    max_file_bytes: int = 64 * 1024 * 1024  # a champion bundle or checkpoint, after decompression
    max_config_bytes: int = 1024 * 1024


LIMITS = Limits()


def set_limits(max_nodes: int | None = None, max_links: int | None = None) -> None:
    """Raise (or lower) the genome size limits for this process (``toolkit --max-nodes/--max-links``)."""
    if max_nodes is not None:
        LIMITS.max_nodes = int(max_nodes)
    if max_links is not None:
        LIMITS.max_links = int(max_links)


# ---------------------------------------------------------------------------------------------
# strings
# ---------------------------------------------------------------------------------------------

_PRINTABLE = re.compile(r"[\x20-\x7e]*\Z")


def checked_text(value: Any, what: str, limit: int = 4096, pattern: re.Pattern[str] | None = None) -> str:
    """`value` if it is a str of printable ASCII within `limit` characters (and `pattern`), else refuse."""
    if not isinstance(value, str):
        raise ToolkitError(f"{what} is a {type(value).__name__}, not text")
    if len(value) > limit:
        raise ToolkitError(f"{what} is {len(value)} characters long (at most {limit})")
    if not _PRINTABLE.match(value):
        bad = next(ch for ch in value if not " " <= ch <= "~")
        raise ToolkitError(f"{what} holds the character {bad!r}: only printable ASCII is accepted")
    if pattern is not None and not pattern.match(value):
        raise ToolkitError(f"{what} {value[:80]!r} is not of the expected form")
    return value


def checked_strings(value: Any, what: str, limit: int = 4096, depth: int = 0) -> None:
    """Every string (and key) in a nested record of plain data is short printable ASCII (`checked_text`).

    Why: records such as a bundle's run spec are shown, stored and re-read (a neat-python item
    value with a newline in it would be a second INI line), so none of their text may carry control
    characters or look-alikes, wherever in the record it sits.
    """
    if depth > 20:
        raise ToolkitError(f"{what} is nested too deeply")
    if isinstance(value, str):
        checked_text(value, what, limit)
    elif isinstance(value, dict):
        for k, v in value.items():
            checked_text(k, f"{what} key", 200)
            checked_strings(v, f"{what}.{k}", limit, depth + 1)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            checked_strings(v, f"{what}[{i}]", limit, depth + 1)


def checked_scenario(value: Any, what: str) -> str:
    """A scenario name from the registry (the scenarios whose worlds sim/ has)."""
    from sim.scenarios import SCENARIOS

    if not isinstance(value, str) or value not in SCENARIOS:
        shown = value[:40] if isinstance(value, str) else value
        raise ToolkitError(f"{what} {shown!r} is not a known scenario ({', '.join(SCENARIOS)})")
    return value


# ---------------------------------------------------------------------------------------------
# sensor layouts
# ---------------------------------------------------------------------------------------------

_LAYOUT_KEYS = {"name", "scenario", "lidar_rays", "lidar_range_m", "lidar_sectors", "goal_mode", "num_targets",
                "inputs", "lidar_encoding", "pooled_beacons"}


def _int_field(data: dict[str, Any], key: str, where: str, low: int, high: int, none_ok: bool = False) -> int | None:
    v = data.get(key)
    if v is None and none_ok:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise ToolkitError(f"{where} {key} is {v!r}, not an integer in [{low}, {high}]")
    return v


def validate_layout(layout: Any, where: str) -> Any:
    """The `sim.layout.SensorLayout` a layout dict describes, if the toolkit would build exactly it.

    Why rebuild rather than check field by field: a layout's strings (its name, input names, units
    and descriptions) end up in firmware headers, DBC files and pictures. Requiring the dict to be
    the toolkit's own layout for its parameters means none of those strings came from the file.
    """
    from sim.layout import (
        CLOCK_NAME,
        GOAL_MODES,
        HOME_NAMES,
        LEFT_NAME,
        LIDAR_ENCODINGS,
        TILT_NAMES,
        make_layout,
    )

    if not isinstance(layout, dict):
        raise ToolkitError(f"{where} is a {type(layout).__name__}, not a dict")
    unknown = sorted(str(k)[:40] for k in layout if k not in _LAYOUT_KEYS)
    if unknown:
        raise ToolkitError(f"{where} has unknown keys {unknown}")
    scenario = checked_scenario(layout.get("scenario"), f"{where} scenario")
    rays = _int_field(layout, "lidar_rays", where, 1, 100_000)
    sectors = _int_field(layout, "lidar_sectors", where, 1, 100_000, none_ok=True)
    targets = _int_field(layout, "num_targets", where, 0, 1_000)
    rng = layout.get("lidar_range_m")
    if isinstance(rng, bool) or not isinstance(rng, int | float) or not (math.isfinite(rng) and rng > 0):
        raise ToolkitError(f"{where} lidar_range_m is {rng!r}, not a positive number of metres")
    goal_mode = layout.get("goal_mode")
    if goal_mode not in GOAL_MODES:
        raise ToolkitError(f"{where} goal_mode is {str(goal_mode)[:40]!r}, not one of {', '.join(GOAL_MODES)}")
    encoding = layout.get("lidar_encoding", "range")
    if encoding not in LIDAR_ENCODINGS:
        raise ToolkitError(f"{where} lidar_encoding is {str(encoding)[:40]!r}, not one of {', '.join(LIDAR_ENCODINGS)}")
    pooled = layout.get("pooled_beacons", False)
    if not isinstance(pooled, bool):
        raise ToolkitError(f"{where} pooled_beacons is {pooled!r}, not a bool")
    inputs = layout.get("inputs")
    if not isinstance(inputs, list) or not all(isinstance(item, dict) for item in inputs):
        raise ToolkitError(f"{where} inputs is not a list of input descriptions")
    names = {item.get("name") for item in inputs if isinstance(item.get("name"), str)}
    # the options a layout dict records only by its input names (as SensorLayout derives them);
    # the comparison below then requires those inputs where and as the toolkit writes them
    tilt = TILT_NAMES[0] in names
    onboard = {"home_vector": HOME_NAMES[0] in names, "mission_clock": CLOCK_NAME in names,
               "targets_left": LEFT_NAME in names}
    try:
        canonical = make_layout(scenario, lidar_sectors=sectors, goal_mode=goal_mode, lidar_rays=rays,
                                num_targets=targets, tilt=tilt, lidar_range_m=float(rng),
                                lidar_encoding=encoding, pooled_beacons=pooled, **onboard)
    except ValueError as exc:
        raise ToolkitError(f"{where}: {exc}") from None
    def norm(d: dict[str, Any]) -> dict[str, Any]:
        return {**d, "lidar_encoding": d.get("lidar_encoding", "range"), "pooled_beacons": d.get("pooled_beacons", False)}

    got, want = norm(layout), norm(canonical.to_dict())
    for key in sorted(_LAYOUT_KEYS):
        if got.get(key) == want.get(key):
            continue
        if key == "inputs":
            raise ToolkitError(f"{where} inputs differ from the toolkit's layout for these parameters "
                               f"({_first_input_difference(got[key], want[key])}); a layout's names and "
                               "descriptions must be the ones the toolkit writes")
        raise ToolkitError(f"{where} {key} is {str(got.get(key))[:60]!r} but the toolkit's layout for these "
                           f"parameters has {str(want.get(key))[:60]!r}")
    return canonical


def _first_input_difference(got: list[Any], want: list[Any]) -> str:
    if len(got) != len(want):
        return f"{len(got)} inputs instead of {len(want)}"
    for i, (a, b) in enumerate(zip(got, want, strict=True)):
        if a != b:
            for key in b:
                if a.get(key) != b[key]:
                    return f"input {i} {key} is {str(a.get(key))[:40]!r}, expected {str(b[key])[:40]!r}"
            return f"input {i} has extra keys"
    return "?"


# ---------------------------------------------------------------------------------------------
# genomes
# ---------------------------------------------------------------------------------------------

def _finite(value: Any, what: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        import numpy

        if not isinstance(value, numpy.floating | numpy.integer):
            raise ToolkitError(f"{what} is {str(value)[:40]!r} ({type(value).__name__}), not a number")
    if not math.isfinite(float(value)):
        raise ToolkitError(f"{what} is {float(value)!r}: NaN and infinite values cannot be compiled")


_CTRNN_HINT = ("pass --ctrnn ADVANCE,STEP (the advance_time and time_step of its net.advance calls, in "
               "seconds) to compile it as a neat.ctrnn.CTRNN")


def refuse_ctrnn(genome: Any, config: neat.Config, source: str) -> None:
    """Refuse a genome evolved as a neat-python CTRNN (`neat.ctrnn.CTRNN`).

    Why: a CTRNN integrates each node with its own time constant (`advance(inputs, t, dt)`); compiled
    as a `RecurrentNetwork` it is another function (outputs differ by up to 1.4 on neat-python's own
    example) that every check would call correct. Evidence of a CTRNN is a node time constant other
    than the gene's default 1.0, or a config that evolves time constants. A CTRNN whose time
    constants were never evolved carries no mark of what it was and loads as a recurrent network.
    """
    for key, ng in getattr(genome, "nodes", {}).items():
        tc = getattr(ng, "time_constant", 1.0)
        if isinstance(tc, int | float) and not isinstance(tc, bool) and tc != 1.0:
            raise ToolkitError(f"{source}: node {key} has time constant {tc!r}: this genome was evolved as a "
                               f"neat-python CTRNN (neat.ctrnn); {_CTRNN_HINT}")
    gc = config.genome_config
    for item, neutral in (("time_constant_init_stdev", 0.0), ("time_constant_mutate_rate", 0.0),
                          ("time_constant_replace_rate", 0.0), ("time_constant_init_mean", 1.0)):
        value = getattr(gc, item, neutral)
        if isinstance(value, int | float) and value != neutral:
            raise ToolkitError(f"{source}: the config sets {item} = {value}: it evolves CTRNN time constants "
                               f"(neat.ctrnn); {_CTRNN_HINT}")


def validate_genome(genome: Any, config: neat.Config, feed_forward: bool, source: str = "genome",
                    ctrnn: bool = False) -> None:
    """Check every gene the compiler will read; raise a `ToolkitError` naming the first bad gene.

    Why here and not in codegen: the checks need the config (activation sets, input count), and a
    user error must be one line from the CLI, before any code is generated. `ctrnn`: the genome is
    to be compiled as a `neat.ctrnn.CTRNN`, so time constants must be finite and positive instead
    of absent.
    """
    gc = config.genome_config
    if not isinstance(genome, neat.DefaultGenome) or type(genome) is not neat.DefaultGenome:
        raise ToolkitError(f"{source}: a {type(genome).__name__}, not a neat.DefaultGenome")
    input_keys = list(gc.input_keys)
    inputs = set(input_keys)
    nodes = getattr(genome, "nodes", None)
    conns = getattr(genome, "connections", None)
    if not isinstance(nodes, dict) or not isinstance(conns, dict):
        raise ToolkitError(f"{source}: genome has no nodes/connections dicts")
    if len(nodes) > LIMITS.max_nodes or len(conns) > LIMITS.max_links:
        raise ToolkitError(f"{source}: the genome has {len(nodes)} nodes and {len(conns)} connections, above the "
                           f"limits of {LIMITS.max_nodes} nodes / {LIMITS.max_links} connections "
                           "(raise them with toolkit --max-nodes N --max-links N)")
    acts = gc.activation_defs.functions
    aggs = gc.aggregation_function_defs.functions
    for key, ng in nodes.items():
        where = f"{source}: node gene {str(key)[:40]!r}" if not isinstance(key, int) else f"{source}: node gene {key}"
        if not isinstance(ng, neat.genes.DefaultNodeGene) or isinstance(key, bool) or not isinstance(key, int):
            raise ToolkitError(f"{where} is not a neat DefaultNodeGene with an int key")
        if ng.key != key:
            raise ToolkitError(f"{where} carries key {str(ng.key)[:40]!r}")
        if key in inputs:
            raise ToolkitError(f"{where} uses an input pin's key")
        if ctrnn:
            tc = getattr(ng, "time_constant", None)
            _finite(tc, f"{where} time_constant")
            if not tc > 0:
                raise ToolkitError(f"{where} time_constant is {tc!r}: a CTRNN time constant must be positive")
        for attr in ("bias", "response"):
            if not hasattr(ng, attr):
                raise ToolkitError(f"{where} has no {attr}")
            _finite(getattr(ng, attr), f"{where} {attr}")
        for attr, builtin, defs in (("activation", BUILTIN_ACTIVATIONS, acts), ("aggregation", BUILTIN_AGGREGATIONS, aggs)):
            name = getattr(ng, attr, None)
            if not isinstance(name, str):
                raise ToolkitError(f"{where} {attr} is {str(name)[:40]!r}, not a name")
            if name not in builtin:
                raise ToolkitError(f"{where} uses {attr} {name[:40]!r}, which is not a neat-python built-in; "
                                   f"the compiler knows only {', '.join(sorted(builtin))}")
            if defs.get(name) is not builtin[name]:
                raise ToolkitError(f"{where} uses {attr} {name!r}, which the config maps to a custom function")
    for key in gc.output_keys:
        if key not in nodes:
            raise ToolkitError(f"{source}: output node {key} is missing from the genome")
    for key, cg in conns.items():
        where = f"{source}: connection gene {str(key)[:60]}"
        if not isinstance(cg, neat.genes.DefaultConnectionGene) or not (
                isinstance(key, tuple) and len(key) == 2 and all(isinstance(k, int) and not isinstance(k, bool) for k in key)):
            raise ToolkitError(f"{where} is not a neat DefaultConnectionGene keyed by (int, int)")
        if cg.key != key:
            raise ToolkitError(f"{where} carries key {str(cg.key)[:60]}")
        if not isinstance(getattr(cg, "enabled", None), bool):
            raise ToolkitError(f"{where} enabled is {str(getattr(cg, 'enabled', None))[:40]!r}, not a bool")
        _finite(getattr(cg, "weight", None), f"{where} weight")
        a, b = key
        if b in inputs:
            raise ToolkitError(f"{where} writes into input pin {b}")
        if b not in nodes:
            raise ToolkitError(f"{where} leads to missing node {b}")
        if a < 0 and a not in inputs:
            raise ToolkitError(f"{where} reads input {a}, but the config has num_inputs={gc.num_inputs} "
                               f"(inputs -1..-{gc.num_inputs}): wrong input count")
        if a not in nodes and a not in inputs:
            raise ToolkitError(f"{where} comes from missing node {a}")
    if not ctrnn:
        refuse_ctrnn(genome, config, source)
    if feed_forward and not ctrnn:
        cycle = find_cycle([k for k, cg in conns.items() if cg.enabled])
        if cycle:
            genes = ", ".join(str(c) for c in cycle[:8]) + (", ..." if len(cycle) > 8 else "")
            raise ToolkitError(f"{source}: the genome is declared feed-forward but its enabled connection genes "
                               f"form a cycle: {genes}")


def find_cycle(edges: list[tuple[int, int]]) -> list[tuple[int, int]] | None:
    """Return the connection keys of one directed cycle, or None (iterative DFS, no recursion)."""
    succ: dict[int, list[int]] = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    color: dict[int, int] = {}
    for root in list(succ):
        if color.get(root):
            continue
        stack: list[tuple[int, int]] = [(root, 0)]
        path: list[int] = [root]
        on_path = {root: 0}
        color[root] = 1
        while stack:
            node, i = stack[-1]
            nxt = succ.get(node, [])
            if i < len(nxt):
                stack[-1] = (node, i + 1)
                child = nxt[i]
                if color.get(child) == 1:
                    loop = path[on_path[child]:] + [child]
                    return [(loop[j], loop[j + 1]) for j in range(len(loop) - 1)]
                if not color.get(child):
                    color[child] = 1
                    on_path[child] = len(path)
                    stack.append((child, 0))
                    path.append(child)
            else:
                color[node] = 2
                stack.pop()
                path.pop()
                on_path.pop(node, None)
    return None
