"""Show what the compiler makes of a genome: pruning report, IR as JSON and a network picture.

The IR is the ordered list of node evaluations, each with its links in neat-python's own order,
which is the order every target computes in.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from toolkit.errors import ToolkitError


def add_parser(p: argparse.ArgumentParser) -> None:
    from toolkit.commands.export import add_source_arguments

    add_source_arguments(p)
    p.add_argument("--graph", type=Path, default=None, metavar="FILE",
                   help="write a Graphviz picture of the pruned network (.png, .svg, .pdf, or .dot source)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="also write the pruning report and IR to FILE as one JSON document")


def run(args: argparse.Namespace) -> int:
    from codegen.graph import render_picture, to_dot
    from toolkit.commands.export import load_and_compile
    from toolkit.paths import writable_file

    writable_file(args.json, "--json")
    writable_file(args.graph, "--graph")
    loaded, program = load_and_compile(args.path, args.config, args.ctrnn)
    doc = {"pruning": program.report.to_dict(), "ir": program.to_dict()}
    if args.json:
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    if args.graph:
        try:
            render_picture(to_dot(program, loaded.input_names()), args.graph)
        except (RuntimeError, ValueError, OSError) as exc:
            raise ToolkitError(str(exc)) from None
    try:
        print(f"source: {args.path} ({loaded.kind}, {'feed-forward' if loaded.feed_forward else 'recurrent'})")
        print(program.report.summary())
        print("ir:")
        print(json.dumps(doc["ir"], indent=2))
        for written in (args.json, args.graph):
            if written:
                print(f"wrote {written}")
        sys.stdout.flush()
    except BrokenPipeError:  # `toolkit inspect X | head`: the reader left early, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
