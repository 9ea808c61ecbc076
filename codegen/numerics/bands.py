"""Arguments that drive each activation through the bands where its float64 arithmetic cancels.

Why: a soft-float routine that misrounds only for some exponent gaps (libgcc's Thumb-2
``__aeabi_dsub`` at a gap of 33, issue 25) is invisible to random inputs: ``exp(z) - 1`` in elu
meets it only for z in about [-22.87, -22.18]. These bands are where an activation adds or
subtracts operands whose exponents differ by ``GAPS`` (around 32, the word size of the core):
``exp(t) - 1`` and ``1 + exp(t)`` with exp(t) near 2^-k or 2^k (elu, selu, sigmoid, softplus, exp,
gauss), ``t/(t + 2)`` in tanh, ``1 - |z|`` in hat, log near 1, sin near multiples of pi/2, and
``bias + response * s`` near powers of two for every activation.

``activation_args`` gives those arguments z per activation (the property tests and the per-
activation probe use them); ``band_inputs`` turns them into input vectors of a real program, for
the nodes that read only inputs (z = bias + response * w * x there), so ``verify --board`` sees
them on the genome itself.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

from codegen.ir import Program
from codegen.numerics import portable_math as pm

LN2 = math.log(2.0)
GAPS: tuple[int, ...] = tuple(range(30, 37))
# issue 25: pm_exp(z) = 0x1.3b2d5d8ef8128p-33, and pm_exp(z) - 1.0 is misrounded by libgcc's M4 dsub
ISSUE25_EXP = float.fromhex("0x1.3b2d5d8ef8128p-33")


def issue25_z() -> float:
    """The z whose portable exp is exactly ``ISSUE25_EXP`` (found by stepping ulps from log())."""
    z = math.log(ISSUE25_EXP)
    for _ in range(64):
        e = pm.exp(z)
        if e == ISSUE25_EXP:
            return z
        z = math.nextafter(z, math.inf if e < ISSUE25_EXP else -math.inf)
    return math.log(ISSUE25_EXP)  # pragma: no cover - pm.exp is within an ulp of exp


def _binade(lo: float, hi: float, n: int, rng: random.Random) -> list[float]:
    """n points of [lo, hi): the ends, evenly spaced ones and random ones."""
    pts = [lo, math.nextafter(hi, lo)]
    pts += [lo + (hi - lo) * (i + 0.5) / max(n // 2, 1) for i in range(max(n // 2, 1))]
    pts += [rng.uniform(lo, hi) for _ in range(max(n - len(pts), 0))]
    return pts


def _exp_args(n: int, rng: random.Random, gaps: Sequence[int]) -> tuple[list[float], list[float]]:
    """t with exp(t) in [2^-(k+1), 2^-k) (negative t) and in [2^k, 2^(k+1)) (positive t), k in gaps."""
    neg, pos = [], []
    for k in gaps:
        neg += _binade(-(k + 1) * LN2, -k * LN2, n, rng)
        pos += _binade(k * LN2, (k + 1) * LN2, n, rng)
    return neg, pos


def _near_powers(n: int, rng: random.Random, gaps: Sequence[int], scale: float = 1.0) -> list[float]:
    """±scale * 2^j * (1 ± 2^-k u): sums and differences with a gap of k next to a power of two."""
    out = []
    for k in gaps:
        for _ in range(n):
            j = rng.choice((0, 0, -1, 1, 2, -2, 3))
            u = rng.uniform(1.0, 2.0)
            v = scale * 2.0**j * (1.0 + rng.choice((1.0, -1.0)) * 2.0**-k * u)
            out.append(v if rng.random() < 0.5 else -v)
        out += [scale * 2.0**-k * rng.uniform(1.0, 2.0) * rng.choice((1.0, -1.0)) for _ in range(max(n // 2, 1))]
    return out


def activation_args(activation: str, per_band: int = 8, seed: int = 25,
                    gaps: Sequence[int] = GAPS) -> list[float]:
    """Arguments z of ``activation`` (neat-python's, before its own scaling) in its cancellation bands."""
    rng = random.Random(f"{seed}-{activation}")
    neg, pos = _exp_args(per_band, rng, gaps)
    zs: list[float] = []
    if activation in ("elu", "selu", "exp"):
        zs += neg + pos + [issue25_z()]
    elif activation == "sigmoid":  # 1 + exp(-5z)
        zs += [-t / 5.0 for t in neg + pos]
    elif activation == "softplus":  # log(1 + exp(5z))
        zs += [t / 5.0 for t in neg + pos]
    elif activation == "tanh":  # t = expm1(2|x|), x = 2.5z; t/(t + 2): t tiny or t huge
        zs += [s * t / 5.0 for t in pos for s in (1.0, -1.0)]
        zs += [s * 2.0**-k * rng.uniform(1.0, 2.0) / 2.5 for k in gaps for _ in range(per_band) for s in (1.0, -1.0)]
    elif activation == "gauss":  # exp(-5 z^2)
        zs += [s * math.sqrt(-t / 5.0) for t in neg for s in (1.0, -1.0)]
    elif activation == "sin":  # 5z next to a multiple of pi/2: the reduction cancels
        zs += [(j * math.pi / 2.0) / 5.0 * (1.0 + s * 2.0**-k * rng.uniform(1.0, 2.0))
               for k in gaps for j in range(-38, 39, 7) for s in (1.0, -1.0)]
    elif activation == "log":  # log(1 + f), f tiny; and near other powers of two
        zs += [abs(v) for v in _near_powers(per_band, rng, gaps)]
    elif activation == "hat":  # 1 - |z|
        zs += _near_powers(per_band, rng, gaps)
    zs += _near_powers(max(per_band // 2, 1), rng, gaps)  # bias + response * s, and the rest of every activation
    return zs


def band_inputs(program: Program, limit: int = 512, per_band: int = 2, seed: int = 25) -> list[list[float]]:
    """Input vectors that put the z of input-only nodes (sum/mean) into their activation's bands.

    For such a node z = bias + response * (w * x) / n with every other input 0, so x follows from
    the wanted z (rounded, which keeps it inside the band). At most ``limit`` vectors, spread over
    the nodes round-robin.
    """
    n_in = program.num_inputs
    per_node: list[list[list[float]]] = []
    for node in program.nodes:
        if node.aggregation not in ("sum", "mean") or not node.links or not node.response:
            continue
        if any(lk.source.kind != "input" for lk in node.links):
            continue
        div = float(len(node.links)) if node.aggregation == "mean" else 1.0
        vecs = []
        for i, lk in enumerate(node.links):
            if not lk.weight or not math.isfinite(lk.weight):
                continue
            args = activation_args(node.activation, per_band, seed + i)
            for z in args:
                x = (z - node.bias) / node.response * div / lk.weight
                if math.isfinite(x):
                    v = [0.0] * n_in
                    v[lk.source.index] = x
                    vecs.append(v)
        if vecs:
            per_node.append(vecs)
    out: list[list[float]] = []
    k = 0
    while len(out) < limit and any(k < len(v) for v in per_node):
        out += [v[k] for v in per_node if k < len(v)]
        k += 1
    return out[:limit]
