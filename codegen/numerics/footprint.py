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
from codegen.numerics.templating import render
from codegen.numerics.verify_modes import convert_traces
from codegen.targets import cortex_m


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


def measure(label: str, files: dict[str, str], board: str, mode: str, weights: int, num_inputs: int,
            num_outputs: int, ctype: str, steps: int = 8, seed: int = 0, opt: str = "-O2") -> Row:
    """Build ``files`` for ``board``, run ``steps`` activations, report the worst-case numbers."""
    rng = random.Random(seed)
    traces = [[[rng.uniform(-1, 1) for _ in range(num_inputs)] for _ in range(steps)]]
    spec = {"float": ModeSpec("float32", "portable"), "double": ModeSpec("float64", "portable"),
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


REFERENCE_GENOME = Path(__file__).resolve().parents[2] / "tests" / "data" / "reference-genomes" / "bipedal-walker"


def reference_genome() -> Program:
    """neat-python's BipedalWalker winner (24 inputs, 4 outputs): a real evolved ~50-weight genome."""
    from codegen.ir import compile_genome
    from toolkit.sources import load_source

    src = load_source(REFERENCE_GENOME / "winner-feedforward.pickle", REFERENCE_GENOME / "config-feedforward")
    return compile_genome(src.genome, src.config.genome_config, src.feed_forward)


def weight_count(prog: Program) -> int:
    """Connection weights plus each node's bias and response."""
    return prog.num_links + 2 * len(prog.nodes)


def table(prog: Program | None = None, label: str = "NEAT genome", with_mlp: bool = True) -> list[Row]:
    """The rows of docs/numerics.md's footprint table (default genome: the BipedalWalker winner)."""
    prog = prog or reference_genome()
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-mlp", action="store_true", help="skip the (slow to emulate) dense MLP")
    args = ap.parse_args(argv)
    print(markdown(table(with_mlp=not args.no_mlp)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
