"""Build a target, drive it next to neat-python, and compare IEEE-754 bit patterns.

Why bits and not a tolerance: the claim is that the firmware computes *exactly* what the evolved
network computed, so a controller that was good in simulation is the same controller on the rover.
Any difference, even in the last bit or in a NaN's sign, is reported with the step, the inputs,
both outputs in hex and the first node whose value differs.

Pieces:
* `build_c` compiles the exported `<name>.c` (the very text that was exported) with a harness that
  speaks a line protocol over stdin/stdout (`firmware_templates/controller_harness.c.j2`).
* `CTarget` / `PyTarget` run a built target (a persistent subprocess, or the MicroPython module
  imported into CPython); `NeatReference` is neat-python's own network.
* `open_loop` feeds input sequences (random, special values, recorded sensor traces) to both.
* `closed_loop` runs an environment twice, once driven by each side, and compares actions and
  trajectories step by step. The environment comes from a factory the caller passes in, so this
  module never imports the simulator.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import random
import shutil
import struct
import subprocess
import sys
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from codegen.ir import Program
from codegen.render import render, render_harness

BASE_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off"]
DEFAULT_OPT_LEVELS = ("-O0", "-O1", "-O2", "-O3")

SPECIAL_VALUES: tuple[float, ...] = (
    0.0, -0.0, math.inf, -math.inf, math.nan, -math.nan, 1e308, -1e308, 5e-324, -5e-324,
    2.2250738585072014e-308, -2.2250738585072014e-308, 1e-300, 1.0, -1.0, 0.5, 60.0, -60.0, 12.0, -12.0,
    1e154, -1e154, 1e103, -1e103, 1e200, 3.4, -3.4, 1e-7, 0.2, 0.4,
)


class BuildError(RuntimeError):
    """The compiler rejected the generated code (the message carries its diagnostics)."""


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def from_bits(b: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", b))[0]


def hexbits(x: float) -> str:
    return f"{bits(x):016x}"


# ---------------------------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------------------------

def find_compilers(names: Iterable[str] = ("gcc", "clang")) -> list[str]:
    """The C compilers on PATH, in the given order."""
    return [n for n in names if shutil.which(n)]


@functools.cache
def compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return out.splitlines()[0].strip() if out else "unknown"


@dataclass
class Build:
    compiler: str
    version: str
    flags: list[str]
    exe: Path
    trace: bool = False

    def label(self) -> str:
        opt = next((f for f in self.flags if f.startswith("-O")), "")
        return f"{self.compiler} {opt}".strip()

    def to_dict(self) -> dict[str, Any]:
        return {"compiler": self.compiler, "version": self.version, "flags": self.flags}


def build_c(program: Program, workdir: Path, compiler: str, opt: str = "-O2", name: str = "controller",
            sources: dict[str, str] | None = None, trace: bool = False,
            extra_flags: Sequence[str] = ()) -> Build:
    """Compile `<name>.c` plus the harness into an executable under `workdir`.

    `sources` are the exported files to verify (exactly those texts); when omitted they are
    rendered from `program`. A trace build (diagnosis only) is always rendered with node tracing.
    """
    flags = [*BASE_FLAGS, opt, *extra_flags]
    tag = f"{compiler}{opt}{'-trace' if trace else ''}{''.join(extra_flags)}"
    tag = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in tag)[:80]
    d = Path(workdir) / f"build-{tag}"
    d.mkdir(parents=True, exist_ok=True)
    files = render(program, "c", name, trace=True) if trace else (sources or render(program, "c", name))
    for fname, text in files.items():
        (d / fname).write_text(text)
    (d / "harness.c").write_text(render_harness(program, name, trace=trace))
    exe = d / "harness"
    cmd = [compiler, *flags, "-o", str(exe), str(d / f"{name}.c"), str(d / "harness.c"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")
    return Build(compiler, compiler_version(compiler), flags, exe, trace)


# ---------------------------------------------------------------------------------------------
# targets and the reference
# ---------------------------------------------------------------------------------------------

class CTarget:
    """A built C harness as a persistent subprocess (one line in, one line out)."""

    def __init__(self, build: Build, num_outputs: int) -> None:
        self.build = build
        self.num_outputs = num_outputs
        self.proc = subprocess.Popen([str(build.exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     bufsize=1)

    def _ask(self, line: str) -> str:
        assert self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        reply = self.proc.stdout.readline()
        if not reply:
            raise RuntimeError(f"{self.build.exe} exited (code {self.proc.poll()})")
        if reply.startswith("error"):
            raise RuntimeError(f"{self.build.exe}: {reply.strip()}")
        return reply

    def reset(self) -> None:
        self._ask("r")

    def activate_bits(self, values: Sequence[float]) -> list[int]:
        reply = self._ask("a " + " ".join(hexbits(v) for v in values))
        return [int(w, 16) for w in reply.split()[: self.num_outputs]]

    def activate(self, values: Sequence[float]) -> list[float]:
        return [from_bits(b) for b in self.activate_bits(values)]

    def trace_bits(self, values: Sequence[float]) -> tuple[list[int], list[int]]:
        """(outputs, node values) from a trace build."""
        reply = self._ask("a " + " ".join(hexbits(v) for v in values))
        head, _, tail = reply.partition("|")
        return [int(w, 16) for w in head.split()], [int(w, 16) for w in tail.split()]

    def bench(self, values: Sequence[float], iters: int) -> float:
        return float(self._ask(f"b {iters} " + " ".join(hexbits(v) for v in values)))

    def run_script(self, commands: list[str]) -> list[str]:
        """Send many commands at once (fast path for open loop); one reply line per command."""
        assert self.proc.stdin and self.proc.stdout
        import threading

        replies: list[str] = []

        def reader() -> None:
            assert self.proc.stdout
            for _ in range(len(commands)):
                line = self.proc.stdout.readline()
                if not line:
                    break
                replies.append(line)

        t = threading.Thread(target=reader)
        t.start()
        for i in range(0, len(commands), 256):
            self.proc.stdin.write("".join(c + "\n" for c in commands[i:i + 256]))
            self.proc.stdin.flush()
        t.join()
        if len(replies) != len(commands):
            raise RuntimeError(f"{self.build.exe} answered {len(replies)} of {len(commands)} commands")
        return replies

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin
                self.proc.stdin.write("q\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    def label(self) -> str:
        return self.build.label()

    def describe(self) -> dict[str, Any]:
        return {"target": "c", **self.build.to_dict()}


class PyTarget:
    """The MicroPython module, imported into this CPython (a real MicroPython VM: numerics issue)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        spec = importlib.util.spec_from_file_location(f"_rover_target_{uuid.uuid4().hex}", self.path)
        assert spec and spec.loader
        self.module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(self.module)

    def reset(self) -> None:
        self.module.reset()

    def activate(self, values: Sequence[float]) -> list[float]:
        return list(self.module.activate(list(values)))

    def activate_bits(self, values: Sequence[float]) -> list[int]:
        return [bits(v) for v in self.activate(values)]

    def close(self) -> None:
        pass

    def label(self) -> str:
        return f"micropython module under CPython {sys.version.split()[0]}"

    def describe(self) -> dict[str, Any]:
        return {"target": "micropython", "interpreter": f"CPython {sys.version.split()[0]}", "flags": []}


