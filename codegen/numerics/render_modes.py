"""Render an IR ``Program`` in a numeric mode, and evaluate it with that mode's Python reference.

Modes (``ModeSpec``): numeric ``float64`` | ``float32`` | ``fixed``  x  math ``libm`` | ``portable``.

* ``float64 + libm``    -> the genome compiler's own renderer (``codegen.render``); reference: neat-python.
* ``float64 + portable``-> C (``pm_*`` from ``portable_math.h``) and MicroPython (the same portable
  Python text); reference: ``reference(...)`` here with ``codegen.numerics.portable_math``.
* ``float32`` (portable math only: a libm's float functions differ between host and target, so no
  reference could be bit-exact) -> C ``float`` code, ``controller_activate(const float*, float*)``;
  reference: numpy float32 (``codegen.numerics.portable_math32``).
* ``fixed`` -> integer-only C (``int32_t``, ``#define <NAME>_FRAC_BITS F``) and MicroPython;
  reference: exact Python integers (``codegen.numerics.fixed``).

Why the node code is built here and the file shape lives in templates
(``firmware_templates/numerics/controller_mode.*.j2``): one function, ``_node_ops``, decides the
order of operations of a node for every mode and language, so C, MicroPython and the Python
reference cannot drift apart; the reference interpreter below follows the same order explicitly.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from codegen.interface import ExportFacts
from codegen.ir import Program, Ref
from codegen.numerics import fixed as fx
from codegen.numerics import portable_math as pm
from codegen.numerics import portable_math32 as pm32
from codegen.numerics.constants import f32, trim_hex
from codegen.numerics.portable_c import render_header
from codegen.targets.errors import UnsupportedError
from codegen.templating import TEMPLATE_ROOT
from codegen.templating import render as render_template

NUMERICS = ("float64", "float32", "fixed")
MATHS = ("libm", "portable")

# neat-python's constants (neat/activations.py)
SELU_LAMBDA = 1.0507009873554804934193349852946
SELU_ALPHA = 1.6732632423543772848170429916717
LELU_LEAKY = 0.005
LOG_FLOOR = 1e-7
SOFTPLUS_SCALE = 0.2
GAUSS_CLAMP = 3.4
_FLOAT_ACTS = frozenset({"sigmoid", "tanh", "sin", "gauss", "relu", "elu", "lelu", "selu", "softplus",
                         "identity", "clamped", "inv", "log", "exp", "abs", "hat", "square", "cube"})


@dataclass(frozen=True)
class ModeSpec:
    """A numeric mode: what ``--numeric``/``--math`` (and fixed-point options) select."""

    numeric: str = "float64"
    math: str = "libm"
    frac_bits: int = 16
    table_bits: int = 8

    def __post_init__(self) -> None:
        if self.numeric not in NUMERICS:
            raise ValueError(f"unknown numeric mode {self.numeric!r} (choose from {', '.join(NUMERICS)})")
        if self.math not in MATHS:
            raise ValueError(f"unknown math {self.math!r} (choose from {', '.join(MATHS)})")
        if self.numeric == "float32" and self.math == "libm":
            raise UnsupportedError("float32 with --math libm is unsupported: host and target float libms "
                                   "differ, so no reference could match bit for bit; use --math portable")

    @property
    def fixed(self) -> fx.FixedSpec:
        return fx.FixedSpec(self.frac_bits, self.table_bits)

    @property
    def ctype(self) -> str:
        return {"float64": "double", "float32": "float", "fixed": "int32_t"}[self.numeric]

    def label(self) -> str:
        if self.numeric == "fixed":
            return f"fixed Q{31 - self.frac_bits}.{self.frac_bits}"
        return f"{self.numeric} {self.math}"


def check_supported(program: Program, spec: ModeSpec) -> None:
    """Refuse what a mode cannot compute exactly (error message contains "unsupported" + the name)."""
    if spec.numeric == "fixed":
        fx.check_supported(program.activations(), program.aggregations())
    unknown = program.activations() - _FLOAT_ACTS
    if unknown:
        raise UnsupportedError(f"unsupported activation(s) {', '.join(sorted(unknown))}")


# ----------------------------------------------------------------------------------------------
# literals and operand expressions


class _Lang:
    """Target language/mode formatting: literals, operands, statements."""

    def __init__(self, program: Program, spec: ModeSpec, lang: str, name: str):
        self.p, self.spec, self.lang, self.name = program, spec, lang, name
        state = program.state_nodes()
        self.slot = {pos: i for i, pos in enumerate(state)}

    def lit(self, x: float) -> str:
        n = self.spec.numeric
        if n == "fixed":
            return self.ilit(fx.quantize(x, self.spec.frac_bits))
        if n == "float32":
            v = f32(x)
            text = trim_hex(v.hex()) + "f" if self.lang == "c" else repr(v)
        else:
            text = float(x).hex() if self.lang == "c" else repr(float(x))
        return f"({text})" if text.startswith("-") else text

    def ilit(self, v: int) -> str:
        if self.lang == "c":
            return f"INT32_C({v})" if v >= 0 else f"(-INT32_C({-v}))"
        return str(v) if v >= 0 else f"({v})"

    def operand(self, ref: Ref) -> str:
        if ref.kind == "input":
            return f"in[{ref.index}]" if self.lang == "c" else f"inp[{ref.index}]"
        if ref.kind == "zero":
            return self.ilit(0) if self.spec.numeric == "fixed" else self.lit(0.0)
        if self.p.recurrent:
            return f"{self.name}_state[{self.slot[ref.index]}]" if self.lang == "c" else f"_state[{self.slot[ref.index]}]"
        return f"v{ref.index}"


def _node_ops(lang: _Lang, node: Any) -> list[str]:
    """Statements computing node value ``z`` (before activation) in the language of ``lang``.

    Float modes: neat-python's order — terms ``value * weight``, sum from 0.0 left to right,
    ``z = bias + response * s``. Fixed mode: the same order with saturating ``ADD``/``MUL``.
    """
    c = lang.lang == "c"
    end = ";" if c else ""
    fixed = lang.spec.numeric == "fixed"
    terms: list[str] = []
    for lk in node.links:
        a, w = lang.operand(lk.source), lang.lit(lk.weight)
        terms.append(f"FX_MUL({a}, {w})" if fixed and c else f"_fx_mul({a}, {w})" if fixed else f"{a} * {w}")
    add = (lambda x, y: f"FX_ADD({x}, {y})") if (fixed and c) else (lambda x, y: f"_fx_add({x}, {y})") \
        if fixed else (lambda x, y: f"{x} + {y}")
    mul = (lambda x, y: f"FX_MUL({x}, {y})") if (fixed and c) else (lambda x, y: f"_fx_mul({x}, {y})") \
        if fixed else (lambda x, y: f"{x} * {y}")
    zero = lang.ilit(0) if fixed else lang.lit(0.0)
    one = lang.ilit(1 << lang.spec.frac_bits) if fixed else lang.lit(1.0)
    absf = ("FX_ABS" if c else "_fx_abs") if fixed else ("ABS" if c else "abs")
    out: list[str] = []
    agg, n = node.aggregation, len(terms)
    if agg in ("sum", "mean") or (agg == "median" and n <= 2):
        if n == 0:
            out.append(f"s = {zero}{end}")
        else:
            out.append(f"s = {add(zero, terms[0])}{end}")
            out += [f"s = {add('s', t)}{end}" for t in terms[1:]]
            if agg != "sum":
                if fixed:
                    out.append(f"s = {'FX_DIV_N' if c else '_fx_div_n'}(s, {n}){end}")
                else:
                    out.append(f"s = s / {lang.lit(float(n))}{end}")
    elif agg == "product":
        out.append(f"s = {one}{end}")
        out += [f"s = {mul('s', '(' + t + ')')}{end}" for t in terms]
    elif agg in ("max", "min"):
        if n == 0:
            out.append(f"s = {zero}{end}")
        else:
            op = ">" if agg == "max" else "<"
            out.append(f"s = {terms[0]}{end}")
            for t in terms[1:]:
                out.append(f"x = {t}{end}")
                out.append(f"if (x {op} s) {{ s = x; }}" if c else f"if x {op} s:\n        s = x")
    elif agg == "maxabs":
        if n == 0:
            out.append(f"s = {zero}{end}")
        else:
            out.append(f"s = {terms[0]}{end}")
            for t in terms[1:]:
                out.append(f"x = {t}{end}")
                out.append(f"if ({absf}(x) > {absf}(s)) {{ s = x; }}" if c else f"if {absf}(x) > {absf}(s):\n        s = x")
    elif agg == "median":
        arr = "m"
        if c:
            out.append(f"{{ {lang.spec.ctype if not fixed else 'int32_t'} {arr}[{n}];")
            out += [f"{arr}[{i}] = {t};" for i, t in enumerate(terms)]
            out.append(f"s = {lang.name}_median({arr}, {n}); }}")
        else:
            out.append(f"s = _median([{', '.join(terms)}])")
    else:  # pragma: no cover - rejected by check_supported / the IR
        raise UnsupportedError(f"unsupported aggregation {agg}")
    out.append(f"z = {add(lang.lit(node.bias), mul(lang.lit(node.response), 's'))}{end}")
    return out


def _banner(program: Program, spec: ModeSpec, target: str) -> list[str]:
    ref = program.reference
    return [
        f"Generated by the rover toolkit ({target}, numeric mode {spec.label()}). Do not edit.",
        f"Network: neat-python {ref.get('neat_python', '?')} "
        f"{'RecurrentNetwork' if program.recurrent else 'FeedForwardNetwork'}; "
        f"{program.num_inputs} inputs ({len(program.used_inputs)} used), {program.num_outputs} outputs, "
        f"{len(program.nodes)} nodes, {program.num_links} links.",
        "Reference: " + {
            "float64": "codegen.numerics.render_modes.reference (portable float64 math, CPython 3.11 order)",
            "float32": "numpy float32 reference (codegen.numerics.portable_math32)",
            "fixed": "exact Python integer reference (codegen.numerics.fixed)",
        }[spec.numeric],
        # The program's fingerprint and the mode, not a date: the same genome in the same mode always
        # renders to the same bytes (as the genome compiler's banner, codegen/render.py).
        f"Program fingerprint sha256:{hashlib.sha256(program.to_json(indent=None).encode()).hexdigest()[:16]}.",
    ]


def _context(program: Program, spec: ModeSpec, lang: str, name: str,
             facts: ExportFacts | None = None) -> dict[str, Any]:
    from codegen.render import interface

    check_supported(program, spec)
    L = _Lang(program, spec, lang, name)
    state = program.state_nodes()
    read = {r.index for r in program.outputs if r.kind == "node"} | set(state)
    read |= {lk.source.index for n in program.nodes for lk in n.links if lk.source.kind == "node"}
    nodes = [{"pos": pos, "key": n.key, "var": f"v{pos}", "activation": n.activation,
              "aggregation": n.aggregation, "n": len(n.links), "ops": _node_ops(L, n), "unread": pos not in read}
             for pos, n in enumerate(program.nodes)]
    zero = L.ilit(0) if spec.numeric == "fixed" else L.lit(0.0)
    ctx: dict[str, Any] = {
        "name": name, "NAME": name.upper(), "banner": _banner(program, spec, lang),
        "numeric": spec.numeric, "T": spec.ctype,
        "num_inputs": program.num_inputs, "num_outputs": program.num_outputs,
        "used_inputs": program.used_inputs, "recurrent": program.recurrent,
        "nodes": nodes,
        "outputs": [zero if r.kind == "zero" else f"v{r.index}" for r in program.outputs],
        "state": [{"slot": i, "var": f"v{pos}"} for i, pos in enumerate(state)],
        "activations": sorted(program.activations()),
        "need_median": any(n.aggregation == "median" and len(n.links) >= 3 for n in program.nodes),
        "uses_inputs": any(lk.source.kind == "input" for n in program.nodes for lk in n.links),
        "zero": zero,
        "frac_bits": spec.frac_bits,
        "sat": fx.SAT,
        "iface": interface(program, name, "c" if lang == "c" else "micropython", spec.numeric, spec.math,
                           spec.frac_bits, facts),
    }
    if spec.numeric == "fixed":
        ctx["tables"] = _fixed_tables(program, spec, L)
        ctx["fx"] = _fixed_consts(spec, L)
    else:
        pre = "pm_" if spec.numeric == "float64" else "pmf_"
        ctx["fn"] = {k: (pre + k if lang == "c" else "pm_" + k) for k in ("exp", "log", "tanh", "sin", "cube")}
        ctx["K"] = {k: L.lit(v) for k, v in {
            "m60": -60.0, "p60": 60.0, "five": 5.0, "m5": -5.0, "two5": 2.5, "one": 1.0, "mone": -1.0,
            "zero": 0.0, "gauss_hi": GAUSS_CLAMP, "gauss_lo": -GAUSS_CLAMP, "lam": SELU_LAMBDA,
            "alpha": SELU_ALPHA, "leaky": LELU_LEAKY, "log_floor": LOG_FLOOR, "sp": SOFTPLUS_SCALE,
            "two": 2.0}.items()}
    return ctx


def _fixed_tables(program: Program, spec: ModeSpec, L: _Lang) -> list[dict[str, Any]]:
    out = []
    for act in sorted(program.activations() & set(fx.TABLE_SPECS)):
        t = spec.fixed.table(act)
        out.append({"act": act, "lo": L.ilit(t.lo), "hi": L.ilit(t.hi), "shift": t.shift,
                    "count": t.count, "knots": [L.ilit(v) for v in t.values],
                    "first": L.ilit(t.values[0]), "last": L.ilit(t.values[-1]),
                    "half": L.ilit(1 << (t.shift - 1)), "mask": L.ilit((1 << t.shift) - 1)})
    return out


def _fixed_consts(spec: ModeSpec, L: _Lang) -> dict[str, str]:
    q = spec.fixed.q
    return {"one": L.ilit(q(1.0)), "mone": L.ilit(q(-1.0)), "lam": L.ilit(q(SELU_LAMBDA)),
            "leaky": L.ilit(q(LELU_LEAKY)), "sp_cap": L.ilit(q(12.0)),
            "sp_top": L.ilit(q(0.2 * math.log1p(math.exp(60.0)))), "elu_floor": L.ilit(q(-1.0)),
            "selu_floor": L.ilit(q(-SELU_LAMBDA * SELU_ALPHA)), "sat": L.ilit(fx.SAT),
            "half": L.ilit(1 << (spec.frac_bits - 1))}


def render_c(program: Program, spec: ModeSpec, name: str = "controller",
             facts: ExportFacts | None = None) -> dict[str, str]:
    """C sources for ``spec``: ``<name>.h``, ``<name>.c`` and, for float modes, the portable header.

    ``facts`` (``toolkit export``: source, layout, output meaning) name the inputs in the header.
    """
    if spec.numeric == "float64" and spec.math == "libm":
        from codegen.render import render  # the genome compiler owns float64/libm

        return render(program, "c", name, facts=facts)
    ctx = _context(program, spec, "c", name, facts)
    files = {
        f"{name}.h": render_template("numerics/controller_mode.h.j2", **ctx),
        f"{name}.c": render_template("numerics/controller_mode.c.j2", **ctx),
    }
    if spec.numeric == "float64":
        files["portable_math.h"] = render_header("float64")
        # correctly rounded double add/sub for cores where double is in software (Cortex-M0/M3/M4F):
        # libgcc's misrounds there (docs/numerics.md); compiles to nothing where double is in hardware
        files["rover_softdouble.c"] = (TEMPLATE_ROOT / "numerics" / "rover_softdouble.c").read_text()
    elif spec.numeric == "float32":
        files["portable_mathf.h"] = render_header("float32")
    return files


def render_micropython(program: Program, spec: ModeSpec, name: str = "controller",
                       facts: ExportFacts | None = None) -> dict[str, str]:
    """MicroPython module for float64 (libm: the compiler's; portable: ours) and fixed modes."""
    if spec.numeric == "float32":
        raise UnsupportedError("float32 is unsupported on MicroPython (its floats are the port's C double "
                               "or float; use float64 portable or fixed)")
    if spec.numeric == "float64" and spec.math == "libm":
        from codegen.render import render

        return render(program, "micropython", name, facts=facts)
    ctx = _context(program, spec, "py", name, facts)
    ctx["portable_source"] = pm.python_source() if spec.numeric == "float64" else ""
    return {f"{name}.py": render_template("numerics/controller_mode.py.j2", **ctx)}


# ----------------------------------------------------------------------------------------------
# references


def _pymax(a: Any, b: Any) -> Any:
    return b if b > a else a


def _pymin(a: Any, b: Any) -> Any:
    return b if b < a else a


class _FloatOps:
    """float64 portable or float32 arithmetic for the reference interpreter."""

    def __init__(self, numeric: str):
        self.f32 = numeric == "float32"
        self.c = np.float32 if self.f32 else float
        self.m = pm32 if self.f32 else pm

    def act(self, name: str, z: Any) -> Any:
        c, m = self.c, self.m
        if name == "sigmoid":
            z = _pymax(c(-60.0), _pymin(c(60.0), c(5.0) * z))
            return c(1.0) / (c(1.0) + m.exp(-z))
        if name == "tanh":
            return m.tanh(_pymax(c(-60.0), _pymin(c(60.0), c(2.5) * z)))
        if name == "sin":
            return m.sin(_pymax(c(-60.0), _pymin(c(60.0), c(5.0) * z)))
        if name == "gauss":
            z = _pymax(c(-GAUSS_CLAMP), _pymin(c(GAUSS_CLAMP), z))
            return m.exp(c(-5.0) * (z * z))
        if name == "relu":
            return z if z > c(0.0) else c(0.0)
        if name == "elu":
            return z if z > c(0.0) else m.exp(z) - c(1.0)
        if name == "lelu":
            return z if z > c(0.0) else c(LELU_LEAKY) * z
        if name == "selu":
            return c(SELU_LAMBDA) * z if z > c(0.0) else c(SELU_LAMBDA) * c(SELU_ALPHA) * (m.exp(z) - c(1.0))
        if name == "softplus":
            z = _pymax(c(-60.0), _pymin(c(60.0), c(5.0) * z))
            return c(SOFTPLUS_SCALE) * m.log(c(1.0) + m.exp(z))
        if name == "identity":
            return z
        if name == "clamped":
            return _pymax(c(-1.0), _pymin(c(1.0), z))
        if name == "inv":
            return c(0.0) if z == c(0.0) else c(1.0) / z
        if name == "log":
            return m.log(_pymax(c(LOG_FLOOR), z))
        if name == "exp":
            return m.exp(_pymax(c(-60.0), _pymin(c(60.0), z)))
        if name == "abs":
            return abs(z)
        if name == "hat":
            return _pymax(c(0.0), c(1.0) - abs(z))
        if name == "square":
            return z * z
        if name == "cube":
            return m.cube(z)
        raise UnsupportedError(f"unsupported activation {name}")

    def node(self, node: Any, vals: list[Any]) -> Any:
        c = self.c
        terms = [v * c(lk.weight) for v, lk in zip(vals, node.links, strict=True)]
        agg, n = node.aggregation, len(terms)
        if agg in ("sum", "mean") or (agg == "median" and n <= 2):
            s = c(0.0)
            for t in terms:
                s = s + t
            if agg != "sum" and n:
                s = s / c(float(n))
        elif agg == "product":
            s = c(1.0)
            for t in terms:
                s = s * t
        elif agg in ("max", "min"):
            s = terms[0] if terms else c(0.0)
            for t in terms[1:]:
                if (t > s) if agg == "max" else (t < s):
                    s = t
        elif agg == "maxabs":
            s = terms[0] if terms else c(0.0)
            for t in terms[1:]:
                if abs(t) > abs(s):
                    s = t
        elif agg == "median":
            v = sorted(terms)  # CPython's list.sort, like neat.math_util.median2
            s = v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / c(2.0)
        else:  # pragma: no cover
            raise UnsupportedError(f"unsupported aggregation {agg}")
        return self.act(node.activation, c(node.bias) + c(node.response) * s)


class _FixedOps:
    """Exact-integer fixed-point arithmetic (big ints, then saturated) for the reference."""

    def __init__(self, spec: ModeSpec):
        self.F = spec.frac_bits
        self.fs = spec.fixed
        self.tables = {a: self.fs.table(a) for a in fx.TABLE_SPECS}
        self.q = self.fs.q

    def mul(self, a: int, b: int) -> int:
        return fx.mul_exact(a, b, self.F)

    def act(self, name: str, z: int) -> int:
        q = self.q
        if name in ("sigmoid", "tanh", "gauss"):
            return fx.table_eval(self.tables[name], z, None, None)
        if name == "softplus":
            t = self.tables[name]
            if z >= t.hi:
                return z if z < q(12.0) else q(0.2 * math.log1p(math.exp(60.0)))
            return fx.table_eval(t, z, 0, None)
        if name == "elu":
            return z if z > 0 else fx.table_eval(self.tables[name], z, q(-1.0), None)
        if name == "selu":
            return self.mul(q(SELU_LAMBDA), z) if z > 0 else fx.table_eval(
                self.tables[name], z, q(-SELU_LAMBDA * SELU_ALPHA), None)
        if name == "relu":
            return z if z > 0 else 0
        if name == "lelu":
            return z if z > 0 else self.mul(q(LELU_LEAKY), z)
        if name == "identity":
            return z
        if name == "clamped":
            return max(-q(1.0), min(q(1.0), z))
        if name == "abs":
            return abs(z)
        if name == "hat":
            return max(0, q(1.0) - abs(z))
        if name == "square":
            return self.mul(z, z)
        if name == "cube":
            return self.mul(self.mul(z, z), z)
        raise UnsupportedError(f"fixed-point mode: unsupported activation {name}")

    def node(self, node: Any, vals: list[int]) -> int:
        q = self.q
        terms = [self.mul(v, q(lk.weight)) for v, lk in zip(vals, node.links, strict=True)]
        agg, n = node.aggregation, len(terms)
        if agg in ("sum", "mean"):
            s = 0
            for t in terms:
                s = fx.sat(s + t)
            if agg == "mean" and n:
                m = (abs(s) + n // 2) // n
                s = -m if s < 0 else m
        elif agg == "product":
            s = q(1.0)
            for t in terms:
                s = self.mul(s, t)
        elif agg in ("max", "min"):
            s = (max(terms) if agg == "max" else min(terms)) if terms else 0
        elif agg == "maxabs":
            s = terms[0] if terms else 0
            for t in terms[1:]:
                if abs(t) > abs(s):
                    s = t
        else:
            raise UnsupportedError(f"fixed-point mode: unsupported aggregation {agg}")
        return self.act(node.activation, fx.sat(q(node.bias) + self.mul(q(node.response), s)))


@dataclass
class Reference:
    """Python reference of a numeric mode: ``reset()``, ``activate(inputs)`` like neat-python's network.

    float64: Python floats and portable math; float32: np.float32; fixed: raw Q ints in and out
    (use ``quantize_inputs``/``dequantize`` to convert).
    """

    program: Program
    spec: ModeSpec
    _state: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_supported(self.program, self.spec)
        if self.spec.numeric == "float64" and self.spec.math == "libm":
            raise ValueError("float64/libm's reference is neat-python itself")
        self.ops: _FloatOps | _FixedOps = (_FixedOps(self.spec) if self.spec.numeric == "fixed"
                                           else _FloatOps(self.spec.numeric))
        self.reset()

    def _zero(self) -> Any:
        return 0 if self.spec.numeric == "fixed" else self.ops.c(0.0)  # type: ignore[union-attr]

    def reset(self) -> None:
        self._state = [self._zero()] * len(self.program.nodes)

    def activate(self, inputs: Sequence[Any]) -> list[Any]:
        p = self.program
        if self.spec.numeric == "float32":
            inputs = [np.float32(x) for x in inputs]
        elif self.spec.numeric == "float64":
            inputs = [float(x) for x in inputs]
        prev = self._state
        cur = list(prev)
        for pos, node in enumerate(p.nodes):
            vals = []
            for lk in node.links:
                r = lk.source
                if r.kind == "input":
                    vals.append(inputs[r.index])
                elif r.kind == "zero":
                    vals.append(self._zero())
                else:
                    vals.append(prev[r.index] if p.recurrent else cur[r.index])
            cur[pos] = self.ops.node(node, vals)
        self._state = cur
        return [self._zero() if r.kind == "zero" else cur[r.index] for r in p.outputs]

    def quantize_inputs(self, inputs: Sequence[float]) -> list[int]:
        return [fx.quantize(float(x), self.spec.frac_bits) for x in inputs]

    def dequantize(self, outputs: Sequence[int]) -> list[float]:
        return [fx.dequantize(int(v), self.spec.frac_bits) for v in outputs]


def reference(program: Program, spec: ModeSpec) -> Reference:
    """The bit-exact Python reference evaluator of ``program`` in ``spec``."""
    return Reference(program, spec)
