"""Prove that the compiled target computes bit for bit what neat-python computes.

Builds the target (C with every system compiler found, at -O0..-O3; MicroPython as a module under
this CPython), then compares IEEE-754 bit patterns against neat-python's own network:
(a) open loop on random inputs, special values (+-0, +-inf, NaN, huge, tiny, subnormal) and a
sensor trace recorded in the simulator; (b) closed loop: the simulator driven once by neat-python
and once by the compiled target must produce identical actions and trajectories step for step.
Exit status 0 only when everything is identical, 1 on any mismatch.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError


def add_parser(p: argparse.ArgumentParser) -> None:
    from toolkit.commands.export import add_source_arguments

    add_source_arguments(p)
    p.add_argument("--target", choices=("c", "micropython"), default="c", help="what to verify (default: c)")
    p.add_argument("--name", default="controller", metavar="NAME", help="symbol prefix to build with (default: controller)")
    p.add_argument("--sources", type=Path, default=None, metavar="DIR",
                   help="verify the files already exported into DIR (default: render them afresh)")
    p.add_argument("--steps", type=int, default=300, metavar="N", help="closed-loop steps (default 300; 0 = no closed loop)")
    p.add_argument("--episodes", type=int, default=3, metavar="K",
                   help="closed-loop episodes (seeds S, S+1, ...; default 3)")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="simulator scenario for traces and closed loop (default: the bundle's, else indoor)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed for random inputs and the episode (default 0)")
    p.add_argument("--random", type=int, default=500, metavar="N", dest="random_count",
                   help="random open-loop input vectors (default 500)")
    p.add_argument("--compilers", default=None, metavar="CC[,CC]",
                   help="C compilers to build with (default: all of gcc, clang found)")
    p.add_argument("--opt-levels", default="-O0,-O1,-O2,-O3", metavar="LIST",
                   help="optimisation levels to build at (default -O0,-O1,-O2,-O3)")
    p.add_argument("--cflags", default="", metavar="FLAGS",
                   help="extra compiler flags appended to -std=c99 -Wall -Wextra -Wpedantic -Werror "
                        "-ffp-contract=off -O<n>, e.g. --cflags=-march=native")
    p.add_argument("--strict-nan", action="store_true",
                   help="also require NaN results to carry identical sign/payload bits")
    p.add_argument("--report", type=Path, default=None, metavar="FILE", help="write the JSON report here")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep the build directory here")


def _layout_for(loaded: Any, scenario: str) -> dict[str, Any] | None:
    """The sensor layout to simulate: the bundle's own, else the scenario default if its width fits."""
    if loaded.layout:
        return dict(loaded.layout)
    try:
        from sim.layout import make_layout
    except ImportError:
        return None
    try:
        layout = make_layout(scenario=scenario)
    except Exception:  # unknown scenario in the simulator
        return None
    d = layout.to_dict()
    return d if len(d.get("inputs", ())) == loaded.num_inputs else None


def _ranges(layout: dict[str, Any] | None) -> list[tuple[float, float]] | None:
    if not layout or not layout.get("inputs"):
        return None
    out = []
    for spec in layout["inputs"]:
        try:
            out.append((float(spec["low"]), float(spec["high"])))
        except (KeyError, TypeError, ValueError):
            return None
    return out


def run(args: argparse.Namespace) -> int:
    from codegen.render import check_name
    from codegen.verify import BuildError, NeatReference, run_verification
    from toolkit.commands.export import load_and_compile

    try:
        check_name(args.name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    loaded, program = load_and_compile(args.path, args.config)
    scenario = args.scenario or (loaded.meta.get("scenario") if loaded.kind == "bundle" else None) or "indoor"
    if loaded.kind == "bundle" and args.scenario and loaded.meta.get("scenario") not in (None, args.scenario):
        raise ToolkitError(f"--scenario {args.scenario} but the champion was evolved in {loaded.meta.get('scenario')}")

    sources = None
    if args.sources is not None:
        names = [f"{args.name}.h", f"{args.name}.c"] if args.target == "c" else [f"{args.name}.py"]
        try:
            sources = {n: (args.sources / n).read_text() for n in names}
        except OSError as exc:
            raise ToolkitError(f"--sources {args.sources}: {exc}") from None

    layout = _layout_for(loaded, scenario)
    env_factory = None
    closed_loop_note = None
    if args.steps > 0:
        if layout is None:
            closed_loop_note = (f"closed loop skipped: no sensor layout for {scenario} has the genome's "
                                f"{loaded.num_inputs} inputs")
        elif loaded.num_outputs != 2:
            closed_loop_note = f"closed loop skipped: the rover takes 2 actions, the genome has {loaded.num_outputs} outputs"
        else:
            try:
                from toolkit.evaluators import EnvSpec
            except ImportError as exc:
                closed_loop_note = f"closed loop skipped: simulator unavailable ({exc})"
            else:
                spec = EnvSpec(scenario, layout, max_time_s=args.steps * 0.1 + 1.0)
                env_factory = spec.make
    if closed_loop_note:
        print(closed_loop_note)

    compilers = [c.strip() for c in args.compilers.split(",") if c.strip()] if args.compilers else []
    opt_levels = [o.strip() for o in args.opt_levels.split(",") if o.strip()]
    for o in opt_levels:
        if o not in ("-O0", "-O1", "-O2", "-O3", "-Os", "-Og"):
            raise ToolkitError(f"--opt-levels: {o!r} is not one of -O0 -O1 -O2 -O3 -Os -Og")

    def make_reference() -> NeatReference:
        return NeatReference(loaded.network, not loaded.feed_forward)

    def log(msg: str) -> None:
        print(msg, flush=True)

    with tempfile.TemporaryDirectory(prefix="toolkit-verify-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        try:
            report = run_verification(program, make_reference, args.target, work, name=args.name, sources=sources,
                                      compilers=compilers, opt_levels=opt_levels, seed=args.seed,
                                      extra_flags=shlex.split(args.cflags),
                                      random_count=args.random_count, ranges=_ranges(layout),
                                      env_factory=env_factory, steps=args.steps, episodes=args.episodes,
                                      strict_nan=args.strict_nan, log=log)
        except BuildError as exc:
            raise ToolkitError(str(exc)) from None
    report["source"] = {"path": str(args.path), "kind": loaded.kind, "feed_forward": loaded.feed_forward}
    report["pruning"] = program.report.to_dict()
    report["scenario"] = scenario
    if closed_loop_note:
        report["closed_loop_note"] = closed_loop_note
    for err in report["build_errors"]:
        print(err, file=sys.stderr)
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.report}")
    n_targets = len(report["targets"])
    compared = sum(t["open_loop"]["compared"] for t in report["targets"])
    if report["bit_identical"]:
        cl = report.get("closed_loop")
        cl_text = (f", closed loop {len(cl['episodes'])} episode(s), {cl['reference_steps']} steps identical"
                   if cl else "")
        print(f"bit-identical: {n_targets} build(s), {compared} open-loop comparisons{cl_text}")
        return 0
    print("NOT bit-identical (see above" + (f" and {args.report}" if args.report else "") + ")")
    return 1