class NeatReference:
    """neat-python's own network: `activate` returns outputs or raises what neat-python raises."""

    def __init__(self, make_network: Callable[[], Any], recurrent: bool) -> None:
        self.make_network = make_network
        self.recurrent = recurrent
        self.net = make_network()

    def reset(self) -> None:
        if self.recurrent:
            self.net.reset()
        else:
            self.net = self.make_network()

    def activate(self, values: Sequence[float]) -> list[float]:
        return [float(v) for v in self.net.activate([float(v) for v in values])]

    def node_value(self, key: int) -> float | None:
        vals = self.net.values[self.net.active] if self.recurrent else self.net.values
        v = vals.get(key)
        return None if v is None else float(v)


# ---------------------------------------------------------------------------------------------
# open loop
# ---------------------------------------------------------------------------------------------

@dataclass
class Mismatch:
    target: str
    sequence: str
    step: int
    inputs: list[float]
    expected: list[float]
    got_bits: list[int]
    first_node: dict[str, Any] | None = None
    kind: str = "open-loop"

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "target": self.target,
            "sequence": self.sequence,
            "step": self.step,
            "inputs_hex": [hexbits(v) for v in self.inputs],
            "neat_hex": [hexbits(v) for v in self.expected],
            "target_hex": [f"{b:016x}" for b in self.got_bits],
            "first_differing_node": self.first_node,
        }

    def describe(self) -> str:
        lines = [f"MISMATCH ({self.kind}) on {self.target}: sequence {self.sequence!r}, step {self.step}"]
        lines.append("  inputs: " + " ".join(hexbits(v) for v in self.inputs[:64])
                     + (" ..." if len(self.inputs) > 64 else ""))
        lines.append("  neat:   " + " ".join(hexbits(v) for v in self.expected))
        lines.append("  target: " + " ".join(f"{b:016x}" for b in self.got_bits))
        if self.first_node and self.first_node.get("key") is None:
            lines.append(f"  first differing node: none found ({self.first_node.get('note') or self.first_node.get('error')})")
        elif self.first_node:
            fn = self.first_node
            lines.append(f"  first differing node: {fn['key']} ({fn['activation']}/{fn['aggregation']}) "
                         f"neat {fn['neat_hex']} target {fn['target_hex']}")
        return "\n".join(lines)


