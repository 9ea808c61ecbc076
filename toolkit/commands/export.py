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
    p.add_argument("--ctrnn", default=None, metavar="ADVANCE,STEP",
                   help="compile a plain pickled genome as a neat.ctrnn.CTRNN: each activation is "
                        "net.advance(inputs, ADVANCE, STEP) (seconds), e.g. --ctrnn 0.01,0.01")


def load_and_compile(path: Path, config: Path | None, ctrnn: str | None = None) -> tuple[Any, Any]:
    """(LoadedGenome, codegen Program); every failure is a one-line ToolkitError."""
    from codegen.ir import UnsupportedInterpreter, compile_genome
    from toolkit.sources import load_source, parse_ctrnn

    loaded = load_source(path, config, parse_ctrnn(ctrnn))
    try:
        program = compile_genome(loaded.genome, loaded.config.genome_config, loaded.feed_forward, ctrnn=loaded.ctrnn)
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
                        "float64 default for C); portable: the toolkit's own IEEE-basic-operation math, identical "
                        "on every target (the default for float32, fixed and `export --target micropython`)")
    p.add_argument("--frac-bits", type=int, default=None, metavar="F",
                   help="fixed point: fraction bits of the Q(31-F).F format, 4..24 (default 16)")
    p.add_argument("--table-bits", type=int, default=None, metavar="B",
                   help="fixed point: activation tables have 2^B + 1 knots (default 8)")


def default_math(numeric: str, target: str | None = None) -> str:
    """The --math a mode gets when none is given: the one that is exact on the target.

    float64 C defaults to libm (exact against neat-python on the host, the genome compiler's own
    code). An exported MicroPython module runs on a board's VM, whose libm is not the host's, so
    `export --target micropython` defaults to portable (exact there); verify keeps libm for its
    CPython check (`target=None`).
    """
    if numeric != "float64":
        return "portable"
    return "portable" if target == "micropython" else "libm"


