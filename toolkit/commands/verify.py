"""Prove that the compiled target computes bit for bit what neat-python computes.

Builds the target (C with every system compiler found, at -O0..-O3; MicroPython as a module under
this CPython), then compares IEEE-754 bit patterns against neat-python's own network:
(a) open loop on random inputs, special values (+-0, +-inf, NaN, huge, tiny, subnormal) and a
sensor trace recorded in the simulator; (b) closed loop: the simulator driven once by neat-python
and once by the compiled target must produce identical actions and trajectories step for step.
Exit status 0 only when everything is identical, 1 on any mismatch.

With --numeric/--math (docs/numerics.md) the target is compared instead against the numeric mode's
own bit-exact Python reference, on the chosen real target: host C (gcc and clang), Cortex-M4/M0
emulated in Unicorn (--board), or the real MicroPython VM with its .mpy (--vm micropython). For
those modes it also reports the deviation from neat-python's float64 network (max abs error per
output over recorded simulator traces) and, in closed loop, whether the champion's scenario outcome
(success per eval seed) is unchanged; a changed outcome also exits 1.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any

from toolkit.arguments import nonnegative_int, positive_int
from toolkit.errors import ToolkitError
from toolkit.paths import writable_dir, writable_file

BOARDS = ("host", "cortex-m4", "cortex-m0")
VMS = ("cpython", "micropython")


def _board_list(text: str) -> list[str]:
    boards = [b.strip() for b in text.split(",") if b.strip()]
    for b in boards:
        if b not in BOARDS:
            raise argparse.ArgumentTypeError(f"unknown board {b!r} (choose from {', '.join(BOARDS)})")
    return boards


def add_parser(p: argparse.ArgumentParser) -> None:
    from toolkit.commands.export import add_mode_arguments, add_source_arguments

    add_source_arguments(p)
    p.add_argument("--target", choices=("c", "micropython"), default="c", help="what to verify (default: c)")
    add_mode_arguments(p)
    p.add_argument("--board", type=_board_list, default=None, metavar="BOARD[,BOARD]",
                   help="--target c: where to run it: host (gcc and clang, the default), cortex-m4, cortex-m0 "
                        "(emulated in Unicorn); a comma list runs several")
    p.add_argument("--vm", choices=VMS, default=None,
                   help="--target micropython: cpython (import the module here, the default) or micropython "
                        "(the real MicroPython VM under Node, as .py and as mpy-cross .mpy)")
    p.add_argument("--name", default="controller", metavar="NAME", help="symbol prefix to build with (default: controller)")
    p.add_argument("--sources", type=Path, default=None, metavar="DIR",
                   help="verify the files already exported into DIR (default: render them afresh)")
    p.add_argument("--steps", type=nonnegative_int, default=300, metavar="N", help="closed-loop steps (default 300; 0 = no closed loop)")
    p.add_argument("--episodes", type=positive_int, default=3, metavar="K",
                   help="closed-loop episodes (seeds S, S+1, ...; default 3)")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="simulator scenario for traces and closed loop (default: the bundle's, else indoor)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed for random inputs and the episode (default 0)")
    p.add_argument("--random", type=nonnegative_int, default=500, metavar="N", dest="random_count",
                   help="random open-loop input vectors (default 500)")
    p.add_argument("--compilers", default=None, metavar="CC[,CC]",
                   help="C compilers to build with (default: all of gcc, clang found)")
    p.add_argument("--opt-levels", default="-O0,-O1,-O2,-O3", metavar="LIST",
                   help="optimisation levels to build at (default -O0,-O1,-O2,-O3)")
    p.add_argument("--cflags", default="", metavar="FLAGS",
                   help="extra compiler flags appended to -std=c99 -Wall -Wextra -Wpedantic -Werror "
                        "-ffp-contract=off -O<n>, e.g. --cflags=-march=native")
    p.add_argument("--libgcc-double", action="store_true",
                   help="float64 on Cortex-M: link libgcc's double add/sub instead of the toolkit's correctly rounded "
                        "ones (libgcc's Thumb-2 dsub misrounds; shows why they are replaced, docs/numerics.md)")
    p.add_argument("--strict-nan", action="store_true",
                   help="also require NaN results to carry identical sign/payload bits")
    p.add_argument("--report", type=Path, default=None, metavar="FILE", help="write the JSON report here")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep the build directory here")


def _compilers(args: argparse.Namespace, default: list[str]) -> list[str]:
    """The --compilers list, each one a compiler found on PATH (checked before any work starts)."""
    import shutil

    if not args.compilers:
        return default
    names = [c.strip() for c in args.compilers.split(",") if c.strip()]
    for c in names:
        if shutil.which(c) is None:
            raise ToolkitError(f"--compilers: {c!r} is not a compiler on PATH")
    return names


def _write_report(path: Path | None, report: dict[str, Any]) -> None:
    """Write the JSON report (after the result was printed, so a failed write loses nothing shown)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")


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


