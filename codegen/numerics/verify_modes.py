"""Run one program in a numeric mode on every real target and compare bit patterns.

Why one module: the claim "host C, emulated Cortex-M4 and the MicroPython VM give identical bits"
is checked by feeding the *same* traces (converted once per mode: float32 rounding, Q
quantisation) to each target and to the mode's Python reference, and comparing IEEE bit patterns
(NaN matches NaN: IEEE-754 leaves a NaN result's sign and payload unspecified, and WebAssembly
and x86 really do differ there) or exact integers. ``toolkit verify --numeric`` uses these
functions; the footprint report uses ``codegen.targets.cortex_m``.
"""

from __future__ import annotations

import platform
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from codegen.ir import Program
from codegen.numerics import fixed as fx
from codegen.numerics.render_modes import ModeSpec, reference, render_c, render_micropython
from codegen.targets import host
from codegen.templating import render as render_template

Trace = Sequence[Sequence[float]]


def convert_traces(traces: Sequence[Trace], spec: ModeSpec) -> list[list[list[Any]]]:
    """float64 traces -> the mode's input values (np.float32 / Q ints / floats)."""
    if spec.numeric == "float32":
        with np.errstate(over="ignore"):
            return [[[np.float32(x) for x in v] for v in t] for t in traces]
    if spec.numeric == "fixed":
        return [[[fx.quantize(float(x), spec.frac_bits) for x in v] for v in t] for t in traces]
    return [[[float(x) for x in v] for v in t] for t in traces]


def word(v: Any, spec: ModeSpec) -> str:
    """One value as the harness/bit-comparison word: hex bit pattern or decimal int."""
    if spec.numeric == "float64":
        return f'{struct.unpack("<Q", struct.pack("<d", float(v)))[0]:016x}'
    if spec.numeric == "float32":
        return f"{int(np.float32(v).view(np.uint32)):08x}"
    return str(int(v))


def same(a: Any, b: Any, spec: ModeSpec) -> bool:
    """Bit identity, with every NaN equal to every NaN."""
    if spec.numeric != "fixed" and a != a and b != b:
        return True
    return word(a, spec) == word(b, spec)


def reference_outputs(program: Program, spec: ModeSpec, traces: Sequence[Sequence[Sequence[Any]]]) -> list[list[list[Any]]]:
    """The mode's Python reference over already-converted traces (reset before each)."""
    ref = reference(program, spec)
    out = []
    with np.errstate(all="ignore"):
        for t in traces:
            ref.reset()
            out.append([ref.activate(v) for v in t])
    return out


def _parse_words(words: Sequence[str], spec: ModeSpec) -> list[Any]:
    if spec.numeric == "float64":
        return [struct.unpack("<d", struct.pack("<Q", int(w, 16)))[0] for w in words]
    if spec.numeric == "float32":
        return [np.uint32(int(w, 16)).view(np.float32) for w in words]
    return [int(w) for w in words]


def host_outputs(program: Program, spec: ModeSpec, traces: Sequence[Sequence[Sequence[Any]]], *,
                 cc: str = "gcc", opt: str = "-O2", name: str = "controller",
                 extra_flags: Sequence[str] = ()) -> list[list[list[Any]]]:
    """Build the mode's C with the host compiler and run the traces through it."""
    files = render_c(program, spec, name)
    files["harness.c"] = render_template("numerics/harness_host.c.j2", name=name, NAME=name.upper(),
                                         numeric=spec.numeric, T=spec.ctype)
    flags = ["-Wdouble-promotion"] if spec.numeric == "float32" else []
    lines = []
    for t in traces:
        lines.append("R")
        lines += [" ".join(word(x, spec) for x in v) for v in t]
    text = host.build_and_run(files, [f"{name}.c", "harness.c"], "\n".join(lines) + "\n", cc=cc, opt=opt,
                              extra_flags=[*flags, *extra_flags])
    out: list[list[list[Any]]] = []
    for line in text.splitlines():
        if line == "T":
            out.append([])
        elif line.startswith("O"):
            out[-1].append(_parse_words(line.split()[1:], spec))
    return out


