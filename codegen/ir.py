"""The target-independent program: ordered node evaluations with resolved operand references.

Why an IR between the pruned graph and the templates: targets (C, MicroPython, later float32 or
fixed point) should not each re-derive what a link reads. Here every link source is resolved once:

* `input` — the current input vector, `index` into it;
* `node` — a node value: in a feed-forward program the value computed earlier in this same
  activation (neat-python's layer order guarantees it), in a recurrent program the value from the
  *previous* activation (neat-python's `RecurrentNetwork` double buffer: all nodes read the buffer
  written by the previous call, inputs are written into both buffers so they read current inputs);
* `zero` — a node neat-python never evaluates (recurrent orphans): its value is always 0.0.

A program may also be a `neat.ctrnn.CTRNN` (`ctrnn` set): one activation is then one
`net.advance(inputs, advance_time, time_step)` call with both times fixed at compile time, each
sub-step reading the buffer the previous sub-step wrote, and each node integrating
``v += dt / time_constant * (-v + act(bias + response * agg))`` (see `CtrnnTiming`).

The IR also records which interpreter it was built to match: CPython 3.11 `sum()` adds floats left
to right starting from the int 0 (so the first add is `0.0 + x0`); CPython 3.12+ uses Neumaier
compensated summation, which this compiler does not reproduce, so building the IR refuses there.
"""

from __future__ import annotations

import json
import platform
import sys
from dataclasses import dataclass, field
from typing import Any

import neat

from codegen.prune import PrunedGraph, PruneReport

IR_FORMAT = "rover-toolkit-ir"
IR_VERSION = 1


class UnsupportedInterpreter(RuntimeError):
    """The running Python sums floats differently from what the generated code implements."""


def reference_interpreter() -> dict[str, Any]:
    """Describe the interpreter whose arithmetic the generated code reproduces; refuse 3.12+."""
    if sys.version_info[:2] != (3, 11) or platform.python_implementation() != "CPython":
        raise UnsupportedInterpreter(
            f"generated code reproduces CPython 3.11's left-to-right float sum(); this is "
            f"{platform.python_implementation()} {platform.python_version()} (3.12+ sums with Neumaier "
            "compensation), so the reference network would compute different bits"
        )
    return {
        "implementation": platform.python_implementation(),
        "python": platform.python_version(),
        "sum": "left-to-right from int 0 (CPython 3.11 builtin sum)",
        "neat_python": getattr(neat, "__version__", "unknown"),
        "libm": platform.libc_ver()[0] + " " + platform.libc_ver()[1],
    }


@dataclass(frozen=True)
class Ref:
    """What a link reads: ("input", input index), ("node", node key) or ("zero", node key)."""

    kind: str
    key: int
    index: int = -1  # input index for "input", position in Program.nodes for "node"

    def to_json(self) -> dict[str, int]:
        if self.kind == "input":
            return {"input": self.index, "key": self.key}
        return {self.kind: self.key}


@dataclass(frozen=True)
class Link:
    source: Ref
    weight: float


@dataclass(frozen=True)
class Node:
    key: int
    activation: str
    aggregation: str
    bias: float
    response: float
    links: tuple[Link, ...]
    time_constant: float = 1.0  # CTRNN programs only