def _where(args: argparse.Namespace, spec: Any) -> tuple[list[str], str | None]:
    """(boards, vm) for the target; refuses combinations that cannot be verified."""
    if args.target == "c":
        if args.vm is not None:
            raise ToolkitError("--vm applies to --target micropython; for C use --board")
        boards = args.board or ["host"]
        if spec.numeric == "float64" and spec.math == "libm" and boards != ["host"]:
            raise ToolkitError(f"float64 with --math libm is unsupported on {', '.join(b for b in boards if b != 'host')}: "
                               "its libm (newlib) is not this machine's, so neat-python's bits cannot be promised "
                               "there; use --math portable")
        return boards, None
    if args.board is not None:
        raise ToolkitError("--board applies to --target c; for MicroPython use --vm")
    vm = args.vm or "cpython"
    if spec.numeric == "float64" and spec.math == "libm" and vm == "micropython":
        raise ToolkitError("float64 with --math libm is unsupported on the MicroPython VM: its libm (musl) differs "
                           "from this machine's in the last bit (math.tanh(0.3)); use --math portable")
    if spec.numeric == "float32":
        raise ToolkitError("float32 is unsupported on MicroPython (its float is the port's C double or float); "
                           "use --numeric float64 --math portable or --numeric fixed")
    return [], vm


def _mode_fields(spec: Any, target: str, boards: list[str], vm: str | None) -> dict[str, Any]:
    out: dict[str, Any] = {"numeric": spec.numeric, "math": spec.math, "mode": spec.label(),
                           "board": (boards if len(boards) > 1 else boards[0]) if target == "c" else None,
                           "vm": vm if target == "micropython" else None}
    if spec.numeric == "fixed":
        out.update({"frac_bits": spec.frac_bits, "table_bits": spec.table_bits})
    return out


def _env_setup(args: argparse.Namespace, loaded: Any, scenario: str) -> tuple[Any, dict[str, Any] | None, str | None]:
    """(env factory or None, layout, why the closed loop is skipped)."""
    layout = _layout_for(loaded, scenario)
    if args.steps <= 0:
        return None, layout, None
    if layout is None:
        return None, layout, (f"closed loop skipped: no sensor layout for {scenario} has the genome's "
                              f"{loaded.num_inputs} inputs")
    if loaded.num_outputs != 2:
        return None, layout, (f"closed loop skipped: the rover takes 2 actions, the genome has "
                              f"{loaded.num_outputs} outputs")
    try:
        from toolkit.evaluators import EnvSpec
    except ImportError as exc:
        return None, layout, f"closed loop skipped: simulator unavailable ({exc})"
    return EnvSpec(scenario, layout, max_time_s=args.steps * 0.1 + 1.0).make, layout, None


def _chunks(vectors: list[list[float]], size: int = 100) -> list[list[list[float]]]:
    return [vectors[i:i + size] for i in range(0, len(vectors), size)]


def _episode(env_factory: Any, policy: Any, reset: Any, seed: int, steps: int) -> dict[str, Any]:
    """One evaluation episode (the simulator's own run_episode) with outputs clipped to the action box."""
    import random

    import numpy as np

    from sim.episode import run_episode

    class _Clipped:
        def reset(self) -> None:
            reset()

        def __call__(self, obs: Any) -> Any:
            return np.clip(np.asarray(policy([float(x) for x in obs]), dtype=np.float64), -1.0, 1.0)

    random.seed(seed)
    np.random.seed(seed % 2**32)
    env = env_factory()
    try:
        res = run_episode(env, _Clipped(), seed, max_steps=steps)
    finally:
        env.close()
    return {"success": bool(res.success), "fitness": float(res.fitness), "steps": int(res.steps),
            "targets_visited": int(res.targets_visited), "collisions": int(res.collisions),
            "observations": [[float(x) for x in row] for row in res.observations]}


def _neat_outputs(make_reference: Any, traces: list[list[list[float]]]) -> tuple[list[list[list[float]]],
                                                                              list[list[list[float]]]]:
    """neat-python's float64 outputs over `traces` (reset before each); a trace stops where neat-python raises."""
    kept, outs = [], []
    for t in traces:
        ref = make_reference()
        ref.reset()
        ok: list[list[float]] = []
        res: list[list[float]] = []
        for v in t:
            try:
                res.append(ref.activate(v))
            except (OverflowError, ZeroDivisionError, ValueError):
                break
            ok.append(v)
        if ok:
            kept.append(ok)
            outs.append(res)
    return kept, outs


