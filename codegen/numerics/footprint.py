"""Footprint report: flash, RAM, stack and instructions per activation on emulated Cortex-M.

Why measured, not estimated: the research claims ~50-weight NEAT controllers against 10000+ for a
deep-RL policy; the table puts a compiled genome next to a dense 3 x 256 MLP with the same inputs on
the same board (Cortex-M4F, float32), built with the same compiler and flags, run in Unicorn.
``python -m codegen.numerics.footprint`` prints the table (markdown) used in docs/numerics.md.
"""

from __future__ import annotations

import argparse
import random
import tempfile
from dataclasses import dataclass
from pathlib import Path

from codegen.ir import Program
from codegen.numerics.constants import f32, trim_hex
from codegen.numerics.portable_c import render_header
from codegen.numerics.render_modes import ModeSpec, render_c
from codegen.numerics.sample_programs import random_program
from codegen.numerics.verify_modes import convert_traces
from codegen.targets import cortex_m
from codegen.targets.errors import TargetError
from codegen.templating import render


@dataclass(frozen=True)
class Row:
    """One line of the footprint table."""

    label: str
    board: str
    mode: str
    opt: str
    weights: int
    flash: int
    ram: int
    stack: int
    instructions: int
    note: str = ""


def measure(label: str, files: dict[str, str], board: str, mode: str, weights: int, num_inputs: int,
            num_outputs: int, ctype: str, steps: int = 8, seed: int = 0, opt: str = "-O2",
            spec: ModeSpec | None = None) -> Row:
    """Build ``files`` for ``board``, run ``steps`` activations, report the worst-case numbers."""
    rng = random.Random(seed)
    traces = [[[rng.uniform(-1, 1) for _ in range(num_inputs)] for _ in range(steps)]]
    spec = spec or {"float": ModeSpec("float32", "portable"), "double": ModeSpec("float64", "portable"),
                    "int32_t": ModeSpec("fixed")}[ctype]
    with tempfile.TemporaryDirectory(prefix="rover-fp-") as tmp:
        b = cortex_m.build(files, board, Path(tmp), ctype=ctype, max_steps=steps, opt=opt)
        (res,) = cortex_m.run(b, convert_traces(traces, spec), num_inputs, num_outputs)
    return Row(label, board, mode, opt, weights, b.linked_delta.flash, b.linked_delta.ram, res.stack_activate,
               max(res.instructions_per_call))


def champion_like(num_inputs: int = 21, seed: int = 5) -> Program:
    """A ~50-weight feed-forward genome shaped like an evolved rover controller (tanh/sigmoid/relu)."""
    return random_program(seed, ["tanh", "sigmoid", "relu", "tanh"], ["sum"], num_inputs=num_inputs, num_hidden=8,
                          num_outputs=2, fan_in=6)


def mlp_files(num_inputs: int, hidden: tuple[int, ...] = (256, 256, 256), num_outputs: int = 2,
              name: str = "controller") -> tuple[dict[str, str], int]:
    """C sources of the dense float32 MLP baseline and its weight count."""
    rng = random.Random(1)
    sizes = [num_inputs, *hidden, num_outputs]
    layers = []
    weights = 0
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        w = [[trim_hex(f32(rng.gauss(0, 0.05)).hex()) + "f" for _ in range(n_in)] for _ in range(n_out)]
        b = [trim_hex(f32(rng.gauss(0, 0.05)).hex()) + "f" for _ in range(n_out)]
        w = [[x if not x.startswith("-") else f"({x})" for x in row] for row in w]
        b = [x if not x.startswith("-") else f"({x})" for x in b]
        layers.append({"n_in": n_in, "n_out": n_out, "w": w, "b": b})
        weights += n_in * n_out + n_out
    header = render("numerics/controller_mode.h.j2", name=name, NAME=name.upper(), banner=["dense MLP baseline"],
                    numeric="float32", T="float", num_inputs=num_inputs, num_outputs=num_outputs,
                    used_inputs=list(range(num_inputs)), recurrent=False, frac_bits=0, sat=0)
    src = render("numerics/dense_mlp_f32.c.j2", name=name, NAME=name.upper(), sizes=sizes, layers=layers,
                 widest=max(hidden))
    return {f"{name}.h": header, f"{name}.c": src, "portable_mathf.h": render_header("float32")}, weights