def cpython_outputs(program: Program, spec: ModeSpec, traces: Sequence[Sequence[Sequence[Any]]], *,
                    name: str = "controller") -> list[list[list[Any]]]:
    """Import the mode's generated MicroPython module into this CPython and run the traces.

    Why also under CPython: the module must run unchanged on both interpreters (issue 3); this
    checks the text itself, the VM run (``vm_outputs``) checks MicroPython's own float parsing,
    small ints and bytecode.
    """
    import importlib.util
    import tempfile
    import uuid
    from pathlib import Path

    src = render_micropython(program, spec, name)[f"{name}.py"]
    with tempfile.TemporaryDirectory(prefix="rover-cpy-") as tmp:
        path = Path(tmp) / f"{name}.py"
        path.write_text(src)
        mspec = importlib.util.spec_from_file_location(f"_rover_mode_{uuid.uuid4().hex}", path)
        assert mspec and mspec.loader
        mod = importlib.util.module_from_spec(mspec)
        mspec.loader.exec_module(mod)
    out: list[list[list[Any]]] = []
    for t in traces:
        mod.reset()
        if spec.numeric == "fixed":
            out.append([list(mod.activate([int(x) for x in v])) for v in t])
        else:
            out.append([list(mod.activate([float(x) for x in v])) for v in t])
    return out


def vm_outputs(program: Program, spec: ModeSpec, traces: Sequence[Sequence[Sequence[Any]]], *, mpy: bool = False,
               measure_alloc: bool = False, name: str = "controller") -> tuple[list[list[list[Any]]], int | None]:
    """Run the mode's MicroPython module in the real VM (optionally as .mpy)."""
    from codegen.targets import micropython_vm as vm

    src = render_micropython(program, spec, name)[f"{name}.py"]
    module: str | bytes = vm.compile_mpy(src) if mpy else src
    run = vm.run_traces(module, traces, fixed=spec.numeric == "fixed", mpy=mpy, measure_alloc=measure_alloc,
                        module_name=name)
    return run.outputs, run.heap_bytes


@dataclass(frozen=True)
class Mismatch:
    """First difference between two targets' outputs."""

    trace: int
    step: int
    output: int
    a: str
    b: str

    def __str__(self) -> str:
        return f"trace {self.trace} step {self.step} output {self.output}: {self.a} != {self.b}"


def first_mismatch(a: list[list[list[Any]]], b: list[list[list[Any]]], spec: ModeSpec) -> Mismatch | None:
    """None when identical (same shape, same bits)."""
    if len(a) != len(b):
        return Mismatch(-1, -1, -1, f"{len(a)} traces", f"{len(b)} traces")
    for ti, (ta, tb) in enumerate(zip(a, b, strict=True)):
        if len(ta) != len(tb):
            return Mismatch(ti, -1, -1, f"{len(ta)} steps", f"{len(tb)} steps")
        for si, (va, vb) in enumerate(zip(ta, tb, strict=True)):
            for oi, (x, y) in enumerate(zip(va, vb, strict=True)):
                if not same(x, y, spec):
                    return Mismatch(ti, si, oi, word(x, spec), word(y, spec))
    return None


def max_abs_deviation(program: Program, spec: ModeSpec, traces: Sequence[Trace],
                      float64_outputs: Sequence[Sequence[Sequence[float]]]) -> list[float]:
    """Per-output max |mode - float64| over the traces (fixed outputs dequantised)."""
    outs = reference_outputs(program, spec, convert_traces(traces, spec))
    dev = [0.0] * program.num_outputs
    for t_mode, t_ref in zip(outs, float64_outputs, strict=True):
        for v_mode, v_ref in zip(t_mode, t_ref, strict=True):
            for i, (m, r) in enumerate(zip(v_mode, v_ref, strict=True)):
                mv = fx.dequantize(m, spec.frac_bits) if spec.numeric == "fixed" else float(m)
                d = abs(mv - float(r))
                if d > dev[i] or d != d:
                    dev[i] = d
    return dev