def _run_mode(args: argparse.Namespace, loaded: Any, program: Any, spec: Any, boards: list[str], vm: str | None,
              scenario: str) -> int:
    """verify --numeric/--math: the mode's reference vs the chosen real target, deviation, closed-loop outcome."""
    import random

    from codegen.numerics.verify_modes import ModePolicy, max_abs_deviation, verify_mode
    from codegen.verify import NeatReference, random_inputs, special_inputs

    if args.sources is not None:
        raise ToolkitError("--sources is only supported with --numeric float64 --math libm (numeric modes are "
                           "verified from freshly rendered code)")
    opt_levels = [o.strip() for o in args.opt_levels.split(",") if o.strip()]
    for o in opt_levels:
        if o not in ("-O0", "-O1", "-O2", "-O3", "-Os", "-Og"):
            raise ToolkitError(f"--opt-levels: {o!r} is not one of -O0 -O1 -O2 -O3 -Os -Og")
    compilers = _compilers(args, ["gcc", "clang"])

    def make_reference() -> NeatReference:
        return NeatReference(loaded.network, not loaded.feed_forward)

    env_factory, layout, note = _env_setup(args, loaded, scenario)
    if note:
        print(note)
    rng = random.Random(args.seed)
    random_traces = _chunks(random_inputs(program, rng, args.random_count, _ranges(layout)))
    sequences: list[tuple[str, list[list[float]]]] = [(f"random-{i}", t) for i, t in enumerate(random_traces)]
    sequences += [(f"special-{i}", t) for i, t in enumerate(_chunks(special_inputs(program, rng)))]

    # Closed loop: the champion's outcome per eval seed, float64 neat-python vs the numeric mode.
    episodes: list[dict[str, Any]] = []
    sim_traces: list[list[list[float]]] = []
    if env_factory is not None:
        neat_ref = make_reference()
        policy = ModePolicy(program, spec)
        for k in range(max(args.episodes, 1)):
            seed = args.seed + k
            print(f"closed loop: seed {seed}, up to {args.steps} steps: neat-python float64 vs {spec.label()}", flush=True)
            a = _episode(env_factory, neat_ref.activate, neat_ref.reset, seed, args.steps)
            b = _episode(env_factory, policy, policy.reset, seed, args.steps)
            sim_traces += [t for t in _chunks(a.pop("observations"), 300) + _chunks(b.pop("observations"), 300) if t]
            episodes.append({"seed": seed, "float64": a, "mode": b, "same_success": a["success"] == b["success"]})
        sequences += [(f"sim-trace-{i}", t) for i, t in enumerate(sim_traces)]
    outcome_unchanged = all(e["same_success"] for e in episodes) if episodes else None

    traces = [t for _n, t in sequences]
    print(f"open loop: {sum(len(t) for t in traces)} vectors in {len(traces)} traces ("
          + ", ".join(f"{k} {sum(len(t) for n, t in sequences if n.startswith(k))}"
                      for k in ("random", "special", "sim-trace")) + f"), mode {spec.label()}", flush=True)
    try:
        rep = verify_mode(program, spec, traces, compilers=compilers if "host" in boards else (),
                          boards=[b for b in boards if b != "host"], micropython_vm=vm == "micropython", mpy=True,
                          cpython=vm == "cpython", opt_levels=opt_levels, extra_flags=shlex.split(args.cflags),
                          log=lambda m: print(m, flush=True), name=args.name,
                          softdouble=False if args.libgcc_double else None).to_dict()
    except (OSError, RuntimeError) as exc:  # a ToolkitError (TargetError, UnsupportedError) passes through
        raise ToolkitError(f"cannot run the target: {exc}") from None
    if not rep["targets"]:
        raise ToolkitError("no target ran (no C compiler among " + ", ".join(compilers) + ")")

    dev_kind = "simulator" if sim_traces else "random"
    dev_in, f64 = _neat_outputs(make_reference, sim_traces or random_traces)
    max_err = max_abs_deviation(program, spec, dev_in, f64) if dev_in else None

    report: dict[str, Any] = {
        "bit_identical": rep["bit_identical"], **_mode_fields(spec, args.target, boards, vm),
        "target": args.target, "seed": args.seed, "name": args.name,
        "targets": [{"target": t, "comparisons": rep["comparisons"].get(t, 0), "mismatch": rep["mismatches"].get(t),
                     "first_mismatch": rep["first_mismatches"].get(t)} for t in rep["targets"]],
        "mismatches": rep["mismatches"], "measurements": rep["measurements"],
        "open_loop": {"sequences": {n: len(t) for n, t in sequences}},
        "max_abs_error": max_err, "deviation_traces": dev_kind,
        "deviation_steps": sum(len(t) for t in dev_in),
        "outcome_unchanged": outcome_unchanged,
        "closed_loop": {"episodes": episodes, "steps_requested": args.steps} if episodes else None,
        "steps": sum(e["float64"]["steps"] + e["mode"]["steps"] for e in episodes),
        "reference": {"mode": spec.label(), "python": "codegen.numerics.render_modes.reference",
                      "float64_network": program.reference},
        "build_errors": [],
        "exactness_notes": ["Every NaN compares equal to every NaN (IEEE-754 leaves a NaN result's sign and "
                            "payload unspecified; x86 and WebAssembly differ).",
                            "The closed-loop outcome compares success per seed between neat-python (float64) and "
                            "the mode's bit-exact reference; the simulator traces of both runs are part of the "
                            "open-loop comparison of the target, so the target sees the same inputs."],
        "source": {"path": str(args.path), "kind": loaded.kind, "feed_forward": loaded.feed_forward},
        "pruning": program.report.to_dict(), "scenario": scenario,
        "selftests": rep.get("selftests"), "band_vectors": rep.get("band_vectors"),
    }
    if note:
        report["closed_loop_note"] = note
    if max_err is not None:
        print(f"deviation from float64 (max abs error per output over {report['deviation_steps']} {dev_kind} "
              f"steps): " + " ".join(f"{e:.3g}" for e in max_err))
    for e in episodes:
        print(f"  seed {e['seed']}: float64 success={e['float64']['success']} fitness={e['float64']['fitness']:.3f}"
              f" | {spec.label()} success={e['mode']['success']} fitness={e['mode']['fitness']:.3f}")
    if outcome_unchanged is not None:
        print(f"closed-loop outcome {'unchanged' if outcome_unchanged else 'CHANGED'} over {len(episodes)} seed(s)")
    for label, detail in rep["first_mismatches"].items():
        print(f"MISMATCH on {label}: trace {detail['trace']} step {detail['step']} output {detail['output']}: "
              f"reference {detail['reference']} target {detail['target']}\n  inputs: {' '.join(detail.get('inputs', []))}")
    if rep["bit_identical"]:
        print(f"bit-identical ({spec.label()}): " + ", ".join(rep["targets"]))
    else:
        print(f"NOT bit-identical ({spec.label()}): " + "; ".join(f"{k}: {v}" for k, v in rep["mismatches"].items()))
    _write_report(args.report, report)
    return 0 if rep["bit_identical"] and outcome_unchanged is not False else 1