def weight_count(prog: Program) -> int:
    """Connection weights plus each node's bias and response."""
    return prog.num_links + 2 * len(prog.nodes)


def table(prog: Program | None = None, label: str = "NEAT genome", with_mlp: bool = True) -> list[Row]:
    """The rows of docs/numerics.md's footprint table (default genome: `champion_like()`; the docs'
    table is bench/bench_footprint.py's, on neat-python's BipedalWalker winner)."""
    prog = prog or champion_like()
    rows = []
    for board, spec, opt in (("cortex-m4", ModeSpec("float32", "portable"), "-O2"),
                             ("cortex-m4", ModeSpec("float32", "portable"), "-Os"),
                             ("cortex-m4", ModeSpec("float64", "portable"), "-Os"),
                             ("cortex-m4", ModeSpec("fixed"), "-Os"), ("cortex-m0", ModeSpec("fixed"), "-Os")):
        rows.append(measure(label, render_c(prog, spec), board, spec.label(), weight_count(prog),
                            prog.num_inputs, prog.num_outputs, spec.ctype, opt=opt))
    if with_mlp:
        files, w = mlp_files(prog.num_inputs, num_outputs=prog.num_outputs)
        rows.append(measure("dense MLP 3x256", files, "cortex-m4", "float32 portable", w, prog.num_inputs,
                            prog.num_outputs, "float", steps=2, opt="-Os"))
    return rows


def markdown(rows: list[Row]) -> str:
    """The table as GitHub markdown."""
    out = ["| controller | board | numeric | opt | weights | flash (B) | RAM (B) | stack (B) | instructions/step |",
           "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    out += [f"| {r.label} | {r.board} | {r.mode} | {r.opt} | {r.weights} | {r.flash} | {r.ram} | {r.stack} "
            f"| {r.instructions} |" for r in rows]
    return "\n".join(out)


MLP_HIDDEN = (256, 256, 256)
FPU_BOARDS = ("cortex-m4",)  # boards whose float32 MLP is emulated quickly enough for the CLI report
AVR_FLASH = 32 * 1024  # ATmega328P


def mlp_weight_count(num_inputs: int, num_outputs: int, hidden: tuple[int, ...] = MLP_HIDDEN) -> int:
    """Weights plus biases of the dense baseline."""
    sizes = [num_inputs, *hidden, num_outputs]
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True))