@dataclass(frozen=True)
class CtrnnTiming:
    """What one activation of a CTRNN program is: `advance(inputs, advance_time, time_step)`.

    neat-python's CTRNN takes both per call; firmware fixes them (the control period and the
    integration step the genome was evolved with), so they are compile-time constants.
    """

    advance_time: float
    time_step: float

    def __post_init__(self) -> None:
        import math

        for name in ("advance_time", "time_step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"CTRNN {name} must be a positive number of seconds, got {v!r}")


@dataclass
class Program:
    """Ordered node evaluations plus pins; `outputs[i]` is what output i returns."""

    recurrent: bool
    input_keys: list[int]
    output_keys: list[int]
    nodes: list[Node]
    outputs: list[Ref]
    used_inputs: list[int]
    reference: dict[str, Any] = field(default_factory=dict)
    report: PruneReport | None = None
    ctrnn: CtrnnTiming | None = None

    @property
    def num_inputs(self) -> int:
        return len(self.input_keys)

    @property
    def num_outputs(self) -> int:
        return len(self.output_keys)

    @property
    def num_links(self) -> int:
        return sum(len(n.links) for n in self.nodes)

    def activations(self) -> set[str]:
        return {n.activation for n in self.nodes}

    def aggregations(self) -> set[str]:
        return {n.aggregation for n in self.nodes}

    def constant_nodes(self) -> list[int]:
        """Positions of feed-forward nodes that read no input, directly or through other nodes.

        Orphan nodes (no links) and what only they feed compute the same value every activation.
        Recurrent programs have none: there a node's links read the previous activation.
        """
        if self.recurrent or self.ctrnn is not None:
            return []
        const: list[int] = []
        is_const: set[int] = set()
        for pos, n in enumerate(self.nodes):
            if all(lk.source.kind == "node" and lk.source.index in is_const for lk in n.links):
                is_const.add(pos)
                const.append(pos)
        return const

    def state_nodes(self) -> list[int]:
        """Positions of nodes whose previous value some link reads (recurrent programs only)."""
        if not self.recurrent:
            return []
        return sorted({lk.source.index for n in self.nodes for lk in n.links if lk.source.kind == "node"})

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form; floats also as C99 hex so the bits are visible and exact.

        CTRNN programs add `ctrnn` (the timing) and each node's `time_constant`; other programs'
        dicts are unchanged, so their fingerprints are too.
        """
        d = self._dict()
        if self.ctrnn is not None:
            d["ctrnn"] = {"advance_time": self.ctrnn.advance_time, "advance_time_hex": self.ctrnn.advance_time.hex(),
                          "time_step": self.ctrnn.time_step, "time_step_hex": self.ctrnn.time_step.hex()}
            for nd, n in zip(d["nodes"], self.nodes, strict=True):
                nd["time_constant"], nd["time_constant_hex"] = n.time_constant, n.time_constant.hex()
        return d

    def _dict(self) -> dict[str, Any]:
        return {
            "format": IR_FORMAT,
            "version": IR_VERSION,
            "recurrent": self.recurrent,
            "num_inputs": self.num_inputs,
            "num_outputs": self.num_outputs,
            "input_keys": self.input_keys,
            "output_keys": self.output_keys,
            "used_inputs": self.used_inputs,
            "reference": self.reference,
            "nodes": [
                {
                    "key": n.key,
                    "activation": n.activation,
                    "aggregation": n.aggregation,
                    "bias": n.bias,
                    "bias_hex": n.bias.hex(),
                    "response": n.response,
                    "response_hex": n.response.hex(),
                    "links": [{"from": lk.source.to_json(), "weight": lk.weight, "weight_hex": lk.weight.hex()}
                              for lk in n.links],
                }
                for n in self.nodes
            ],
            "outputs": [r.to_json() for r in self.outputs],
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)


def build_program(pruned: PrunedGraph, ctrnn: CtrnnTiming | None = None) -> Program:
    """Resolve every link of `pruned` into a `Ref` (see module doc) and pin down the outputs.

    `ctrnn` (required exactly when `pruned` was pruned as a CTRNN) fixes what one activation is.
    """
    if (ctrnn is not None) != pruned.ctrnn:
        raise ValueError("a CTRNN program needs its timing (advance_time, time_step), and only a CTRNN has one")
    reference = reference_interpreter()
    input_index = {k: i for i, k in enumerate(pruned.input_keys)}
    position = {ne.key: i for i, ne in enumerate(pruned.nodes)}
    nodes: list[Node] = []
    for pos, ne in enumerate(pruned.nodes):
        links = []
        for src, w in ne.links:
            if src in input_index:
                ref = Ref("input", src, input_index[src])
            elif src in position:
                if not pruned.recurrent and position[src] >= pos:
                    raise ValueError(f"node {ne.key} reads node {src} before neat-python evaluates it")
                ref = Ref("node", src, position[src])
            elif pruned.recurrent:
                ref = Ref("zero", src)
            else:
                raise ValueError(f"node {ne.key} reads node {src}, which neat-python never evaluates")
            links.append(Link(ref, w))
        nodes.append(Node(ne.key, ne.activation, ne.aggregation, ne.bias, ne.response, tuple(links),
                          ne.time_constant))
    outputs = []
    for k in pruned.output_keys:
        if k in position:
            outputs.append(Ref("node", k, position[k]))
        elif pruned.recurrent:
            outputs.append(Ref("zero", k))  # RecurrentNetwork never evaluates an output without links
        else:
            raise ValueError(f"output {k} is not evaluated by neat-python's FeedForwardNetwork")
    return Program(pruned.recurrent, list(pruned.input_keys), list(pruned.output_keys), nodes, outputs,
                   list(pruned.report.used_inputs), reference, pruned.report, ctrnn)


def compile_genome(genome: Any, genome_config: Any, feed_forward: bool | None = None,
                   ctrnn: CtrnnTiming | None = None) -> Program:
    """prune + build_program in one call (`ctrnn`: compile as neat.ctrnn.CTRNN with this timing)."""
    from codegen.prune import prune

    return build_program(prune(genome, genome_config, feed_forward, ctrnn=ctrnn is not None), ctrnn)
