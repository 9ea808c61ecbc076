"""A pruned NEAT genome as a torch module with the same sparse graph, and the exact way back.

Why not a dense MLP: the point of fine-tuning is to keep the evolved controller (its topology, its
activations, its ~20 weights) and only move its numbers, so the result still compiles to the same
tiny firmware and `toolkit verify` still proves it bit for bit. `NeatGraphModule` therefore takes
the genome compiler's own IR (`codegen.ir.Program`: neat-python's node order and link order, dead
ends pruned) and evaluates it node by node in float64, exactly as `FeedForwardNetwork.activate`
does:

    terms_j = value(source_j) * weight_j          (neat-python's link order)
    s       = aggregation(terms)                  (sum: 0.0 + t0, then + t1 + ... left to right)
    value   = activation(bias + response * s)     (neat-python's clamps and constants)

Parameters are the link weights (one per enabled, required connection), and each evaluated node's
bias and response. Multiplication and addition are IEEE-exact in both, so outputs differ from
neat-python's only where torch's `exp`/`tanh`/`sin`/`log`/`pow` round differently from glibc's
(at most an ulp or two per call): `check_equivalence` measures it, and fine-tuning refuses to start
when any output is off by more than `DEFAULT_RTOL` (1e-12) relative, or absolute for outputs below 1.

`write_back` copies the parameters into a deep copy of the genome with `tensor.tolist()`, which
gives the Python float of each float64 exactly; parameters that did not move give back the genome
bit for bit. Recurrent genomes are refused: PPO here is feed-forward (no hidden state in rollouts).
"""

from __future__ import annotations

import copy
import math
import random
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from codegen.ir import Program

# |torch - neat| <= DEFAULT_RTOL * max(|neat|, 1): relative for outputs of magnitude >= 1, absolute
# below (a relative error means nothing for an output at or near 0).
DEFAULT_RTOL = 1e-12

# neat-python's constants, evaluated as Python floats exactly as neat-python evaluates them.
_SELU_LAM = 1.0507009873554804934193349852946
_SELU_ALPHA = 1.6732632423543772848170429916717
_SELU_LAM_ALPHA = _SELU_LAM * _SELU_ALPHA  # `lam * alpha * (exp(z) - 1)` multiplies lam * alpha first


class UnsupportedGenome(ValueError):
    """The genome cannot be fine-tuned here (recurrent, or an activation torch cannot follow)."""


def _activate(name: str, z: torch.Tensor) -> torch.Tensor:
    """neat-python's built-in activation `name` on a float64 tensor (same clamps, same constants).

    Branches that torch.where does not select are computed on clamped arguments so that their
    gradients stay finite (exp of a large unselected z would otherwise give inf * 0 = NaN).
    NaN inputs are not reproduced (Python's min/max turn a NaN into the clamp bound; torch keeps it):
    observations never hold NaN.
    """
    if name == "sigmoid":
        z = torch.clamp(5.0 * z, -60.0, 60.0)
        return 1.0 / (1.0 + torch.exp(-z))
    if name == "tanh":
        return torch.tanh(torch.clamp(2.5 * z, -60.0, 60.0))
    if name == "sin":
        return torch.sin(torch.clamp(5.0 * z, -60.0, 60.0))
    if name == "gauss":
        z = torch.clamp(z, -3.4, 3.4)
        return torch.exp(-5.0 * z**2)
    if name == "relu":
        return torch.where(z > 0.0, z, torch.zeros_like(z))
    if name == "elu":
        return torch.where(z > 0.0, z, torch.exp(torch.clamp(z, max=0.0)) - 1)
    if name == "lelu":
        return torch.where(z > 0.0, z, 0.005 * z)
    if name == "selu":
        return torch.where(z > 0.0, _SELU_LAM * z, _SELU_LAM_ALPHA * (torch.exp(torch.clamp(z, max=0.0)) - 1))
    if name == "softplus":
        z = torch.clamp(5.0 * z, -60.0, 60.0)
        return 0.2 * torch.log(1 + torch.exp(z))
    if name == "identity":
        return z
    if name == "clamped":
        return torch.clamp(z, -1.0, 1.0)
    if name == "inv":
        zero = z == 0.0
        return torch.where(zero, torch.zeros_like(z), 1.0 / torch.where(zero, torch.ones_like(z), z))
    if name == "log":
        return torch.log(torch.clamp(z, min=1e-7))
    if name == "exp":
        return torch.exp(torch.clamp(z, -60.0, 60.0))
    if name == "abs":
        return torch.abs(z)
    if name == "hat":
        v = 1 - torch.abs(z)
        return torch.where(v > 0.0, v, torch.zeros_like(v))
    if name == "square":
        return z**2
    if name == "cube":
        return z**3
    raise UnsupportedGenome(f"activation {name!r} has no torch equivalent here")