@dataclass
class TargetResult:
    description: dict[str, Any]
    compared: int = 0
    raised: int = 0
    nan_payload_differences: int = 0  # both sides NaN, different sign/payload bits (see docs)
    mismatch_count: int = 0
    mismatches: list[Mismatch] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return not self.mismatches


def _is_nan_bits(b: int) -> bool:
    return (b & 0x7FF0000000000000) == 0x7FF0000000000000 and (b & 0x000FFFFFFFFFFFFF) != 0


def compare_bits(expected: Sequence[int], got: Sequence[int], strict_nan: bool = False) -> tuple[bool, bool]:
    """(identical, differs only in NaN sign/payload). Non-NaN values must match bit for bit.

    With `strict_nan` a NaN must carry the same bits too. By default two NaNs match: which NaN
    an IEEE add or multiply of two NaNs returns depends on operand order in the machine
    instruction, and CPython itself returns different NaN signs for the same `x + y` depending on
    whether the bytecode has been specialised (docs/compiler.md shows it). No arithmetic in
    neat-python lets a NaN's sign reach a non-NaN value.
    """
    if len(expected) != len(got):
        return False, False
    nan_only = False
    for a, b in zip(expected, got, strict=True):
        if a == b:
            continue
        if not strict_nan and _is_nan_bits(a) and _is_nan_bits(b):
            nan_only = True
            continue
        return False, False
    return True, nan_only


def _reference_run(ref: NeatReference, seq: list[list[float]]) -> list[list[float] | None]:
    """Reference outputs for a sequence; None where neat-python raised (then both sides reset)."""
    ref.reset()
    outs: list[list[float] | None] = []
    for vec in seq:
        try:
            outs.append(ref.activate(vec))
        except (OverflowError, ZeroDivisionError, ValueError):
            outs.append(None)
            ref.reset()
    return outs


def open_loop(program: Program, make_reference: Callable[[], NeatReference], targets: Sequence[Any],
              sequences: Sequence[tuple[str, list[list[float]]]], max_mismatches: int = 5,
              strict_nan: bool = False) -> list[TargetResult]:
    """Compare every target with neat-python on every sequence (reset at each sequence start)."""
    ref = make_reference()
    expected = [(name, seq, _reference_run(ref, seq)) for name, seq in sequences]
    results = []
    for tgt in targets:
        res = TargetResult(tgt.describe())
        for name, seq, outs in expected:
            got = _target_run(tgt, seq, outs)
            for step, (vec, exp, g) in enumerate(zip(seq, outs, got, strict=True)):
                if exp is None:
                    res.raised += 1
                    continue
                res.compared += 1
                same, nan_only = compare_bits([bits(x) for x in exp], g, strict_nan)
                if not same:
                    res.mismatch_count += 1
                    if len(res.mismatches) < max_mismatches:
                        res.mismatches.append(Mismatch(tgt.label(), name, step, vec, exp, g))
                elif nan_only:
                    res.nan_payload_differences += 1
        results.append(res)
    return results


