"""What an exported controller's inputs and outputs mean, and how exact it is: one plain-data description.

Why: a firmware integrator holding only ``controller.h`` must be able to fill ``in[]`` and read
``out[]`` without the pickle or the Graphviz picture. The description built here is rendered into the
header / MicroPython module (comments and constants) and written to ``<name>.manifest.json``
(schema: docs/manifest.md), so the three always agree.

Every string in it that came from a file (layout and input names, units, descriptions, scenario) is
*data*: templates must pass it through a ``codegen.text`` filter, and the only identifiers derived
from it (``<NAME>_IN_<INPUT>`` macros, ``IN_<INPUT>`` constants) go through ``checked_identifier`` --
an input whose name is not an identifier simply gets no macro. ``codegen`` does not import ``sim``:
the output meaning (v_max, omega_max, the simulator's clipping) is passed in by the command layer.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from typing import Any

from codegen.text import checked_identifier

__all__ = ["ExportFacts", "OutputMeaning", "build", "describe", "exactness", "macro_name", "c_number", "py_number"]

GENERIC_NOTE = ("the source carries no sensor layout (plain pickle or network JSON): inputs and outputs have "
                "generic names in0.., out0.. and no recorded unit or range")


@dataclass(frozen=True)
class OutputMeaning:
    """One rover output as the simulator (sim/rover.py DriveLimits) reads it; given by the command layer."""

    name: str
    unit: str
    low: float
    high: float
    scale: float
    scale_unit: str
    description: str


def c_number(x: float) -> str | None:
    """A finite float as a C double literal that reads back exactly (repr round-trips); None if not finite."""
    x = float(x)
    if not math.isfinite(x):
        return None
    text = repr(x)
    return text if any(ch in text for ch in ".en") else text + ".0"


def py_number(x: float) -> str | None:
    """A finite float as a Python literal; None if not finite (MicroPython has no `inf` literal)."""
    x = float(x)
    return repr(x) if math.isfinite(x) else None


def macro_name(prefix: str, kind: str, name: object) -> str | None:
    """``<PREFIX>_<KIND>_<NAME>`` when `name` is an identifier (checked_identifier), else None.

    Why refuse rather than mangle: a mangled name (``hazard level`` -> ``HAZARD_LEVEL``) could collide
    with another input's and silently index the wrong sensor; no macro is a compile error instead.
    """
    try:
        checked_identifier(name, "input name")
        return checked_identifier(f"{prefix}_{kind}_{str(name).upper()}", "macro")
    except ValueError:
        return None


def _float_or_none(x: Any) -> float | None:
    """A finite float, else None (a manifest is strict JSON; a header needs a finite literal)."""
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if math.isfinite(v) else None


def _text(x: Any, limit: int = 200) -> str:
    return "" if x is None else str(x)[:limit]


def command_control_dt(command: Any) -> float | None:
    """The --control-dt the bundle's evolve command used, if it names one (None otherwise)."""
    import shlex

    try:
        parts = shlex.split(str(command or ""))
        v = float(parts[parts.index("--control-dt") + 1])
    except (ValueError, IndexError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def _positive(x: Any) -> float | None:
    """`x` as a float when it is a finite positive number (the run spec's control period), else None."""
    if isinstance(x, bool) or not isinstance(x, int | float) or not (math.isfinite(x) and x > 0):
        return None
    return float(x)


@dataclass(frozen=True)
class ExportFacts:
    """What the command layer knows about an export beyond the genome: where it came from, what it drives.

    Why a separate object: `codegen` renders from the IR alone (verification builds, tests), and only
    `toolkit export` knows the source file, its layout and the rover's output scaling (from `sim`).
    """

    layout: dict[str, Any] | None = None
    outputs: tuple[OutputMeaning, ...] | None = None
    meta: dict[str, Any] | None = None
    source_kind: str | None = None
    source_name: str | None = None
    source_sha256: str | None = None
    toolkit_version: str | None = None
    output_note: str = ""


def describe(num_inputs: int, num_outputs: int, used_inputs: list[int], prefix: str,
             layout: dict[str, Any] | None, outputs: list[OutputMeaning] | None,
             meta: dict[str, Any] | None = None, output_note: str = "") -> dict[str, Any]:
    """The interface of a controller with `num_inputs`/`num_outputs`, named from `layout` when it fits.

    A layout whose input list does not have exactly `num_inputs` entries is not used (generic names
    instead, and the description says so): names that do not match the genome would be worse than none.
    `outputs` (the rover's meaning of out[0], out[1]) is used only when it has `num_outputs` entries and
    the source has a layout, i.e. it is a rover champion.
    """
    used = set(used_inputs)
    specs = (layout or {}).get("inputs") if isinstance(layout, dict) else None
    has_layout = isinstance(specs, list) and len(specs) == num_inputs and num_inputs > 0
    note = ""
    if layout and not has_layout:
        note = (f"the source's layout lists {len(specs) if isinstance(specs, list) else 'no'} inputs, the genome "
                f"has {num_inputs}: generic names used")
    elif not layout:
        note = GENERIC_NOTE
    encoding = str((layout or {}).get("lidar_encoding", "range")) if has_layout else None
    range_m = _float_or_none((layout or {}).get("lidar_range_m")) if has_layout else None
    lidar_width = None
    if has_layout:
        sectors = layout.get("lidar_sectors")
        lidar_width = _float_or_none(sectors if sectors is not None else layout.get("lidar_rays"))
        if lidar_width is None or not (0 < lidar_width <= num_inputs) or lidar_width != int(lidar_width):
            lidar_width = None  # a layout from a file may say anything; claim no LIDAR block then
    inputs: list[dict[str, Any]] = []
    for i in range(num_inputs):
        spec = specs[i] if has_layout and isinstance(specs[i], dict) else {}
        name = _text(spec.get("name"), 64) if spec.get("name") is not None else f"in{i}"
        is_lidar = has_layout and lidar_width is not None and i < lidar_width
        inputs.append({
            "index": i,
            "name": name,
            "unit": _text(spec.get("unit")) if spec else "",
            "low": _float_or_none(spec.get("low")) if spec else None,
            "high": _float_or_none(spec.get("high")) if spec else None,
            "description": _text(spec.get("description")) if spec else "",
            "encoding": (encoding if is_lidar else None),
            "used": i in used,
        })
    _add_macros(inputs, prefix, "IN")
    if outputs is not None and has_layout and len(outputs) == num_outputs:
        outs = [{"index": k, "name": o.name, "unit": o.unit, "low": o.low, "high": o.high, "scale": o.scale,
                 "scale_unit": o.scale_unit, "description": o.description} for k, o in enumerate(outputs)]
    else:
        outs = [{"index": k, "name": f"out{k}", "unit": "", "low": None, "high": None, "scale": None,
                 "scale_unit": "", "description": ""} for k in range(num_outputs)]
        output_note = "no recorded meaning (not a rover champion bundle)"
    _add_macros(outs, prefix, "OUT")
    meta = meta or {}
    data: dict[str, Any] = {
        "layout": None if not has_layout else {
            "name": _text(layout.get("name")),
            "scenario": _text(layout.get("scenario")),
            "lidar_range_m": range_m,
            "lidar_encoding": encoding,
            "lidar_sectors": layout.get("lidar_sectors") if isinstance(layout.get("lidar_sectors"), int) else None,
            "lidar_rays": layout.get("lidar_rays") if isinstance(layout.get("lidar_rays"), int) else None,
            "lidar_inputs": int(lidar_width) if lidar_width is not None else None,
        },
        "layout_note": note,
        "control_dt_s": _positive(meta.get("control_dt")) or command_control_dt(meta.get("command")),
        "scenario": _text(meta.get("scenario")) if meta.get("scenario") is not None else None,
        "inputs": inputs,
        "outputs": outs,
        "output_note": output_note,
    }
    return data


def build(num_inputs: int, num_outputs: int, used_inputs: list[int], name: str, target: str, numeric: str,
          math_mode: str, frac_bits: int = 16, libm: str = "", facts: ExportFacts | None = None) -> dict[str, Any]:
    """The complete interface of one rendered export: `describe` plus mode, exactness and provenance.

    Rendering (header, module) and the manifest both call this with the same arguments, so what
    the comments say and what the JSON says cannot differ.
    """
    facts = facts or ExportFacts()
    data = describe(num_inputs, num_outputs, used_inputs, name, facts.layout,
                    list(facts.outputs) if facts.outputs is not None else None, facts.meta, facts.output_note)
    data["numeric"] = numeric
    data["math"] = math_mode
    data["value_type"] = {"float64": "double", "float32": "float", "fixed": "int32_t"}[numeric]
    data["frac_bits"] = frac_bits if numeric == "fixed" else None
    data["exactness"] = exactness(numeric, math_mode, target, libm, frac_bits)
    data["source"] = {"kind": facts.source_kind, "name": facts.source_name, "sha256": facts.source_sha256}
    data["toolkit_version"] = facts.toolkit_version
    for kind in ("inputs", "outputs"):
        for it in data[kind]:
            it["py_const"] = _py_const("IN" if kind == "inputs" else "OUT", it)
            it["c_low"] = c_number(it["low"]) if it["low"] is not None else None
            it["c_high"] = c_number(it["high"]) if it["high"] is not None else None
            it["py_low"] = py_number(it["low"]) if it["low"] is not None else None
            it["py_high"] = py_number(it["high"]) if it["high"] is not None else None
            it["c_scale"] = c_number(it["scale"]) if it.get("scale") is not None else None
    data["c_ranges"] = all(it["c_low"] is not None and it["c_high"] is not None for it in data["inputs"])
    data["py_ranges"] = all(it["py_low"] is not None and it["py_high"] is not None for it in data["inputs"])
    rng = (data["layout"] or {}).get("lidar_range_m")
    data["lidar_range_c"] = c_number(rng) if rng is not None else None
    data["manifest_file"] = f"{name}.manifest.json"
    return data


# Keys `build` adds only for the templates (literal spellings); the manifest leaves them out.
RENDER_ONLY = ("c_low", "c_high", "py_low", "py_high", "c_scale", "py_const")


def manifest_view(data: dict[str, Any]) -> dict[str, Any]:
    """`build`'s result without the template-only literal spellings: what `<name>.manifest.json` records."""
    out = {k: v for k, v in data.items() if k not in ("c_ranges", "py_ranges", "lidar_range_c", "manifest_file")}
    for kind in ("inputs", "outputs"):
        out[kind] = [{k: v for k, v in it.items() if k not in RENDER_ONLY} for it in data[kind]]
    return out


def _py_const(kind: str, item: dict[str, Any]) -> str | None:
    """``IN_<NAME>`` / ``OUT_<NAME>`` for the MicroPython module: only where the C macro exists too."""
    if item.get("macro") is None:
        return None
    try:
        return checked_identifier(f"{kind}_{str(item['name']).upper()}", "constant")
    except ValueError:
        return None


def _add_macros(items: list[dict[str, Any]], prefix: str, kind: str) -> None:
    """Give each item its macro name, or None where the name is not an identifier or two names collide."""
    macros = [macro_name(prefix.upper(), kind, it["name"]) for it in items]
    counts = Counter(m for m in macros if m)
    for it, m in zip(items, macros, strict=True):
        it["macro"] = m if m and counts[m] == 1 else None


_LIBM_RE = re.compile(r"[^\x20-\x7e]")


def exactness(numeric: str, math_mode: str, target: str, libm: str = "", frac_bits: int = 16) -> dict[str, Any]:
    """What the export is bit-exact against, and on which targets (the claims docs/numerics.md makes).

    Why one function: the header comment, the manifest and the line `toolkit export` prints must say
    the same thing, and only what `toolkit verify` checks for that mode and target.
    """
    libm_name = _LIBM_RE.sub("?", libm.strip()) or "this machine's libm"
    if numeric == "float64" and math_mode == "libm":
        reference = "neat-python"
        if target == "c":
            on = [f"host gcc/clang linked against the libm neat-python uses ({libm_name})"]
            off = ["Cortex-M (newlib libm)", "MicroPython VM (musl-derived libm)"]
        else:
            on = [f"CPython with the libm neat-python uses ({libm_name})"]
            off = ["MicroPython VM (its libm differs by up to 1 ulp)"]
        advice = "use --math portable for those"
        deviation = "none on the listed targets"
    elif numeric == "float64":
        reference = "the toolkit's portable float64 reference (neat-python's order of operations, portable math)"
        on = (["host gcc/clang", "Cortex-M4 (soft double)", "MicroPython VM (the same mode's .py/.mpy)"]
              if target == "c" else ["MicroPython VM (.py and .mpy)", "CPython", "the C export of the same mode"])
        off = ["neat-python itself: the portable math differs from the host libm by <= 2 ulp per call"]
        advice = ""
        deviation = "a few ulp (4.4e-16 on the reference walker)"
    elif numeric == "float32":
        reference = "the numpy float32 reference (codegen.numerics.portable_math32)"
        on = ["host gcc/clang", "Cortex-M4F (FPv4-SP)"]
        off = ["neat-python itself (float32 rounding)"]
        advice = ""
        deviation = "float32 rounding (about 1e-6)"
    else:
        reference = f"the exact-integer Q{31 - frac_bits}.{frac_bits} reference (codegen.numerics.fixed)"
        on = (["host gcc/clang", "Cortex-M0", "Cortex-M4", "AVR (built and sized, not run)"]
              if target == "c" else ["MicroPython VM (.py and .mpy)", "CPython"])
        off = ["neat-python itself (quantisation and activation tables)"]
        advice = ""
        deviation = f"quantisation (about 1e-3 at Q15.16; 2^-{frac_bits} steps here)"
    line = f"bit-exact vs {'neat-python' if reference == 'neat-python' else reference.split(' (')[0]} on: " \
           + "; ".join(on)
    if numeric == "float64" and math_mode == "libm":
        line += f"; NOT on: {', '.join(off)} ({advice})"
    else:
        line += f"; differs from neat-python's float64 by {deviation}"
    return {"statement": line, "reference": reference, "bit_exact_on": on, "not_bit_exact_on": off,
            "deviation_from_neat_python": deviation}