def mode_spec(args: argparse.Namespace, program: Any | None = None, target: str | None = None) -> Any:
    """The ModeSpec the options select (checked against `program` when given); errors are one line.

    `target` is given by `export` only (see `default_math`).
    """
    from codegen.numerics.render_modes import ModeSpec, check_supported

    numeric = args.numeric
    # A CTRNN exists only in float64/libm (below), so that stays its default on every target.
    ctrnn = program is not None and getattr(program, "ctrnn", None) is not None
    math = args.math or ("libm" if ctrnn and numeric == "float64" else default_math(numeric, target))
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
    if program is not None and getattr(program, "ctrnn", None) is not None and (numeric, math) != ("float64", "libm"):
        raise ToolkitError(f"a CTRNN compiles with --numeric float64 --math libm only (the numeric modes implement "
                           f"FeedForwardNetwork and RecurrentNetwork), not --numeric {numeric} --math {math}")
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
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="output directory (created if missing); one that already holds an export is refused "
                        "unless --force")
    p.add_argument("--force", action="store_true",
                   help="replace an export already in --out (its files that the new export does not write are "
                        "removed; other files stay)")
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
    from codegen.export import ExistingExport, export_interface, export_program, write_files_atomic
    from codegen.render import check_name
    from toolkit.rl.policies import is_rl_policy_file  # reads 4 bytes; never imports torch

    if is_rl_policy_file(args.path):
        raise ToolkitError(f"{args.path} is an RL policy (toolkit baseline sac), not a genome: export it with "
                           "`toolkit baseline export MODEL --out DIR` (float32 C)")
    try:
        check_name(args.name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    loaded, program = load_and_compile(args.path, args.config, args.ctrnn)
    spec = mode_spec(args, program, target=args.target)
    extra: dict[str, Any] = {"source": str(args.path), "source_kind": loaded.kind, "meta": _jsonable(loaded.meta)}
    facts = export_facts(loaded, args.path)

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
            report_text += "\n" + _micropython_sizes(program, spec, args.name, facts)
        extra["footprint"] = [r.__dict__ for r in rows]
    target_dir = args.out
    try:
        written = export_program(program, args.target, args.out, args.name, extra, spec=spec, facts=facts,
                                 force=args.force)
        if project_files is not None:
            target_dir = args.project
            written_project = write_files_atomic(project_files, args.project)
    except ExistingExport as exc:
        raise ToolkitError(str(exc)) from None
    except OSError as exc:
        raise ToolkitError(f"cannot write {target_dir}: {exc.strerror or exc}") from None
    print(program.report.summary())
    print(f"numeric mode: {spec.label()}")
    print(f"exactness: {export_interface(program, args.target, args.name, spec, facts)['exactness']['statement']}")
    for path in written.values():
        print(f"wrote {path}")
    if project_files is not None:
        print(f"wrote {args.board or 'host'} project ({len(written_project)} files) into {args.project}")
    if report_text:
        print(report_text)
    return 0


def _micropython_sizes(program: Any, spec: Any, name: str, facts: Any = None) -> str:
    """Bytes of the MicroPython module as source and as mpy-cross bytecode (what a board stores)."""
    from codegen.export import render_files

    src = render_files(program, "micropython", name, spec, facts)[f"{name}.py"]
    line = f"MicroPython module: {len(src.encode())} B source"
    try:
        from codegen.targets.micropython_vm import compile_mpy

        line += f", {len(compile_mpy(src, name))} B .mpy"
    except ToolkitError as exc:
        line += f" (.mpy not built: {exc})"
    return line


def _jsonable(meta: dict[str, Any]) -> dict[str, Any]:
    """Metadata as strict-JSON values (non-finite numbers become None: the manifest is strict JSON)."""
    import math

    out: dict[str, Any] = {}
    for k, v in meta.items():
        if isinstance(v, str | bool) or v is None:
            out[k] = v
        elif isinstance(v, int):
            out[k] = v
        else:
            try:
                f = float(v)
                out[k] = f if math.isfinite(f) else None
            except (TypeError, ValueError, OverflowError):
                out[k] = str(v)
    return out


# The rover's outputs as the simulator reads them (sim.rover.DriveLimits.scale); the evolve command has
# no reverse option, so every shipped champion was trained with out[0] clipped to [0, 1].
def rover_outputs() -> tuple[Any, ...]:
    """out[0], out[1] of a rover champion: names, units and full scales from sim.rover.DriveLimits."""
    import math

    from codegen.interface import OutputMeaning
    from sim.rover import DriveLimits

    lim = DriveLimits()
    omega = math.radians(lim.omega_max_deg)
    return (
        OutputMeaning("linear_speed", f"fraction of v_max = {lim.v_max:g} m/s", -1.0, 1.0, float(lim.v_max), "m/s",
                      f"forward speed set-point v = out[0] * {lim.v_max:g} m/s; the simulator clips out[0] to "
                      "[0, 1] (trained without reverse) and reads NaN as 0"),
        OutputMeaning("turn_rate", f"fraction of omega_max = {lim.omega_max_deg:g} deg/s", -1.0, 1.0, omega, "rad/s",
                      f"yaw-rate set-point omega = out[1] * {lim.omega_max_deg:g} deg/s ({omega:.6g} rad/s), "
                      "positive turns left (counter-clockwise); clipped to [-1, 1], NaN read as 0"),
    )


def export_facts(loaded: Any, path: Path) -> Any:
    """What the export knows beyond the genome: the source's hash, its layout, the outputs' meaning."""
    import hashlib

    from codegen.interface import ExportFacts
    from toolkit import __version__

    try:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        digest = None
    layout = loaded.layout if isinstance(loaded.layout, dict) else None
    rover = layout is not None and loaded.num_outputs == 2
    return ExportFacts(layout=layout, outputs=rover_outputs() if rover else None, meta=loaded.meta,
                       source_kind=loaded.kind, source_name=Path(path).name, source_sha256=digest,
                       toolkit_version=__version__)
