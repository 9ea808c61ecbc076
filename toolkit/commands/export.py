"""Compile a genome to dependency-free C (controller.h + controller.c) or a MicroPython module.

The generated code computes bit for bit what neat-python's network computes (see docs/compiler.md),
or, with --numeric/--math, what the chosen numeric mode's Python reference computes (portable
float64, float32, fixed point: docs/numerics.md); `toolkit verify` proves it for a given build.
--project DIR adds a ready-to-build board project, --report the flash/RAM/stack/instruction table
next to a dense 3x256 MLP. Nothing is written unless everything rendered (and measured) first.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError


def add_source_arguments(p: argparse.ArgumentParser) -> None:
    """PATH and --config, shared by inspect, export and verify."""
    p.add_argument("path", type=Path, metavar="PATH",
                   help="champion bundle (champion.pkl), pickled neat.DefaultGenome (needs --config) or "
                        "neat-python network JSON export")
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="neat-python INI the genome was evolved under (required for a plain pickled genome)")


def load_and_compile(path: Path, config: Path | None) -> tuple[Any, Any]:
    """(LoadedGenome, codegen Program); every failure is a one-line ToolkitError."""
    from codegen.ir import UnsupportedInterpreter, compile_genome
    from toolkit.sources import load_source

    loaded = load_source(path, config)
    try:
        program = compile_genome(loaded.genome, loaded.config.genome_config, loaded.feed_forward)
    except UnsupportedInterpreter as exc:
        raise ToolkitError(str(exc)) from None
    except (ValueError, KeyError) as exc:
        raise ToolkitError(f"{path}: cannot compile: {exc}") from None
    return loaded, program


def add_mode_arguments(p: argparse.ArgumentParser) -> None:
    """--numeric, --math, --frac-bits, --table-bits: the numeric mode (shared by export and verify)."""
    p.add_argument("--numeric", choices=("float64", "float32", "fixed"), default="float64",
                   help="number format of the generated code (default float64)")
    p.add_argument("--math", choices=("libm", "portable"), default=None,
                   help="libm: the platform's exp/tanh/... (exact against neat-python on this machine; the "
                        "float64 default); portable: the toolkit's own IEEE-basic-operation math, identical on "
                        "every target (the default for float32 and fixed)")
    p.add_argument("--frac-bits", type=int, default=None, metavar="F",
                   help="fixed point: fraction bits of the Q(31-F).F format, 4..24 (default 16)")
    p.add_argument("--table-bits", type=int, default=None, metavar="B",
                   help="fixed point: activation tables have 2^B + 1 knots (default 8)")


def mode_spec(args: argparse.Namespace, program: Any | None = None) -> Any:
    """The ModeSpec the options select (checked against `program` when given); errors are one line."""
    from codegen.numerics.render_modes import ModeSpec, check_supported

    numeric = args.numeric
    math = args.math or ("libm" if numeric == "float64" else "portable")
    if numeric != "fixed" and (args.frac_bits is not None or args.table_bits is not None):
        raise ToolkitError("--frac-bits/--table-bits only apply to --numeric fixed")
    kw: dict[str, int] = {}
    if args.frac_bits is not None:
        kw["frac_bits"] = args.frac_bits
    if args.table_bits is not None:
        kw["table_bits"] = args.table_bits
    try:
        spec = ModeSpec(numeric, math, **kw)
        if numeric == "fixed":
            spec.fixed.table("sigmoid")  # validates frac/table bits now, not halfway through a build
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    if program is not None and not (numeric == "float64" and math == "libm"):
        check_supported(program, spec)  # UnsupportedError: a ToolkitError saying "unsupported" + the name
    return spec


def add_parser(p: argparse.ArgumentParser) -> None:
    add_source_arguments(p)
    p.add_argument("--target", choices=("c", "micropython"), required=True, help="what to generate")
    add_mode_arguments(p)
    p.add_argument("--name", default="controller", metavar="NAME",
                   help="file and symbol prefix: NAME.h/NAME.c with NAME_activate, NAME_NUM_INPUTS ... "
                        "(default: controller)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--board", choices=("host", "cortex-m4", "cortex-m0", "avr"), default=None,
                   help="board for --project (default host) and --report (default cortex-m4; fixed: "
                        "cortex-m4, cortex-m0 and avr)")
    p.add_argument("--project", type=Path, default=None, metavar="DIR",
                   help="also write a ready-to-build firmware project for --board (Makefile, main loop, HAL "
                        "header; MCU boards: Arduino sketch and platformio.ini) into DIR")
    p.add_argument("--report", action="store_true",
                   help="print the footprint table (flash, RAM, stack, instructions per activation in Unicorn) "
                        "next to a dense 3x256 MLP with the same inputs")


def report_boards(board: str | None, numeric: str) -> tuple[str, ...]:
    """Boards the footprint report covers: the chosen one, else the ones the mode is meant for."""
    if board:
        return (board,)
    return ("cortex-m4", "cortex-m0", "avr") if numeric == "fixed" else ("cortex-m4",)


def run(args: argparse.Namespace) -> int:
    from codegen.export import export_program, write_files_atomic
    from codegen.render import check_name
    from toolkit.rl.policies import is_rl_policy_file  # reads 4 bytes; never imports torch

    if is_rl_policy_file(args.path):
        raise ToolkitError(f"{args.path} is an RL policy (toolkit baseline sac), not a genome: export it with "
                           "`toolkit baseline export MODEL --out DIR` (float32 C)")
    try:
        check_name(args.name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    loaded, program = load_and_compile(args.path, args.config)
    spec = mode_spec(args, program)
    extra: dict[str, Any] = {"source": str(args.path), "source_kind": loaded.kind, "meta": _jsonable(loaded.meta)}

    # Everything that can fail (project rendering, footprint builds) happens before anything is written.
    project_files = None
    if args.project is not None:
        from codegen.targets.project import project_files as render_project

        project_files = render_project(program, spec, args.board or "host", args.name)
    report_text = None
    if args.report:
        from codegen.numerics import footprint

        rows = footprint.report_rows(program, spec, report_boards(args.board, spec.numeric))
        report_text = footprint.text_table(rows)
        if args.target == "micropython":
            report_text += "\n" + _micropython_sizes(program, spec, args.name)
        extra["footprint"] = [r.__dict__ for r in rows]
    try:
        written = export_program(program, args.target, args.out, args.name, extra, spec=spec)
        if project_files is not None:
            written_project = write_files_atomic(project_files, args.project)
    except OSError as exc:
        raise ToolkitError(f"cannot write {args.out if project_files is None else args.project}: {exc}") from None
    print(program.report.summary())
    print(f"numeric mode: {spec.label()}")
    for path in written.values():
        print(f"wrote {path}")
    if project_files is not None:
        print(f"wrote {args.board or 'host'} project ({len(written_project)} files) into {args.project}")
    if report_text:
        print(report_text)
    return 0


def _micropython_sizes(program: Any, spec: Any, name: str) -> str:
    """Bytes of the MicroPython module as source and as mpy-cross bytecode (what a board stores)."""
    from codegen.export import render_files

    src = render_files(program, "micropython", name, spec)[f"{name}.py"]
    line = f"MicroPython module: {len(src.encode())} B source"
    try:
        from codegen.targets.micropython_vm import compile_mpy

        line += f", {len(compile_mpy(src, name))} B .mpy"
    except ToolkitError as exc:
        line += f" (.mpy not built: {exc})"
    return line


def _jsonable(meta: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in meta.items():
        if isinstance(v, str | int | float | bool) or v is None:
            out[k] = v
        else:
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                out[k] = str(v)
    return out