def _target_run(tgt: Any, seq: list[list[float]], outs: list[list[float] | None]) -> list[list[int]]:
    if isinstance(tgt, CTarget):
        cmds = ["r"]
        for vec, exp in zip(seq, outs, strict=True):
            cmds.append("a " + " ".join(hexbits(v) for v in vec))
            if exp is None:
                cmds.append("r")
        replies = tgt.run_script(cmds)
        got = []
        for cmd, reply in zip(cmds, replies, strict=True):
            if cmd.startswith("a"):
                if reply.startswith("error"):
                    raise RuntimeError(f"{tgt.label()}: {reply.strip()}")
                got.append([int(w, 16) for w in reply.split()[: tgt.num_outputs]])
        return got
    tgt.reset()
    got = []
    for vec, exp in zip(seq, outs, strict=True):
        got.append(tgt.activate_bits(vec))
        if exp is None:
            tgt.reset()
    return got


def first_differing_node(program: Program, make_reference: Callable[[], NeatReference], trace_build: Build,
                         seq: Sequence[Sequence[float]], step: int) -> dict[str, Any]:
    """Replay `seq[:step+1]` on neat-python and on a trace build; the first node whose bits differ."""
    ref = make_reference()
    ref.reset()
    tgt = CTarget(trace_build, program.num_outputs)
    try:
        tgt.reset()
        node_bits: list[int] = []
        for i in range(step + 1):
            try:
                ref.activate(seq[i])
            except (OverflowError, ZeroDivisionError, ValueError):
                ref.reset()
                tgt.trace_bits(seq[i])
                tgt.reset()
                continue
            _outs, node_bits = tgt.trace_bits(seq[i])
        for pos, node in enumerate(program.nodes):
            v = ref.node_value(node.key)
            if v is None or pos >= len(node_bits):
                continue
            if bits(v) != node_bits[pos]:
                operands = []
                for lk in node.links:
                    src = lk.source
                    if src.kind == "input":
                        val = seq[step][src.index]
                    elif src.kind == "zero":
                        val = 0.0
                    else:
                        val = None
                    operands.append({"from": src.to_json(), "weight_hex": lk.weight.hex(),
                                     "value_hex": hexbits(val) if val is not None else None})
                return {"key": node.key, "position": pos, "activation": node.activation,
                        "aggregation": node.aggregation, "neat_hex": hexbits(v),
                        "target_hex": f"{node_bits[pos]:016x}", "links": operands}
        return {"key": None, "note": "every node of a trace build rendered from the IR agrees with neat-python "
                                     "here: the difference lies in the verified sources (edited or stale), "
                                     "or in how they are compiled"}
    finally:
        tgt.close()


# ---------------------------------------------------------------------------------------------
# input generation
# ---------------------------------------------------------------------------------------------

def random_inputs(program: Program, rng: random.Random, count: int,
                  ranges: Sequence[tuple[float, float]] | None = None) -> list[list[float]]:
    """Random vectors: within the sensor ranges when known, else Gaussian at assorted scales."""
    out = []
    n = program.num_inputs
    for _ in range(count):
        if ranges and rng.random() < 0.7:
            out.append([lo + (hi - lo) * rng.random() if math.isfinite(lo) and math.isfinite(hi) else rng.gauss(0, 1)
                        for lo, hi in ranges])
        else:
            scale = rng.choice((1e-3, 0.1, 0.5, 1.0, 3.0, 10.0, 1e3))
            out.append([rng.gauss(0.0, scale) for _ in range(n)])
    return out