def run(args: argparse.Namespace) -> int:
    from codegen.render import check_name
    from codegen.verify import BuildError, NeatReference, run_verification
    from toolkit.commands.export import load_and_compile, mode_spec

    try:
        check_name(args.name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    writable_file(args.report, "--report")
    writable_dir(args.keep, "--keep")
    _compilers(args, [])
    loaded, program = load_and_compile(args.path, args.config, args.ctrnn)
    mode = mode_spec(args, program)
    boards, vm = _where(args, mode)
    scenario = args.scenario or (loaded.meta.get("scenario") if loaded.kind == "bundle" else None) or "indoor"
    if loaded.kind == "bundle" and args.scenario and loaded.meta.get("scenario") not in (None, args.scenario):
        raise ToolkitError(f"--scenario {args.scenario} but the champion was evolved in {loaded.meta.get('scenario')}")

    if not (mode.numeric == "float64" and mode.math == "libm"):
        return _run_mode(args, loaded, program, mode, boards, vm, scenario)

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

    compilers = _compilers(args, [])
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
    report.update(_mode_fields(mode, args.target, boards, vm))
    cl_done = report.get("closed_loop")
    # float64/libm is compared with neat-python itself: bit identity means zero error, and an identical
    # closed loop step for step implies an unchanged outcome.
    report["max_abs_error"] = [0.0] * program.num_outputs if report["bit_identical"] else None
    report["outcome_unchanged"] = (all(t["identical"] for t in cl_done["targets"]) if cl_done else None)
    if closed_loop_note:
        report["closed_loop_note"] = closed_loop_note
    for err in report["build_errors"]:
        print(err, file=sys.stderr)
    n_targets = len(report["targets"])
    compared = sum(t["open_loop"]["compared"] for t in report["targets"])
    if report["bit_identical"]:
        cl = report.get("closed_loop")
        cl_text = (f", closed loop {len(cl['episodes'])} episode(s), {cl['reference_steps']} steps identical"
                   if cl else "")
        print(f"bit-identical: {n_targets} build(s), {compared} open-loop comparisons{cl_text}")
        _write_report(args.report, report)
        return 0
    print("NOT bit-identical (see above" + (f" and {args.report}" if args.report else "") + ")")
    _write_report(args.report, report)
    return 1