def host_size(files: dict[str, str], name: str = "controller", cc: str = "gcc", opt: str = "-Os") -> cortex_m.Footprint:
    """Berkeley size of the controller object compiled for the host (no link, no run)."""
    import shutil
    import subprocess

    if shutil.which(cc) is None:
        raise TargetError(f"{cc} not found")
    with tempfile.TemporaryDirectory(prefix="rover-fp-host-") as tmp:
        d = Path(tmp)
        for fname, text in files.items():
            (d / fname).write_text(text)
        obj = d / f"{name}.o"
        proc = subprocess.run([cc, "-std=c99", opt, "-ffp-contract=off", "-c", str(d / f"{name}.c"), "-I", str(d),
                               "-o", str(obj)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise TargetError(f"{cc} failed: {proc.stderr}")
        return cortex_m.size_of(obj, "size")


def report_rows(prog: Program, spec: ModeSpec, boards: tuple[str, ...], *, opt: str = "-Os", with_mlp: bool = True,
                label: str = "NEAT genome", emulate_soft_mlp: bool = False) -> list[Row]:
    """``toolkit export --report``: the genome in ``spec`` and the dense 3x256 MLP on each board.

    Cortex-M rows are linked and run in Unicorn (flash/RAM as the linked difference, stack and
    instructions measured); host rows are the object's ``size`` only; AVR rows are the linked
    avr-gcc image (fixed point only; the MLP cannot fit 32 KiB of flash and is reported so).
    """
    files = render_c(prog, spec)
    w = weight_count(prog)
    mlp_w = mlp_weight_count(prog.num_inputs, prog.num_outputs)
    rows: list[Row] = []
    for board in boards:
        if board in cortex_m.BOARD_FLAGS:
            rows.append(measure(label, files, board, spec.label(), w, prog.num_inputs, prog.num_outputs, spec.ctype,
                                opt=opt, spec=spec))
            if with_mlp:
                mfiles, _ = mlp_files(prog.num_inputs, num_outputs=prog.num_outputs)
                if board in FPU_BOARDS or emulate_soft_mlp:
                    rows.append(measure("dense MLP 3x256", mfiles, board, "float32 portable", mlp_w, prog.num_inputs,
                                        prog.num_outputs, "float", steps=1 if board not in FPU_BOARDS else 2, opt=opt))
                else:  # soft-float MLP: ~20M instructions per step, minutes in the emulator; sized only
                    with tempfile.TemporaryDirectory(prefix="rover-fp-") as tmp:
                        b = cortex_m.build(mfiles, board, Path(tmp), ctype="float", max_steps=1, opt=opt)
                    rows.append(Row("dense MLP 3x256", board, "float32 portable", opt, mlp_w, b.linked_delta.flash,
                                    b.linked_delta.ram, -1, -1, "soft-float, built not emulated (minutes); "
                                    "bench/bench_footprint.py runs it"))
        elif board == "host":
            fp = host_size(files, opt=opt)
            rows.append(Row(label, "host", spec.label(), opt, w, fp.flash, fp.ram, -1, -1, "object size only"))
            if with_mlp:
                mfiles, _ = mlp_files(prog.num_inputs, num_outputs=prog.num_outputs)
                fp = host_size(mfiles, opt=opt)
                rows.append(Row("dense MLP 3x256", "host", "float32 portable", opt, mlp_w, fp.flash, fp.ram, -1, -1,
                                "object size only"))
        elif board == "avr":
            if spec.numeric != "fixed":
                raise TargetError("the AVR footprint needs --numeric fixed (ATmega328P has no FPU)")
            with tempfile.TemporaryDirectory(prefix="rover-fp-avr-") as tmp:
                fp = cortex_m.avr_build(files, Path(tmp))
            rows.append(Row(label, "avr", spec.label(), "-Os", w, fp.flash, fp.ram, -1, -1, "linked, not run"))
            if with_mlp:
                rows.append(Row("dense MLP 3x256", "avr", "float32", "-Os", mlp_w, 4 * mlp_w, -1, -1, -1,
                                f"not built: its weights alone need {4 * mlp_w} B > {AVR_FLASH} B flash "
                                "(flash shown = weight bytes)"))
        else:
            raise TargetError(f"unknown board {board!r} for the footprint report")
    return rows


def _cell(v: int) -> str:
    return "n/a" if v < 0 else str(v)


def text_table(rows: list[Row]) -> str:
    """The footprint table as aligned text, then NEAT : MLP ratios per board."""
    head = ("controller", "board", "numeric", "opt", "weights", "flash B", "RAM B", "stack B", "instr/step")
    body = [(r.label, r.board, r.mode, r.opt, str(r.weights), _cell(r.flash), _cell(r.ram), _cell(r.stack),
             _cell(r.instructions)) for r in rows]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = ["  ".join(c.ljust(wd) if i < 4 else c.rjust(wd) for i, (c, wd) in enumerate(zip(row, widths, strict=True)))
             for row in (head, *body)]
    notes = [f"  {r.label} on {r.board}: {r.note}" for r in rows if r.note]
    return "\n".join(lines + (["notes:", *notes] if notes else []) + ratio_lines(rows))


def ratio_lines(rows: list[Row]) -> list[str]:
    """'dense MLP / NEAT' per board for weights, flash and instructions (where both were measured)."""
    out = []
    for board in dict.fromkeys(r.board for r in rows):
        neat = [r for r in rows if r.board == board and not r.label.startswith("dense MLP")]
        mlp = [r for r in rows if r.board == board and r.label.startswith("dense MLP")]
        if not neat or not mlp:
            continue
        m = mlp[0]
        n = next((r for r in neat if r.opt == m.opt), neat[0])  # same optimisation level where there is one
        parts = [f"weights {m.weights / n.weights:.0f}x"]
        if n.flash > 0 and m.flash > 0:
            parts.append(f"flash {m.flash / n.flash:.0f}x")
        if n.instructions > 0 and m.instructions > 0:
            parts.append(f"instructions/step {m.instructions / n.instructions:.0f}x")
        out.append(f"dense MLP / NEAT on {board} ({n.mode} {n.opt}): " + ", ".join(parts))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-mlp", action="store_true", help="skip the (slow to emulate) dense MLP")
    args = ap.parse_args(argv)
    print(markdown(table(with_mlp=not args.no_mlp)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