def special_inputs(program: Program, rng: random.Random, max_inputs: int = 48, mixed: int = 64) -> list[list[float]]:
    """Special values (+-0, +-inf, NaN, huge, tiny, subnormal, clamp edges) in each used input."""
    n = program.num_inputs
    used = list(program.used_inputs)
    if len(used) > max_inputs:
        used = sorted(rng.sample(used, max_inputs))
    vecs = [[0.0] * n, [-0.0] * n, [math.nan] * n, [math.inf] * n, [-math.inf] * n]
    for i in used:
        for sv in SPECIAL_VALUES:
            base = [rng.gauss(0.0, 1.0) for _ in range(n)]
            base[i] = sv
            vecs.append(base)
    for _ in range(mixed):
        vecs.append([rng.choice(SPECIAL_VALUES) if rng.random() < 0.5 else rng.gauss(0.0, 1.0) for _ in range(n)])
    return vecs


def default_sequences(program: Program, seed: int, random_count: int = 500,
                      ranges: Sequence[tuple[float, float]] | None = None,
                      traces: Sequence[tuple[str, list[list[float]]]] = ()) -> list[tuple[str, list[list[float]]]]:
    rng = random.Random(seed)
    seqs = [("random", random_inputs(program, rng, random_count, ranges)), ("special", special_inputs(program, rng))]
    seqs.extend(traces)
    return seqs


# ---------------------------------------------------------------------------------------------
# closed loop
# ---------------------------------------------------------------------------------------------

@dataclass
class EpisodeRecord:
    observations: list[list[float]] = field(default_factory=list)
    outputs: list[list[float]] = field(default_factory=list)
    actions: list[list[float]] = field(default_factory=list)
    poses: list[list[float]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    ended: str = "steps"


def run_closed_loop(env_factory: Callable[[], Any], policy: Callable[[Sequence[float]], Sequence[float]],
                    reset: Callable[[], None], seed: int, steps: int) -> EpisodeRecord:
    """One episode: observation -> policy outputs -> clip to [-1, 1] (as toolkit's NetworkPolicy) -> step."""
    import numpy as np

    env = env_factory()
    rec = EpisodeRecord()
    try:
        random.seed(seed)
        np.random.seed(seed % 2**32)
        reset()
        obs, info = env.reset(seed=seed)
        for _ in range(steps):
            o = [float(x) for x in np.asarray(obs, dtype=np.float64).ravel()]
            out = [float(x) for x in policy(o)]
            action = np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0)
            obs, reward, terminated, truncated, info = env.step(action)
            rec.observations.append(o)
            rec.outputs.append(out)
            rec.actions.append([float(a) for a in action])
            pose = info.get("pose") if isinstance(info, dict) else None
            rec.poses.append([float(p) for p in pose] if pose is not None else [])
            rec.rewards.append(float(reward))
            if terminated or truncated:
                rec.ended = "terminated" if terminated else "truncated"
                break
    finally:
        close = getattr(env, "close", None)
        if close:
            close()
    return rec


def compare_episodes(ref: EpisodeRecord, got: EpisodeRecord, strict_nan: bool = False) -> tuple[int, str] | None:
    """(first differing step, what differs), or None when identical step for step."""
    for t in range(min(len(ref.actions), len(got.actions))):
        for what in ("observations", "outputs", "actions", "poses"):
            a, b = getattr(ref, what)[t], getattr(got, what)[t]
            if not compare_bits([bits(x) for x in a], [bits(x) for x in b], strict_nan)[0]:
                return t, what
        if not compare_bits([bits(ref.rewards[t])], [bits(got.rewards[t])], strict_nan)[0]:
            return t, "rewards"
    if len(ref.actions) != len(got.actions):
        return min(len(ref.actions), len(got.actions)), "episode length"
    return None


# ---------------------------------------------------------------------------------------------
# the whole verification, as `toolkit verify` runs it
# ---------------------------------------------------------------------------------------------