def _aggregate(name: str, terms: list[torch.Tensor], like: torch.Tensor) -> torch.Tensor:
    """neat-python's aggregation over `terms` (each [batch]), in link order."""
    if not terms:
        return torch.ones_like(like) if name == "product" else torch.zeros_like(like)
    if name in ("sum", "mean") or (name == "median" and len(terms) <= 2):
        s = 0.0 + terms[0]  # CPython 3.11 sum(): starts from int 0, so the first add is 0.0 + t0
        for t in terms[1:]:
            s = s + t
        return s if name == "sum" else s / float(len(terms))
    if name == "product":
        p = 1.0 * terms[0]
        for t in terms[1:]:
            p = p * t
        return p
    if name == "max":  # Python max(): keep the first, replace only when item > best
        best = terms[0]
        for t in terms[1:]:
            best = torch.where(t > best, t, best)
        return best
    if name == "min":
        best = terms[0]
        for t in terms[1:]:
            best = torch.where(t < best, t, best)
        return best
    if name == "maxabs":  # max(x, key=abs): the first maximal |x| wins
        best = terms[0]
        for t in terms[1:]:
            best = torch.where(torch.abs(t) > torch.abs(best), t, best)
        return best
    if name == "median":  # neat.math_util.median2 for n >= 3
        v, _ = torch.sort(torch.stack(terms, dim=-1), dim=-1)
        n = len(terms)
        if n % 2 == 1:
            return v[..., n // 2]
        return (v[..., n // 2 - 1] + v[..., n // 2]) / 2.0
    raise UnsupportedGenome(f"aggregation {name!r} has no torch equivalent here")


@dataclass(frozen=True)
class _LinkSpec:
    kind: str  # "input" or "node"
    index: int  # input index, or position of the source node
    param: int  # position in NeatGraphModule.weight


class NeatGraphModule(nn.Module):
    """The pruned feed-forward network of a genome, node by node, float64; input [..., num_inputs]."""

    def __init__(self, program: Program) -> None:
        super().__init__()
        if program.recurrent:
            raise UnsupportedGenome(
                "recurrent genomes cannot be fine-tuned: PPO here trains a feed-forward policy (no hidden state "
                "across steps); fine-tune a feed-forward champion (evolved without --recurrent)"
            )
        for n in program.nodes:  # fail now, not in the first forward
            _activate(n.activation, torch.zeros(1, dtype=torch.float64))
            _aggregate(n.aggregation, [], torch.zeros(1, dtype=torch.float64))
        self.num_inputs = program.num_inputs
        self.num_outputs = program.num_outputs
        self.node_keys: list[int] = [n.key for n in program.nodes]
        self.activations: list[str] = [n.activation for n in program.nodes]
        self.aggregations: list[str] = [n.aggregation for n in program.nodes]
        self.link_keys: list[tuple[int, int]] = []  # genome connection key of each weight
        self.links: list[list[_LinkSpec]] = []
        weights: list[float] = []
        for n in program.nodes:
            specs = []
            for lk in n.links:
                if lk.source.kind not in ("input", "node"):
                    raise UnsupportedGenome(f"node {n.key} reads {lk.source.kind!r}, not an input or a node")
                specs.append(_LinkSpec(lk.source.kind, lk.source.index, len(weights)))
                self.link_keys.append((lk.source.key, n.key))
                weights.append(lk.weight)
            self.links.append(specs)
        self.outputs: list[int] = []
        for ref in program.outputs:
            if ref.kind != "node":
                raise UnsupportedGenome(f"output {ref.key} is not computed by a node")
            self.outputs.append(ref.index)
        f64 = torch.float64
        self.weight = nn.Parameter(torch.tensor(weights, dtype=f64))
        self.bias = nn.Parameter(torch.tensor([n.bias for n in program.nodes], dtype=f64))
        self.response = nn.Parameter(torch.tensor([n.response for n in program.nodes], dtype=f64))

    @property
    def num_parameters(self) -> int:
        return int(self.weight.numel() + self.bias.numel() + self.response.numel())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        squeeze = x.dim() == 1
        if squeeze:
            x = x.unsqueeze(0)
        x = x.to(torch.float64)
        if x.shape[-1] != self.num_inputs:
            raise ValueError(f"expected {self.num_inputs} inputs, got {x.shape[-1]}")
        like = x[..., 0]
        values: list[torch.Tensor] = []
        for pos, specs in enumerate(self.links):
            terms = [(x[..., s.index] if s.kind == "input" else values[s.index]) * self.weight[s.param] for s in specs]
            s = _aggregate(self.aggregations[pos], terms, like)
            values.append(_activate(self.activations[pos], self.bias[pos] + self.response[pos] * s))
        out = torch.stack([values[i] for i in self.outputs], dim=-1)
        return out.squeeze(0) if squeeze else out

    def parameter_lists(self) -> tuple[list[float], list[float], list[float]]:
        """(weights, biases, responses) as exact Python floats."""
        return self.weight.detach().tolist(), self.bias.detach().tolist(), self.response.detach().tolist()


def program_for(genome: Any, genome_config: Any) -> Program:
    """The genome compiler's pruned IR of a feed-forward genome (what export and verify compile)."""
    from codegen.ir import compile_genome

    if not genome_config.feed_forward:
        raise UnsupportedGenome(
            "recurrent genomes cannot be fine-tuned: PPO here trains a feed-forward policy (no hidden state "
            "across steps); fine-tune a feed-forward champion (evolved without --recurrent)"
        )
    return compile_genome(genome, genome_config, True)


def module_for(genome: Any, genome_config: Any) -> NeatGraphModule:
    """`NeatGraphModule` of a genome (pruned with codegen first)."""
    return NeatGraphModule(program_for(genome, genome_config))


def write_back(module: NeatGraphModule, genome: Any) -> Any:
    """A deep copy of `genome` carrying the module's weights, biases and responses (exact floats)."""
    weights, biases, responses = module.parameter_lists()
    bad = [v for v in (*weights, *biases, *responses) if not math.isfinite(v)]
    if bad:
        raise ValueError(f"{len(bad)} trained parameters are not finite (training diverged); nothing written")
    out = copy.deepcopy(genome)
    for (src, dst), w in zip(module.link_keys, weights, strict=True):
        out.connections[(src, dst)].weight = w
    for key, b, r in zip(module.node_keys, biases, responses, strict=True):
        out.nodes[key].bias = b
        out.nodes[key].response = r
    return out


def out_of_range(genome: Any, module: NeatGraphModule, genome_config: Any) -> dict[str, int]:
    """How many trained parameters lie outside the config's mutation bounds (informational)."""
    gc = genome_config
    w_lo, w_hi = float(gc.weight_min_value), float(gc.weight_max_value)
    b_lo, b_hi = float(gc.bias_min_value), float(gc.bias_max_value)
    r_lo, r_hi = float(gc.response_min_value), float(gc.response_max_value)
    return {
        "weight": sum(1 for k in module.link_keys if not w_lo <= genome.connections[k].weight <= w_hi),
        "bias": sum(1 for k in module.node_keys if not b_lo <= genome.nodes[k].bias <= b_hi),
        "response": sum(1 for k in module.node_keys if not r_lo <= genome.nodes[k].response <= r_hi),
    }


# ---- equivalence with neat-python -------------------------------------------------------------------

@dataclass
class Equivalence:
    """How closely the module reproduces neat-python's `activate` over some input vectors."""

    vectors: int
    outputs: int
    bit_identical: int  # outputs with the same IEEE bits
    max_abs_error: float
    max_error: float  # max |torch - neat| / max(|neat|, 1): what the tolerance bounds
    max_rel_error: float  # max |torch - neat| / |neat| over outputs with |neat| >= 1e-6 (information)
    failures: int  # outputs with |torch - neat| > rtol * max(|neat|, 1)
    rtol: float

    @property
    def ok(self) -> bool:
        return self.failures == 0

    def to_dict(self) -> dict[str, Any]:
        return {"vectors": self.vectors, "outputs": self.outputs, "bit_identical": self.bit_identical,
                "max_abs_error": self.max_abs_error, "max_error": self.max_error,
                "max_rel_error": self.max_rel_error, "failures": self.failures, "rtol": self.rtol, "ok": self.ok}

    def summary(self) -> str:
        return (f"{self.vectors} vectors: {self.bit_identical}/{self.outputs} outputs bit-identical, max error "
                f"{self.max_error:.3g} (|d| / max(|neat|, 1); tolerance {self.rtol:g}), max abs {self.max_abs_error:.3g}, "
                f"max rel {self.max_rel_error:.3g} (|neat| >= 1e-6)")


def check_equivalence(module: NeatGraphModule, network: Any, inputs: Sequence[Sequence[float]],
                      rtol: float = DEFAULT_RTOL) -> Equivalence:
    """Compare `module` with neat-python's `network.activate` on every vector of `inputs`."""
    rows = [[float(v) for v in vec] for vec in inputs]
    with torch.no_grad():
        got = module(torch.tensor(rows, dtype=torch.float64)).tolist() if rows else []
    n_out = 0
    same = 0
    fails = 0
    max_abs = 0.0
    max_err = 0.0
    max_rel = 0.0
    for vec, g in zip(rows, got, strict=True):
        exp = [float(v) for v in network.activate(vec)]
        for a, b in zip(exp, g, strict=True):
            n_out += 1
            if struct.pack("<d", a) == struct.pack("<d", b):
                same += 1
                continue
            if a == b or (math.isnan(a) and math.isnan(b)):  # -0.0 vs 0.0, or two NaNs: no error
                continue
            err = abs(a - b)
            if not math.isfinite(err):
                fails += 1
                max_abs = max_err = math.inf
                continue
            scaled = err / max(abs(a), 1.0)
            max_abs = max(max_abs, err)
            max_err = max(max_err, scaled)
            if abs(a) >= 1e-6:
                max_rel = max(max_rel, err / abs(a))
            if scaled > rtol:
                fails += 1
    return Equivalence(len(rows), n_out, same, max_abs, max_err, max_rel, fails, rtol)


def random_vectors(program: Program, count: int, seed: int,
                   ranges: Sequence[tuple[float, float]] | None = None) -> list[list[float]]:
    """Random inputs within the sensor ranges when known, else Gaussians at several scales (codegen's)."""
    from codegen.verify import random_inputs

    return random_inputs(program, random.Random(seed), count, ranges)


def layout_ranges(layout: dict[str, Any] | None) -> list[tuple[float, float]] | None:
    """(low, high) per input from a sensor layout dict, or None."""
    if not layout or not layout.get("inputs"):
        return None
    try:
        return [(float(s["low"]), float(s["high"])) for s in layout["inputs"]]
    except (KeyError, TypeError, ValueError):
        return None
