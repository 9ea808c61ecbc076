"""Load a genome from any of the three sources the compiler accepts, and check it can be compiled.

Why one loader: `inspect`, `export` and `verify` must all agree on what a file means. The three
sources are

* the toolkit's champion bundle (a dict pickle, `toolkit.bundle`), which carries its own config;
* a plain pickled `neat.DefaultGenome` from anyone's neat-python script, plus `--config FILE`;
* neat-python 2.x's network JSON export (`neat.export.export_network_json`).

Pickles go through `toolkit.safe_pickle` (nothing in the file runs). After loading, the genome is
checked against its config so that problems surface here as one clear line naming the gene, not
as a wrong number in firmware: unknown or custom activation/aggregation names, connections to
missing nodes, inputs the config does not have, cycles in a genome declared feed-forward, NaN or
infinite weights, biases and responses.

A JSON export is turned back into a `DefaultGenome` (nodes and connections inserted in the file's
order) plus a synthesised config, so every later stage works on genome + config and neat-python's
own `FeedForwardNetwork.create` / `RecurrentNetwork.create` stays the reference. The loader then
checks that neat-python rebuilds exactly the network the file describes.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import neat

from toolkit.errors import ToolkitError
from toolkit.neat_config import config_from_text
from toolkit.safe_pickle import safe_loads
from toolkit.validation import (
    BUILTIN_ACTIVATIONS,
    BUILTIN_AGGREGATIONS,
    LIMITS,
    checked_text,
    validate_genome,
)

__all__ = ["LoadedGenome", "load_source", "validate_genome", "BUILTIN_ACTIVATIONS", "BUILTIN_AGGREGATIONS"]

BUNDLE_FORMAT = "rover-toolkit-champion"


@dataclass
class LoadedGenome:
    """A genome with the neat-python config that gives it meaning, and where it came from."""

    genome: neat.DefaultGenome
    config: neat.Config
    config_text: str
    layout: dict[str, Any] | None
    feed_forward: bool
    meta: dict[str, Any] = field(default_factory=dict)
    kind: str = "pickle"  # "bundle" | "pickle" | "json"
    path: str = ""
    ctrnn: Any = None  # codegen.ir.CtrnnTiming when the genome is compiled as a neat.ctrnn.CTRNN

    @property
    def num_inputs(self) -> int:
        return int(self.config.genome_config.num_inputs)

    @property
    def num_outputs(self) -> int:
        return int(self.config.genome_config.num_outputs)

    def network(self) -> Any:
        """neat-python's own network for this genome: the reference every target must match."""
        if self.ctrnn is not None:
            return CtrnnActivation(neat.ctrnn.CTRNN.create(self.genome, self.config), self.ctrnn.advance_time,
                                   self.ctrnn.time_step)
        if self.feed_forward:
            return neat.nn.FeedForwardNetwork.create(self.genome, self.config)
        return neat.nn.RecurrentNetwork.create(self.genome, self.config)

    def input_names(self) -> list[str] | None:
        """Sensor names from the layout (bundle only), for reports and pictures."""
        inputs = (self.layout or {}).get("inputs")
        if not inputs:
            return None
        return [str(spec.get("name", f"in{i}")) if isinstance(spec, dict) else str(spec) for i, spec in enumerate(inputs)]


class CtrnnActivation:
    """A `neat.ctrnn.CTRNN` seen as a network with `activate`: one call is `advance(inputs, T, dt)`.

    Why: verification drives every reference through `activate`/`reset`; firmware calls the
    controller once per control period with a fixed integration step, which is this.
    """

    def __init__(self, net: Any, advance_time: float, time_step: float) -> None:
        self.net, self.advance_time, self.time_step = net, advance_time, time_step

    def activate(self, inputs: list[float]) -> list[float]:
        return self.net.advance(inputs, self.advance_time, self.time_step)

    def reset(self) -> None:
        self.net.reset()

    @property
    def values(self) -> Any:
        return self.net.values

    @property
    def active(self) -> int:
        return self.net.active


