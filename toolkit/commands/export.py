"""Compile a genome to dependency-free C (controller.h + controller.c) or a MicroPython module.

The generated code computes bit for bit what neat-python's network computes (see docs/compiler.md);
`toolkit verify` proves it for a given build.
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


def add_parser(p: argparse.ArgumentParser) -> None:
    add_source_arguments(p)
    p.add_argument("--target", choices=("c", "micropython"), required=True, help="what to generate")
    p.add_argument("--name", default="controller", metavar="NAME",
                   help="file and symbol prefix: NAME.h/NAME.c with NAME_activate, NAME_NUM_INPUTS ... "
                        "(default: controller)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created if missing)")


def run(args: argparse.Namespace) -> int:
    from codegen.export import export_program
    from codegen.render import check_name

    try:
        check_name(args.name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    loaded, program = load_and_compile(args.path, args.config)
    extra = {"source": str(args.path), "source_kind": loaded.kind, "meta": _jsonable(loaded.meta)}
    try:
        written = export_program(program, args.target, args.out, args.name, extra)
    except OSError as exc:
        raise ToolkitError(f"cannot write {args.out}: {exc}") from None
    print(program.report.summary())
    for path in written.values():
        print(f"wrote {path}")
    return 0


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