EXACTNESS_NOTES = (
    "Non-NaN values are compared bit for bit. Two NaNs compare equal unless --strict-nan: which NaN an "
    "operation on two NaNs returns depends on machine operand order, and CPython itself is not consistent "
    "about it (docs/compiler.md).",
    "Where neat-python raises (OverflowError from z ** 2 / z ** 3), nothing is compared for that input; the "
    "generated code returns +inf (square) or +-inf (cube) there.",
    "median over >= 64 links: a NaN among the inputs may be placed differently than CPython's timsort "
    "places it (exact for fewer than 64 links, and always exact without NaN).",
    "Generated code matches CPython 3.11's left-to-right sum(); CPython 3.12+ is refused as a reference.",
)


def _reference_episode(make_reference: Callable[[], NeatReference], env_factory: Callable[[], Any], seed: int,
                       steps: int) -> EpisodeRecord:
    ref = make_reference()
    raised: list[str] = []

    def policy(obs: Sequence[float]) -> list[float]:
        try:
            return ref.activate(obs)
        except (OverflowError, ZeroDivisionError, ValueError) as exc:
            raised.append(type(exc).__name__)
            raise _StopEpisode() from exc

    try:
        return run_closed_loop(env_factory, policy, ref.reset, seed, steps)
    except _StopEpisode:
        rec = EpisodeRecord(ended=f"neat-python raised {raised[-1]}")
        return rec


class _StopEpisode(Exception):
    pass