def parse_ctrnn(text: str | None) -> Any:
    """`--ctrnn ADVANCE,STEP` -> `codegen.ir.CtrnnTiming` (None when not given)."""
    if text is None:
        return None
    from codegen.ir import CtrnnTiming

    try:
        advance, step = (float(x) for x in str(text).split(","))
        return CtrnnTiming(advance, step)
    except ValueError as exc:
        raise ToolkitError(f"--ctrnn {text!r}: expected ADVANCE,STEP, two positive numbers of seconds ({exc})") from None


def load_source(path: str | os.PathLike[str], config_path: str | os.PathLike[str] | None = None,
                ctrnn: Any = None) -> LoadedGenome:
    """Load `path` (bundle, pickled genome or network JSON) and validate it for compilation.

    `config_path` is required for a plain pickled genome; for a bundle it overrides the bundle's own
    config (and must agree with it on inputs, outputs and feed_forward); JSON needs none. `ctrnn`
    (a `codegen.ir.CtrnnTiming`) loads a plain pickled genome as a `neat.ctrnn.CTRNN` whose every
    activation is one `advance(inputs, advance_time, time_step)`.
    """
    p = Path(path)
    data = _read_limited(p, LIMITS.max_file_bytes, "file")
    config_text = None
    if config_path is not None:
        raw = _read_limited(Path(config_path), LIMITS.max_config_bytes, "config")
        try:
            config_text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ToolkitError(f"config {config_path} is not UTF-8 text") from None

    if data.lstrip()[:1] == b"{":
        if config_text is not None:
            raise ToolkitError(f"{p}: a network JSON export carries its own topology; --config is not used with it")
        loaded = _from_json(p, data)
    else:
        obj = safe_loads(data)
        if isinstance(obj, dict) and obj.get("format") == BUNDLE_FORMAT:
            loaded = _from_bundle(p, obj, config_text)
        elif isinstance(obj, neat.DefaultGenome):
            if config_text is None:
                raise ToolkitError(
                    f"{p} is a plain pickled neat.DefaultGenome: pass --config FILE (the neat-python INI it was evolved under)"
                )
            config = config_from_text(config_text)
            loaded = LoadedGenome(obj, config, config_text, None, bool(config.genome_config.feed_forward),
                                  {"fitness": _as_float_or_none(getattr(obj, "fitness", None)), "genome_key": obj.key},
                                  "pickle", str(p))
        else:
            raise ToolkitError(f"{p}: a pickled {type(obj).__name__}, not a neat.DefaultGenome or champion bundle")
    if ctrnn is not None:
        if loaded.kind != "pickle":
            raise ToolkitError(f"{p}: --ctrnn applies to a plain pickled neat.DefaultGenome with its --config "
                               f"(this is a {'champion bundle' if loaded.kind == 'bundle' else 'network JSON export'})")
        loaded.ctrnn, loaded.feed_forward = ctrnn, False
    # A bundle (ChampionBundle.from_dict) and a JSON export (_from_json) have had their genes checked
    # against their own config already; a plain pickle, or a bundle under another --config, is checked
    # here against the config it will be compiled with.
    if loaded.kind == "pickle" or (loaded.kind == "bundle" and config_text is not None):
        validate_genome(loaded.genome, loaded.config, loaded.feed_forward, source=str(p), ctrnn=ctrnn is not None)
    return loaded


def _read_limited(p: Path, limit: int, what: str) -> bytes:
    """The bytes of `p`, refusing directories, unreadable files and files above `limit` bytes."""
    try:
        if p.is_dir():
            raise ToolkitError(f"{p} is a directory, not a {what}")
        size = p.stat().st_size
        if size > limit:
            raise ToolkitError(f"{p} is {size} bytes, above the {limit}-byte limit for a {what}")
        return p.read_bytes()
    except OSError as exc:
        raise ToolkitError(f"cannot read {p}: {exc.strerror or exc}") from None


def _as_float_or_none(x: Any) -> float | None:
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


