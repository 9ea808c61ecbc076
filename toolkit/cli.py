"""The `toolkit` command.

Deliberately thin: each subcommand lives in its own module under `toolkit.commands` and exposes
`add_parser(subparsers)` and `run(args) -> int`. This file only wires them together so that a
subcommand's import cost (pymunk, compilers, buses) is paid only when that subcommand runs.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from toolkit import __version__
from toolkit.arguments import positive_int
from toolkit.errors import ToolkitError

# (subcommand, module, one-line help). Order is the pipeline order shown in --help.
COMMANDS: list[tuple[str, str, str]] = [
    ("evolve", "toolkit.commands.evolve", "evolve a controller with NEAT in the simulator"),
    ("eval", "toolkit.commands.eval", "evaluate a champion against the baselines (heuristic, planner) on held-out seeds"),
    ("inspect", "toolkit.commands.inspect", "show a genome's pruning report, IR and network picture"),
    ("export", "toolkit.commands.export", "compile a genome to dependency-free C or MicroPython"),
    ("verify", "toolkit.commands.verify", "prove the compiled target is bit-identical to neat-python"),
    ("sitl", "toolkit.commands.sitl", "run the compiled firmware against the simulator over CAN/MAVLink"),
    ("compare", "toolkit.commands.compare", "write a markdown report comparing evolution runs"),
    ("finetune", "toolkit.commands.finetune", "fine-tune a champion's own sparse graph with PPO (needs the [rl] extra)"),
    ("baseline", "toolkit.commands.baseline", "train a deep-RL baseline (SAC, 3x256 MLP) on a scenario (needs [rl])"),
]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `toolkit CMD: error: ...` and exit 2, no usage block.

    Why: every error a user can act on is one line (the usage is one `--help` away), so scripts and
    people read the same thing whether the file or the argument was wrong.
    """

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="toolkit",
        description="NEAT rover controllers: simulate, evolve, compile to firmware, verify bit-for-bit.",
        epilog="Pipeline: toolkit evolve -> toolkit eval -> toolkit export -> toolkit verify -> toolkit sitl. "
        "Run 'toolkit COMMAND --help' for each command's options.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--max-nodes", type=positive_int, default=None, metavar="N",
                        help="refuse genomes with more than N nodes (default 10000; a loaded file is untrusted)")
    parser.add_argument("--max-links", type=positive_int, default=None, metavar="N",
                        help="refuse genomes with more than N connections (default 100000)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name, help_text in COMMANDS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # subcommand not built yet
            raise
        p = sub.add_parser(name, help=help_text, description=(module.__doc__ or help_text).strip().split("\n\n")[0])
        module.add_parser(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    if args.max_nodes is not None or args.max_links is not None:
        from toolkit.validation import set_limits

        set_limits(args.max_nodes, args.max_links)
    try:
        return int(args._run(args) or 0)
    except ToolkitError as exc:
        print(f"toolkit {args.command}: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (`toolkit ... | head`): stop quietly, as a SIGPIPE-killed tool does (128 + 13),
        # with stdout pointed at /dev/null so the interpreter's final flush cannot fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        # Output paths are checked before long work (toolkit.paths); this is the net for the rest.
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"toolkit {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _one_line(text: str) -> str:
    """The first line of a message (a compiler's output stays in the report or the build log)."""
    first = text.strip().splitlines()[0] if text.strip() else "failed"
    return first if len(text.strip().splitlines()) <= 1 else first + " (...)"


if __name__ == "__main__":
    sys.exit(main())