def run_verification(program: Program, make_reference: Callable[[], NeatReference], target: str, workdir: Path, *,
                     name: str = "controller", sources: dict[str, str] | None = None,
                     compilers: Sequence[str] = (), opt_levels: Sequence[str] = DEFAULT_OPT_LEVELS,
                     seed: int = 0, random_count: int = 500, ranges: Sequence[tuple[float, float]] | None = None,
                     env_factory: Callable[[], Any] | None = None, steps: int = 300, episode_seed: int | None = None,
                     episodes: int = 1, extra_flags: Sequence[str] = (),
                     strict_nan: bool = False, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Build `target`, run open loop (and closed loop when `env_factory` is given); return the report."""
    workdir = Path(workdir)
    report: dict[str, Any] = {"bit_identical": False, "target": target, "seed": seed, "targets": [],
                              "open_loop": {}, "closed_loop": None, "build_errors": [],
                              "exactness_notes": list(EXACTNESS_NOTES), "reference": program.reference,
                              "strict_nan": strict_nan}
    targets: list[Any] = []
    builds: dict[str, Build] = {}
    try:
        if target == "c":
            if not compilers:
                compilers = find_compilers()
            if not compilers:
                raise BuildError("no C compiler found (looked for gcc and clang)")
            for cc in compilers:
                for opt in opt_levels:
                    try:
                        b = build_c(program, workdir, cc, opt, name, sources, extra_flags=extra_flags)
                    except BuildError as exc:
                        report["build_errors"].append(str(exc))
                        log(f"build failed: {cc} {opt}")
                        continue
                    log(f"built {b.label()}: {b.version}")
                    t = CTarget(b, program.num_outputs)
                    builds[t.label()] = b
                    targets.append(t)
        elif target == "micropython":
            files = sources or render(program, "micropython", name)
            path = workdir / f"{name}.py"
            path.write_text(files[f"{name}.py"])
            targets.append(PyTarget(path))
        else:
            raise ValueError(f"unknown target {target!r}")

        traces: list[tuple[str, list[list[float]]]] = []
        ref_episodes: list[tuple[int, EpisodeRecord]] = []
        ep_seed = seed if episode_seed is None else episode_seed
        if env_factory is not None:
            for k in range(max(episodes, 1)):
                log(f"closed loop: reference episode (neat-python), seed {ep_seed + k}, up to {steps} steps")
                rec = _reference_episode(make_reference, env_factory, ep_seed + k, steps)
                ref_episodes.append((ep_seed + k, rec))
                if rec.observations:
                    traces.append((f"sim-trace-{ep_seed + k}", rec.observations))
        sequences = default_sequences(program, seed, random_count, ranges, traces)
        report["open_loop"] = {"sequences": {n: len(s) for n, s in sequences}}
        log("open loop: " + ", ".join(f"{len(s)} {n}" for n, s in sequences) + f" vectors on {len(targets)} build(s)")
        results = open_loop(program, make_reference, targets, sequences, strict_nan=strict_nan)
        seq_by_name = dict(sequences)
        all_ok = bool(targets) and not report["build_errors"]
        for tgt, res in zip(targets, results, strict=True):
            entry: dict[str, Any] = {**res.description, "open_loop": {
                "compared": res.compared, "neat_raised": res.raised, "mismatches": res.mismatch_count,
                "nan_payload_differences": res.nan_payload_differences}}
            if res.mismatches:
                all_ok = False
                first = res.mismatches[0]
                if isinstance(tgt, CTarget):
                    try:
                        tb = build_c(program, workdir, tgt.build.compiler,
                                     next(f for f in tgt.build.flags if f.startswith("-O")), name, trace=True,
                                     extra_flags=extra_flags)
                        first.first_node = first_differing_node(program, make_reference, tb,
                                                                seq_by_name[first.sequence], first.step)
                    except (BuildError, RuntimeError) as exc:
                        first.first_node = {"error": str(exc)}
                entry["open_loop"]["first_mismatches"] = [m.to_dict() for m in res.mismatches]
                log(first.describe())
            report["targets"].append(entry)

        if env_factory is not None and ref_episodes:
            cl: dict[str, Any] = {"episodes": [], "steps_requested": steps,
                                  "reference_steps": sum(len(r.actions) for _s, r in ref_episodes), "targets": []}
            for ep, ref_episode in ref_episodes:
                cl["episodes"].append({"seed": ep, "reference_steps": len(ref_episode.actions),
                                       "reference_ended": ref_episode.ended})
            for tgt, entry in zip(targets, report["targets"], strict=True):
                one: dict[str, Any] = {"target": tgt.label(), "steps": 0, "identical": True}
                for ep, ref_episode in ref_episodes:
                    log(f"closed loop: {tgt.label()}, seed {ep}")
                    rec = run_closed_loop(env_factory, tgt.activate, tgt.reset, ep, max(len(ref_episode.actions), 1))
                    one["steps"] += len(rec.actions)
                    diff = compare_episodes(ref_episode, rec, strict_nan)
                    if diff is None:
                        continue
                    all_ok = False
                    step, what = diff
                    one.update({"identical": False, "episode_seed": ep, "first_difference_step": step,
                                "differs_in": what})
                    if step < len(ref_episode.observations) and step < len(rec.observations):
                        one["inputs_hex"] = [hexbits(v) for v in rec.observations[step]]
                        one["neat_hex"] = [hexbits(v) for v in ref_episode.outputs[step]]
                        one["target_hex"] = [hexbits(v) for v in rec.outputs[step]]
                        if isinstance(tgt, CTarget) and what in ("outputs", "actions"):
                            try:
                                tb = build_c(program, workdir, tgt.build.compiler,
                                             next(f for f in tgt.build.flags if f.startswith("-O")), name,
                                             trace=True, extra_flags=extra_flags)
                                one["first_differing_node"] = first_differing_node(
                                    program, make_reference, tb, rec.observations, step)
                            except (BuildError, RuntimeError) as exc:
                                one["first_differing_node"] = {"error": str(exc)}
                    log(f"MISMATCH (closed loop) on {tgt.label()}: episode seed {ep}, step {step}, {what} differ\n"
                        f"  inputs: {' '.join(one.get('inputs_hex', [])[:64])}\n"
                        f"  neat:   {' '.join(one.get('neat_hex', []))}\n"
                        f"  target: {' '.join(one.get('target_hex', []))}\n"
                        f"  first differing node: {one.get('first_differing_node')}")
                    break
                entry["closed_loop"] = one
                cl["targets"].append(one)
            report["closed_loop"] = cl
        report["bit_identical"] = all_ok
        report["steps"] = sum(len(r.actions) for _s, r in ref_episodes)
        return report
    finally:
        for t in targets:
            t.close()