def _from_bundle(p: Path, obj: dict[str, Any], config_text: str | None) -> LoadedGenome:
    from toolkit.bundle import ChampionBundle

    bundle = ChampionBundle.from_dict(obj, source=str(p))
    config = config_from_text(bundle.config_text)
    text = bundle.config_text
    if config_text is not None:
        override = config_from_text(config_text)
        a, b = config.genome_config, override.genome_config
        for item in ("num_inputs", "num_outputs", "feed_forward"):
            if getattr(a, item) != getattr(b, item):
                raise ToolkitError(f"{p}: --config has {item}={getattr(b, item)} but the bundle's config has {getattr(a, item)}")
        config, text = override, config_text
    meta = {k: obj.get(k) for k in ("scenario", "seed", "fitness", "toolkit_version", "generations", "command", "created")}
    meta["control_dt"] = ((bundle.spec or {}).get("env") or {}).get("control_dt")  # the run spec's period
    return LoadedGenome(bundle.genome, config, text, bundle.layout, bool(bundle.feed_forward), meta, "bundle", str(p))


# ---------------------------------------------------------------------------------------------
# network JSON (neat.export)
# ---------------------------------------------------------------------------------------------

_JSON_CONFIG = """\
# Synthesised by toolkit.sources from a neat-python network JSON export: only the genome section's
# topology items matter (the rest are neat-python's required items with neutral values).
[NEAT]
fitness_criterion      = max
fitness_threshold      = 1.0
pop_size               = 2
reset_on_extinction    = False
no_fitness_termination = True

[DefaultGenome]
num_inputs              = {num_inputs}
num_hidden              = 0
num_outputs             = {num_outputs}
initial_connection      = unconnected
feed_forward            = {feed_forward}
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.5
conn_add_prob           = 0.0
conn_delete_prob        = 0.0
node_add_prob           = 0.0
node_delete_prob        = 0.0
activation_default      = {act_default}
activation_options      = {activations}
activation_mutate_rate  = 0.0
aggregation_default     = {agg_default}
aggregation_options     = {aggregations}
aggregation_mutate_rate = 0.0
bias_init_mean          = 0.0
bias_init_stdev         = 1.0
bias_init_type          = gaussian
bias_replace_rate       = 0.0
bias_mutate_rate        = 0.0
bias_mutate_power       = 0.0
bias_max_value          = 1e308
bias_min_value          = -1e308
response_init_mean      = 1.0
response_init_stdev     = 0.0
response_init_type      = gaussian
response_replace_rate   = 0.0
response_mutate_rate    = 0.0
response_mutate_power   = 0.0
response_max_value      = 1e308
response_min_value      = -1e308
weight_max_value        = 1e308
weight_min_value        = -1e308
weight_init_mean        = 0.0
weight_init_stdev       = 1.0
weight_init_type        = gaussian
weight_mutate_rate      = 0.0
weight_replace_rate     = 0.0
weight_mutate_power     = 0.0
enabled_default         = True
enabled_mutate_rate     = 0.0

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 15
species_elitism      = 0

[DefaultReproduction]
elitism            = 0
survival_threshold = 0.2
min_species_size   = 1
"""


def _json_metadata(metadata: dict[str, Any], p: Path) -> dict[str, Any]:
    """The export's metadata, kept only as short scalars: it is shown to users and may reach reports."""
    meta: dict[str, Any] = {}
    for key, value in metadata.items():
        checked_text(key, f"{p}: a metadata key", limit=64)
        if isinstance(value, str):
            meta[key] = checked_text(value, f"{p}: metadata {key!r}", limit=1000)
        elif value is None or isinstance(value, bool | int):
            meta[key] = value
        elif isinstance(value, float):
            meta[key] = value if math.isfinite(value) else None
        # nested objects and lists are not kept: nothing downstream reads them
    return meta


def _json_number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ToolkitError(f"{what} is {value!r}, not a number")
    x = float(value)
    if not math.isfinite(x):
        raise ToolkitError(f"{what} is {x!r}: NaN and infinite values cannot be compiled")
    return x


def _json_int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ToolkitError(f"{what} is {value!r}, not an integer node id")
    return value


def _function_name(entry: Any, kind: str, where: str) -> str:
    if isinstance(entry, str):
        name, custom = entry, False
    elif isinstance(entry, dict):
        name, custom = entry.get("name"), bool(entry.get("custom", False))
    else:
        raise ToolkitError(f"{where}: {kind} {entry!r} is not a name")
    known = BUILTIN_ACTIVATIONS if kind == "activation" else BUILTIN_AGGREGATIONS
    if custom or name not in known:
        raise ToolkitError(
            f"{where}: {kind} {name!r} is {'a custom function' if custom else 'not a neat-python built-in'}; "
            f"the compiler knows only the built-ins ({', '.join(sorted(known))})"
        )
    return str(name)