@dataclass
class ModeReport:
    """Outcome of ``verify_mode``: which targets ran, whether all were bit-identical, and why not."""

    mode: str
    targets: list[str]
    steps: int
    bit_identical: bool
    mismatches: dict[str, str]
    deviation_from_float64: list[float] | None = None
    measurements: dict[str, dict[str, int]] | None = None
    first_mismatches: dict[str, dict[str, Any]] = field(default_factory=dict)
    comparisons: dict[str, int] = field(default_factory=dict)
    selftests: dict[str, dict[str, Any]] = field(default_factory=dict)  # board -> arithmetic self-test
    band_vectors: int = 0  # vectors added to drive the activations through their cancellation bands

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "targets": self.targets, "steps": self.steps, "bit_identical": self.bit_identical,
                "mismatches": self.mismatches, "deviation_from_float64": self.deviation_from_float64,
                "measurements": self.measurements, "first_mismatches": self.first_mismatches,
                "comparisons": self.comparisons, "selftests": self.selftests, "band_vectors": self.band_vectors}


def _detail(mm: Mismatch, conv: Sequence[Sequence[Sequence[Any]]], spec: ModeSpec) -> dict[str, Any]:
    """A mismatch with the inputs that produced it, as the harness words (hex bits or Q ints)."""
    d: dict[str, Any] = {"trace": mm.trace, "step": mm.step, "output": mm.output, "reference": mm.a, "target": mm.b}
    if 0 <= mm.trace < len(conv) and 0 <= mm.step < len(conv[mm.trace]):
        d["inputs"] = [word(x, spec) for x in conv[mm.trace][mm.step]]
    return d


