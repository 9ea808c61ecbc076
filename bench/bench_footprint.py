"""Footprint of a compiled NEAT genome next to a dense 3x256 MLP, on the same emulated boards.

Why (issue 4): the research claims its NEAT controllers have ~50 weights against 10000+ for a
deep-RL policy (SAC: 3 x 256 hidden). This puts numbers on it: flash (text+rodata+data) and RAM
(data+bss) as the linked difference with and without the controller, the stack measured inside
`<name>_activate`, and instructions per activation counted in Unicorn, for the genome in every
numeric mode and the MLP (float32, the same inputs and outputs, the same compiler and flags).
It prints the table and the MLP / NEAT ratios, and checks the M4F float32 target of the issue
(< 2 KiB flash, < 256 B RAM including stack, < 2000 instructions per step).

    .venv/bin/python bench/bench_footprint.py [PATH [--config FILE]] [--no-mlp] [--markdown]

PATH defaults to neat-python's BipedalWalker winner (tests/data/reference-genomes); a champion
bundle or any genome `toolkit export` accepts works too. Not a test: the MLP alone emulates
~830,000 instructions per step.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from codegen.ir import compile_genome  # noqa: E402
from codegen.numerics import footprint  # noqa: E402

REFERENCE_GENOME = ROOT / "tests" / "data" / "reference-genomes" / "bipedal-walker"
from codegen.numerics.render_modes import ModeSpec  # noqa: E402
from codegen.targets import cortex_m  # noqa: E402
from toolkit.sources import load_source  # noqa: E402

# (board, mode, opt): the genome rows; the MLP runs once per board at -Os.
CONFIGS: tuple[tuple[str, ModeSpec, str], ...] = (
    ("cortex-m4", ModeSpec("float32", "portable"), "-O2"),
    ("cortex-m4", ModeSpec("float32", "portable"), "-Os"),
    ("cortex-m4", ModeSpec("float64", "portable"), "-Os"),
    ("cortex-m4", ModeSpec("fixed"), "-Os"),
    ("cortex-m0", ModeSpec("fixed"), "-Os"),
)


def rows_for(prog, with_mlp: bool) -> list[footprint.Row]:  # noqa: ANN001 - codegen.ir.Program
    """Measure every configuration (and the MLP on each board used)."""
    from codegen.numerics.render_modes import render_c

    rows = []
    for board, spec, opt in CONFIGS:
        rows.append(footprint.measure("NEAT genome", render_c(prog, spec), board, spec.label(),
                                      footprint.weight_count(prog), prog.num_inputs, prog.num_outputs, spec.ctype,
                                      opt=opt, spec=spec))
    if with_mlp:
        files, w = footprint.mlp_files(prog.num_inputs, num_outputs=prog.num_outputs)
        for board in dict.fromkeys(b for b, _s, _o in CONFIGS):  # M0: soft float, ~1 min of emulation per step
            rows.append(footprint.measure("dense MLP 3x256", files, board, "float32 portable", w, prog.num_inputs,
                                          prog.num_outputs, "float", steps=2 if board == "cortex-m4" else 1,
                                          opt="-Os"))
    if cortex_m.toolchain_available("avr"):
        rows += footprint.report_rows(prog, ModeSpec("fixed"), ("avr",), with_mlp=with_mlp)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("path", nargs="?", type=Path, default=REFERENCE_GENOME / "winner-feedforward.pickle")
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--no-mlp", action="store_true", help="skip the dense MLP (slow to emulate)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown (docs/numerics.md)")
    args = ap.parse_args(argv)
    if not cortex_m.toolchain_available("cortex-m4"):
        print("arm-none-eabi-gcc, unicorn and pyelftools are needed (make install)", file=sys.stderr)
        return 2
    config = args.config
    if config is None and args.path == REFERENCE_GENOME / "winner-feedforward.pickle":
        config = REFERENCE_GENOME / "config-feedforward"
    src = load_source(args.path, config)
    prog = compile_genome(src.genome, src.config.genome_config, src.feed_forward)
    t0 = time.perf_counter()
    rows = rows_for(prog, not args.no_mlp)
    print(f"{args.path.name}: {prog.num_inputs} inputs, {prog.num_outputs} outputs, {len(prog.nodes)} nodes, "
          f"{prog.num_links} links, {footprint.weight_count(prog)} weights (links + bias + response per node)")
    print(footprint.markdown(rows) if args.markdown else footprint.text_table(rows))
    m4 = next(r for r in rows if r.board == "cortex-m4" and r.mode == "float32 portable" and r.opt == "-Os")
    ok = m4.flash < 2048 and m4.ram + m4.stack < 256 and m4.instructions < 2000
    print(f"M4F float32 -Os target (< 2048 B flash, < 256 B RAM+stack, < 2000 instructions): "
          f"{m4.flash} B, {m4.ram + m4.stack} B, {m4.instructions} -> {'met' if ok else 'NOT met'}")
    mlp = [r for r in rows if r.label.startswith("dense MLP") and r.board == "cortex-m4"]
    if mlp:
        m = mlp[0]
        print(f"dense MLP / NEAT (M4F float32 -Os): weights {m.weights / m4.weights:.0f}x, flash "
              f"{m.flash / m4.flash:.0f}x, RAM+stack {(m.ram + m.stack) / max(m4.ram + m4.stack, 1):.0f}x, "
              f"instructions/step {m.instructions / m4.instructions:.0f}x")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