def _from_json(p: Path, data: bytes) -> LoadedGenome:
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=lambda c: float(c))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ToolkitError(f"{p}: not valid JSON: {exc}") from None
    except RecursionError:
        raise ToolkitError(f"{p}: not a network JSON export: nesting too deep") from None
    if not isinstance(doc, dict) or "topology" not in doc or "nodes" not in doc or "connections" not in doc:
        raise ToolkitError(f"{p}: not a neat-python network JSON export (needs topology, nodes, connections)")
    net_type = doc.get("network_type")
    if net_type == "ctrnn":
        raise ToolkitError(f"{p}: a neat-python CTRNN export (network_type 'ctrnn'): continuous-time networks are not supported "
                           "(only feedforward and recurrent)")
    if net_type == "iznn":
        raise ToolkitError(f"{p}: a neat-python spiking (IZNN) export: spiking networks are not supported "
                           "(only feedforward and recurrent)")
    if net_type not in ("feedforward", "recurrent"):
        raise ToolkitError(f"{p}: network_type {str(net_type)[:40]!r} is not supported (only feedforward and recurrent)")
    topo = doc["topology"]
    if not isinstance(topo, dict):
        raise ToolkitError(f"{p}: malformed topology: a {type(topo).__name__}, not an object")
    for key in ("nodes", "connections"):
        if not isinstance(doc[key], list):
            raise ToolkitError(f"{p}: {key} is a {type(doc[key]).__name__}, not a list")
    if len(doc["nodes"]) > LIMITS.max_nodes or len(doc["connections"]) > LIMITS.max_links:
        raise ToolkitError(f"{p}: {len(doc['nodes'])} nodes and {len(doc['connections'])} connections, above the "
                           f"limits of {LIMITS.max_nodes} / {LIMITS.max_links} (raise them with toolkit "
                           "--max-nodes N --max-links N)")
    metadata = doc.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise ToolkitError(f"{p}: metadata is a {type(metadata).__name__}, not an object")
    meta = _json_metadata(metadata, p)
    try:
        input_keys = [_json_int(k, "input key") for k in topo["input_keys"]]
        output_keys = [_json_int(k, "output key") for k in topo["output_keys"]]
        num_inputs = _json_int(topo.get("num_inputs", len(input_keys)), "num_inputs")
        num_outputs = _json_int(topo.get("num_outputs", len(output_keys)), "num_outputs")
    except (KeyError, TypeError) as exc:
        raise ToolkitError(f"{p}: malformed topology: {exc}") from None
    except ToolkitError as exc:
        raise ToolkitError(f"{p}: malformed topology: {exc}") from None
    if num_inputs != len(input_keys) or num_outputs != len(output_keys):
        raise ToolkitError(f"{p}: topology says {num_inputs} inputs/{num_outputs} outputs but lists "
                           f"{len(input_keys)}/{len(output_keys)} keys")
    if input_keys != [-i - 1 for i in range(num_inputs)] or output_keys != list(range(num_outputs)):
        raise ToolkitError(f"{p}: input keys must be -1..-{num_inputs} and output keys 0..{num_outputs - 1} "
                           "(neat-python's convention)")
    feed_forward = net_type == "feedforward"

    genome_id = meta.get("genome_id", 0)
    genome = neat.DefaultGenome(genome_id if isinstance(genome_id, int) and not isinstance(genome_id, bool) else 0)
    evaluated: list[int] = []
    used_acts: set[str] = set()
    used_aggs: set[str] = set()
    for i, nd in enumerate(doc["nodes"]):
        if not isinstance(nd, dict):
            raise ToolkitError(f"{p}: node entry {i} is not an object")
        key = _json_int(nd.get("id"), f"{p}: node entry {i} id")
        if nd.get("type") == "input":
            if key not in input_keys:
                raise ToolkitError(f"{p}: input node {key} is not among the topology's input keys")
            continue
        if key in input_keys:
            raise ToolkitError(f"{p}: node {key} is an input key but listed as {nd.get('type')!r}")
        if key in genome.nodes:
            raise ToolkitError(f"{p}: node {key} is listed twice")
        where = f"{p}: node {key}"
        ng = neat.genes.DefaultNodeGene(key)
        ng.bias = _json_number(nd.get("bias"), f"{where} bias")
        ng.response = _json_number(nd.get("response"), f"{where} response")
        ng.activation = _function_name(nd.get("activation"), "activation", where)
        ng.aggregation = _function_name(nd.get("aggregation"), "aggregation", where)
        ng.time_constant = 1.0
        used_acts.add(ng.activation)
        used_aggs.add(ng.aggregation)
        genome.nodes[key] = ng
        evaluated.append(key)

    links: dict[int, list[tuple[int, float]]] = {}
    for i, cd in enumerate(doc["connections"]):
        if not isinstance(cd, dict):
            raise ToolkitError(f"{p}: connection entry {i} is not an object")
        a = _json_int(cd.get("from"), f"{p}: connection {i} 'from'")
        b = _json_int(cd.get("to"), f"{p}: connection {i} 'to'")
        where = f"{p}: connection ({a}, {b})"
        if b not in genome.nodes:
            raise ToolkitError(f"{where} leads to node {b}, which is not among the evaluated nodes")
        if a not in genome.nodes and a not in input_keys:
            if feed_forward:
                raise ToolkitError(f"{where} comes from missing node {a}")
            # A recurrent export lists only evaluated nodes; a source that is never evaluated reads 0.0.
            ghost = neat.genes.DefaultNodeGene(a)
            ghost.bias, ghost.response, ghost.activation, ghost.aggregation, ghost.time_constant = (
                0.0, 1.0, "identity", "sum", 1.0)
            genome.nodes[a] = ghost
        if (a, b) in genome.connections:
            raise ToolkitError(f"{where} is listed twice")
        if cd.get("enabled", True) is not True:
            raise ToolkitError(f"{where}: exported connections are always enabled; got enabled={cd.get('enabled')!r}")
        cg = neat.genes.DefaultConnectionGene((a, b), innovation=i)
        cg.weight = _json_number(cd.get("weight"), f"{where} weight")
        cg.enabled = True
        genome.connections[(a, b)] = cg
        links.setdefault(b, []).append((a, cg.weight))
    for key in output_keys:
        if key not in genome.nodes:
            if feed_forward:
                raise ToolkitError(f"{p}: output node {key} is missing from a feed-forward export")
            ghost = neat.genes.DefaultNodeGene(key)  # never evaluated by RecurrentNetwork: reads 0.0
            ghost.bias, ghost.response, ghost.activation, ghost.aggregation, ghost.time_constant = (
                0.0, 1.0, "identity", "sum", 1.0)
            genome.nodes[key] = ghost

    acts = sorted(used_acts | {"identity"})
    aggs = sorted(used_aggs | {"sum"})
    text = _JSON_CONFIG.format(num_inputs=num_inputs, num_outputs=num_outputs, feed_forward=feed_forward,
                               act_default=acts[0], activations=" ".join(acts), agg_default=aggs[0],
                               aggregations=" ".join(aggs))
    config = config_from_text(text)
    version = doc.get("format_version")
    meta["format_version"] = version if isinstance(version, int | float | str) and not isinstance(version, bool) \
        and checked_text(str(version), f"{p}: format_version", limit=40) else None
    loaded = LoadedGenome(genome, config, text, None, feed_forward, meta, "json", str(p))
    validate_genome(genome, config, feed_forward, source=str(p))

    # neat-python must rebuild exactly the network the file lists: same evaluated nodes, same links.
    from codegen.prune import network_node_evals  # neat-python's construction, in linear time

    _net, evals = network_node_evals(genome, config.genome_config, feed_forward)
    rebuilt = {ne.key: list(ne.links) for ne in evals}
    if set(rebuilt) != set(evaluated):
        extra = sorted(set(rebuilt) ^ set(evaluated))
        raise ToolkitError(f"{p}: the export's node list does not match its connections "
                           f"(nodes {extra} differ from what neat-python would evaluate)")
    for node in evaluated:
        if rebuilt[node] != links.get(node, []):
            raise ToolkitError(f"{p}: node {node}'s links cannot be reproduced by neat-python in the file's order")
    return loaded