def verify_mode(program: Program, spec: ModeSpec, traces: Sequence[Trace], *,
                compilers: Sequence[str] = ("gcc", "clang"), boards: Sequence[str] = ("cortex-m4",),
                micropython_vm: bool = True, mpy: bool = True,
                float64_outputs: Sequence[Sequence[Sequence[float]]] | None = None,
                opt_levels: Sequence[str] = ("-O2",), cpython: bool = False,
                extra_flags: Sequence[str] = (), log: Any = None, name: str = "controller",
                selftest: bool = True, selftest_count: int | None = None,
                softdouble: bool | None = None) -> ModeReport:
    """Open-loop verification of one numeric mode on every requested real target.

    ``name`` is the file and symbol prefix the code is rendered and built under, as exported.

    float64 on a Cortex-M board (double arithmetic in software there): the traces gain the band
    vectors of ``codegen.numerics.bands`` (the genome's input-only nodes driven through their
    activation's cancellation bands), and, with ``selftest``, the board's double routines must
    pass the arithmetic self-test against the host (``softfloat_selftest.cached_selftest``: run
    once per toolchain, cached under ``build/``); a wrong result there fails the verification
    even when the genome's own vectors happen to miss it. ``softdouble`` False links libgcc's
    double add/sub instead of ``rover_softdouble.c`` (default: ``ROVER_LIBGCC_DOUBLE``).

    ``traces`` are float64 input vectors (reset before each trace); they are converted once for the
    mode. Targets: host C per compiler and optimisation level, each Cortex-M board in Unicorn
    (float64 runs without the instruction counter: soft-float doubles are slow to emulate), the
    MicroPython VM for float64-portable and fixed (``mpy`` also loads the mpy-cross bytecode) and,
    with ``cpython``, the same module imported into this CPython. ``float64_outputs`` (e.g.
    neat-python's) adds the per-output max abs deviation.
    """
    from codegen.targets import cortex_m

    say = log or (lambda _m: None)
    soft_boards = [b for b in boards if b != "host"] if spec.numeric == "float64" else []
    n_band = 0
    checked = list(traces)  # the caller's traces, then the band vectors (deviation uses the caller's only)
    if soft_boards:
        from codegen.numerics.bands import band_inputs

        extra = band_inputs(program)
        n_band = len(extra)
        checked += [extra[k:k + 100] for k in range(0, len(extra), 100)]
        if extra:
            say(f"band vectors: {n_band} (input-only nodes driven through their activation's cancellation bands)")
    conv = convert_traces(checked, spec)
    ref = reference_outputs(program, spec, conv)
    n_values = sum(len(t) for t in conv) * program.num_outputs
    ran: list[str] = []
    bad: dict[str, str] = {}
    detail: dict[str, dict[str, Any]] = {}
    meas: dict[str, dict[str, int]] = {}
    counts: dict[str, int] = {}

    def compare(label: str, got: list[list[list[Any]]]) -> None:
        ran.append(label)
        counts[label] = n_values
        mm = first_mismatch(ref, got, spec)
        if mm:
            bad[label] = str(mm)
            detail[label] = _detail(mm, conv, spec)
        say(f"{label}: {'MISMATCH ' + str(mm) if mm else 'bit-identical'} ({n_values} values)")

    for cc in compilers:
        if cc not in host.available_compilers():
            continue
        for opt in opt_levels:
            label = f"host-{cc}" if opt == "-O2" else f"host-{cc} {opt}"  # plain host-gcc: -O2
            compare(label, host_outputs(program, spec, conv, cc=cc, opt=opt, extra_flags=extra_flags, name=name))
    selftests: dict[str, dict[str, Any]] = {}
    for board in soft_boards:
        if not selftest:
            break
        from codegen.numerics import softfloat_selftest as st

        kw = {"count": selftest_count} if selftest_count else {}
        res_st = st.cached_selftest(board, softdouble=softdouble, log=say, **kw)
        selftests[board] = {k: res_st.get(k) for k in ("ops", "wrong", "nan_payload_differs", "softdouble",
                                                        "toolchain", "cached", "key")}
        selftests[board]["wrong_per_op"] = {k: v["wrong"] for k, v in res_st["per_op"].items() if v["wrong"]}
        line = st.summary(res_st)
        if res_st["wrong"]:
            bad[f"{board}-arithmetic-selftest"] = line
        say(f"{board} arithmetic self-test: {line}" + (" (cached)" if res_st.get("cached") else ""))
    for board in boards:
        if board == "host":
            continue
        b, res = cortex_m.build_and_run(render_c(program, spec, name), board, conv, program.num_inputs,
                                        program.num_outputs, ctype=spec.ctype, name=name,
                                        count=spec.numeric != "float64", softdouble=softdouble)
        if b.ram_note:
            say(f"{board}: {b.ram_note}")
        compare(board, [r.outputs for r in res])
        calls = [n for r in res for n in r.instructions_per_call]
        meas[board] = {"flash": b.linked_delta.flash, "ram": b.linked_delta.ram,
                       "stack": max(r.stack_activate for r in res),
                       "instructions_max": max(calls) if calls else -1,
                       "inputs_fit_part_ram": 0 if b.ram_note else 1}
    if cpython:
        compare(f"micropython module under CPython {platform.python_version()}",
                cpython_outputs(program, spec, conv, name=name))
    if micropython_vm and spec.numeric != "float32" and not (spec.numeric == "float64" and spec.math == "libm"):
        for as_mpy in (False, True) if mpy else (False,):
            label = "micropython-vm" + ("-mpy" if as_mpy else "")
            got, heap = vm_outputs(program, spec, conv, mpy=as_mpy, measure_alloc=spec.numeric == "fixed", name=name)
            compare(label, got)
            if heap:
                bad[label + "-heap"] = f"activate_into allocated {heap} bytes"
    dev = max_abs_deviation(program, spec, traces, float64_outputs) if float64_outputs is not None else None
    return ModeReport(spec.label(), ran, sum(len(t) for t in checked), not bad, bad, dev, meas, detail, counts,
                      selftests, n_band)


class ModePolicy:
    """obs -> action through the mode's bit-exact reference, for closed-loop checks in the simulator.

    Float32 inputs are rounded to binary32, fixed-point ones quantised to Q; outputs come back as
    Python floats. ``reset()`` clears recurrent state, like the compiled controller's.
    """

    def __init__(self, program: Program, spec: ModeSpec):
        self.spec = spec
        self.ref = reference(program, spec)

    def reset(self) -> None:
        self.ref.reset()

    def __call__(self, obs: Sequence[float]) -> list[float]:
        if self.spec.numeric == "fixed":
            return self.ref.dequantize(self.ref.activate(self.ref.quantize_inputs(obs)))
        with np.errstate(all="ignore"):
            return [float(v) for v in self.ref.activate(list(obs))]
