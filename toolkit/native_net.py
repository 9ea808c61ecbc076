"""Exact native evaluation of neat-python networks: one C interpreter, per-genome arrays, ctypes.

What it is: a generic interpreter of neat-python 2.0.0's ``FeedForwardNetwork`` and
``RecurrentNetwork`` (two-buffer update included), compiled ONCE into a shared library and fed each
genome as arrays: node evaluation order, bias, response, activation and aggregation ids, link
sources and weights in neat's own link order, output slots. It computes, bit for bit, what
neat-python's ``activate`` computes under CPython 3.11 with the same glibc: at 730 inputs ~40x faster
per call for one genome, 66-106x for a lockstep population (docs/performance.md, section 3).

* ``NativeNetwork`` -- one genome; ``activate(list) -> list`` and ``reset()``, a drop-in for neat's
  network (``toolkit.evaluators.NetworkPolicy`` uses it by default).
* ``NativePopulation`` -- N genomes in lockstep: one observation row each -> N output rows in ONE C
  call (numpy in, numpy out), for batched population evaluation.
* ``make_network(genome, config)`` / ``native_network(net)`` -- the native network where possible,
  neat-python's own network otherwise (never wrong, just slower).

Where the arithmetic comes from (one source of truth): the exactness questions were already solved
in C for the genome compiler (docs/compiler.md): neat's clamps with Python's ``max``/``min``
semantics, CPython's ``float_pow`` special cases for ``z ** 2`` / ``z ** 3``, libm through volatile
function pointers so gcc cannot fold calls with its own correctly rounded constants, CPython 3.11's
``list.sort`` path for the median. Those functions live in ``firmware_templates/controller.c.j2``.
This module renders that template with ``codegen.render`` for a synthetic program that uses every
built-in activation and the median, and the interpreter (``firmware_templates/native_net.c.j2``)
``#include``s the rendered file and dispatches to its ``<prefix>_act_<name>`` functions through a
switch rendered from ``codegen.functions.ACTIVATIONS``. Only the aggregation *loops* are written
in the interpreter template (the loop form of the compiler's unrolled ``aggregate`` macro; the
tests compare every aggregation against neat-python).

Why here (``toolkit/``) and not in ``codegen/``: data flows sim -> toolkit -> codegen; evaluation of
genomes during evolution is toolkit's job (``toolkit.evaluators``), and ``codegen`` must not learn
about episodes or populations. ``toolkit`` already depends on ``codegen``; importing its function
table and renderer keeps the dependency direction. The template sits with the other Jinja2 C
templates under ``firmware_templates/`` so it is rendered by the same StrictUndefined environment
(``codegen.templating``) and shipped as package data like them.

Exactness (tested in tests/perf/test_perf_native_net.py against neat-python over the codegen zoo,
neat-python's reference genomes, an evolved 730-input population, NaN/inf inputs, recurrent
genomes, and whole episodes):

* neat's order is taken from neat's own ``create()`` (``net.node_evals``), not re-derived. The
  feed-forward values table persists between calls exactly like neat's ``self.values`` dict (a
  node that reads a value neat has not computed yet reads the stale one, as in neat).
* NaN: results are NaN exactly where neat's are; a NaN's sign/payload may differ (docs/compiler.md,
  limit 2 -- CPython itself is not consistent there).
* Where neat raises ``OverflowError`` (``z ** 2``/``z ** 3`` of a huge finite z) this raises
  ``OverflowError`` too, after the same partial update of the network state.
* Falls back to neat-python's own network for: a non-built-in activation/aggregation function, a
  median over 64+ links (CPython's timsort merges runs there; limit 3), a weight/bias/response
  that is not a Python float, a feed-forward node that reads a key neat's values table does not
  have yet (neat raises KeyError), network classes other than neat's own two, and any interpreter
  other than CPython 3.11 (its ``sum`` is not 3.11's).

Build: on first use into ``${XDG_CACHE_HOME:-~/.cache}/rover-toolkit/native/`` by the toolkit's one
builder, ``sim.native.build.build_shared``: file name keyed by a hash of the rendered sources, the
compiler (resolved path, size, mtime) and the flags; compiled in a private folder then
``os.replace``d, so parallel pytest-xdist workers and pool workers are safe.
Flags: ``-std=c99 -O2 -ffp-contract=off -fno-fast-math`` (docs/compiler.md). Compiler: ``$CC`` or
the first of gcc, cc, clang. No compiler (or a failed build): neat-python's networks, with one
``RuntimeWarning`` per process. ``ROVER_NATIVE=0`` (every native path of the toolkit, the LIDAR
kernel of ``sim.native`` included) or ``ROVER_NATIVE_NET=0`` (network evaluation only) forces
neat-python's path.
"""

from __future__ import annotations

import ctypes
import errno
import os
import struct
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import neat
import numpy as np

from sim.native import build as native_build

ABI = 1
PREFIX = "rvn"  # the name the compiler's controller template is rendered under
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra")
LDFLAGS = ("-lm",)
MEDIAN_MAX = 64  # median over this many links or more: neat's timsort merges runs (fallback)
ENV_SWITCH = "ROVER_NATIVE"  # =0: every native path of the toolkit off (this one and sim/native's kernels)
ENV_SWITCH_NET = "ROVER_NATIVE_NET"  # =0: only this network evaluator off (comparisons, bench_generation)

_HDR_FIELDS = ("n_in", "n_slots", "node0", "n_nodes", "out0", "n_out", "value0", "recurrent", "row", "active")
_NODE_FIELDS = ("dst", "act", "agg", "n_links", "pair")
_H = {f: i for i, f in enumerate(_HDR_FIELDS)}
HEADER_COLUMNS: dict[str, int] = dict(_H)  # a genome's header row: column of each field (row, active, ...)
_N = {f: i for i, f in enumerate(_NODE_FIELDS)}
# Aggregation loops the interpreter template implements (by neat-python built-in name).
_AGGREGATION_LOOPS = frozenset({"sum", "mean", "median", "product", "max", "min", "maxabs"})
# Activations whose neat definition is `z ** k` with an unclamped z: CPython raises OverflowError.
_RAISES_ON_OVERFLOW = frozenset({"square", "cube"})
STATUS_OK, STATUS_OVERFLOW, STATUS_BAD = 0, 1, 2


class NativeUnavailable(RuntimeError):
    """The native library cannot be built or loaded here (no compiler, build error, interpreter)."""


def enabled() -> bool:
    """False when ``ROVER_NATIVE=0`` or ``ROVER_NATIVE_NET=0`` (or ``false``/``no``/``off``) forces
    neat-python's own networks. ``ROVER_NATIVE`` is shared with ``sim.native`` (LIDAR kernel);
    ``ROVER_NATIVE_NET`` turns off only network evaluation."""
    return all(os.environ.get(name, "1").strip().lower() not in ("0", "false", "no", "off")
               for name in (ENV_SWITCH, ENV_SWITCH_NET))


# ---- the table of functions: ids shared by Python and C ------------------------------------------

def _tables() -> tuple[list[str], list[str]]:
    from codegen.functions import ACTIVATIONS, AGGREGATIONS

    return sorted(ACTIVATIONS), sorted(set(AGGREGATIONS) & _AGGREGATION_LOOPS)


def _compiler_functions_source() -> tuple[dict[str, str], list[str]]:
    """The genome compiler's controller rendered for a program using every built-in activation.

    Returns ({file name: text}, activations whose function the rendered C really defines).
    """
    from codegen.ir import Link, Node, Program, Ref, reference_interpreter
    from codegen.render import render

    acts, aggs = _tables()
    inputs = [-1, -2, -3]
    links = tuple(Link(Ref("input", k, i), 1.0) for i, k in enumerate(inputs))
    nodes = [Node(i, act, "median" if i == 0 else aggs[i % len(aggs)], 0.0, 1.0, links) for i, act in enumerate(acts)]
    program = Program(recurrent=False, input_keys=inputs, output_keys=[n.key for n in nodes], nodes=nodes,
                      outputs=[Ref("node", n.key, i) for i, n in enumerate(nodes)], used_inputs=[0, 1, 2],
                      reference=reference_interpreter())
    files = render(program, "c", PREFIX)
    c_text = files[f"{PREFIX}.c"]
    defined = [a for a in acts if f"static double {PREFIX}_act_{a}(double z)" in c_text]
    if f"{PREFIX}_median(double *v, int n)" not in c_text:
        raise NativeUnavailable("the compiler template no longer renders the median function")
    return files, defined


def _sources() -> tuple[dict[str, str], list[str], list[str]]:
    """All C sources of the library, plus the activation and aggregation id tables."""
    from codegen.templating import render

    files, acts = _compiler_functions_source()
    _, aggs = _tables()
    files["native_net.c"] = render("native_net.c.j2", prefix=PREFIX, abi=ABI, hdr_fields=_HDR_FIELDS,
                                   node_fields=_NODE_FIELDS, activations=acts, aggregations=aggs,
                                   raises_on_overflow=sorted(_RAISES_ON_OVERFLOW), median_max=MEDIAN_MAX)
    return files, acts, aggs


# ---- build and load --------------------------------------------------------------------------

_find_compiler = native_build.compiler_command  # module-level so tests can take the compiler away


class _Library:
    """The loaded shared library and the id tables it was built with."""

    def __init__(self, path: Path, activations: list[str], aggregations: list[str]) -> None:
        self.path = path
        self.dll = ctypes.CDLL(str(path))
        self.dll.rn_abi.restype = ctypes.c_int64
        self.dll.rn_abi.argtypes = []
        if self.dll.rn_abi() != ABI:
            raise NativeUnavailable(f"{path}: ABI {self.dll.rn_abi()} != {ABI}")
        self.run = self.dll.rn_run
        self.run.restype = ctypes.c_int64
        self.run.argtypes = [ctypes.c_void_p]
        self.act_id = {a: i for i, a in enumerate(activations)}
        self.agg_id = {a: i for i, a in enumerate(aggregations)}


def build_library(directory: Path | None = None) -> _Library:
    """Render, compile (if not cached) and load the library; `NativeUnavailable` if impossible."""
    from codegen.ir import UnsupportedInterpreter

    try:
        files, acts, aggs = _sources()
    except UnsupportedInterpreter as exc:
        raise NativeUnavailable(str(exc)) from None
    cc = _find_compiler()
    if cc is None:
        raise NativeUnavailable("no C compiler found (set CC, or install gcc)")
    try:
        return native_build.build_shared(
            "rover_native", files, "native_net.c", CFLAGS, cc, lambda path: _Library(path, acts, aggs),
            libs=LDFLAGS, extra_key=[f"abi {ABI}"], directories=None if directory is None else [Path(directory)])
    except RuntimeError as exc:  # BuildError included; NativeUnavailable (a foreign ABI) passes through
        if isinstance(exc, NativeUnavailable):
            raise
        raise NativeUnavailable(f"cannot build or load the library: {exc}") from None


_LOCK = threading.Lock()
_STATE: dict[str, Any] = {}


def library() -> _Library | None:
    """The process's library (built on first use), or None (one `RuntimeWarning` per process)."""
    lib = _STATE.get("lib")
    if lib is not None or "error" in _STATE:
        return lib
    with _LOCK:
        if "lib" not in _STATE and "error" not in _STATE:
            try:
                _STATE["lib"] = build_library()
            except NativeUnavailable as exc:
                _STATE["error"] = str(exc)
                warnings.warn(f"native network evaluation unavailable, using neat-python's networks: {exc}",
                              RuntimeWarning, stacklevel=3)
    return _STATE.get("lib")


def unavailable_reason() -> str | None:
    """Why `library()` returned None (after it was called), else None."""
    return _STATE.get("error")


# ---- translating neat's network into arrays ---------------------------------------------------

class Unsupported(ValueError):
    """This network cannot be interpreted exactly; neat-python's own network is used for it."""


SCHEDULE_MAX_NODES = 512  # larger genomes keep neat's order (the greedy scheduler is quadratic)


def _schedule(n: int, pairable: list[bool], preds: list[set[int]] | None,
              neighbours: list[bool]) -> list[tuple[int, ...]]:
    """Evaluation steps: single nodes or pairs of independent sums, in a valid order.

    `preds[k]`: the positions node k must follow; None keeps neat's order and pairs only
    neighbours k, k + 1 with `neighbours[k]` (k + 1 does not read k). Greedy: two ready pairable
    nodes make a pair; otherwise a ready non-pairable node goes first (it may make more sums
    ready); else the lone ready sum.
    """
    steps: list[tuple[int, ...]] = []
    if preds is None:
        k = 0
        while k < n:
            if k + 1 < n and pairable[k] and pairable[k + 1] and neighbours[k]:
                steps.append((k, k + 1))
                k += 2
            else:
                steps.append((k,))
                k += 1
        return steps
    remaining = list(range(n))
    done: set[int] = set()
    while remaining:
        ready = [k for k in remaining if preds[k] <= done]
        sums = [k for k in ready if pairable[k]]
        if len(sums) >= 2:
            step: tuple[int, ...] = (sums[0], sums[1])
        else:
            others = [k for k in ready if not pairable[k]]
            step = (others[0],) if others else (sums[0],)
        steps.append(step)
        for k in step:
            remaining.remove(k)
            done.add(k)
    return steps


class _Plan:
    """One genome's arrays, built from neat's own `node_evals` (neat's node order and link order).

    Node order: where no node can raise and no feed-forward node reads a value neat computes only
    later in the activation (a stale read), every topological order computes the same bits, so the
    nodes are re-ordered to put independent sums next to each other (`_schedule`); each node's links
    keep neat's order. Otherwise neat's order is kept exactly and only neighbours are paired.
    """

    __slots__ = ("recurrent", "n_in", "n_out", "n_slots", "node_i", "node_d", "link_src", "link_w",
                 "out_slot", "n_links", "n_pairs")

    def __init__(self, net: Any, lib: _Library) -> None:
        from codegen.functions import activation_name, aggregation_name

        if type(net) is neat.nn.FeedForwardNetwork:
            self.recurrent = recurrent = False
        elif type(net) is neat.nn.RecurrentNetwork:
            self.recurrent = recurrent = True
        else:
            raise Unsupported(f"{type(net).__name__} is not one of neat-python's own network classes")
        inputs, outputs = list(net.input_nodes), list(net.output_nodes)
        n_in = len(inputs)
        # Link sources: input i is slot i - n_in (< 0: C reads it from the observation row); every
        # other key neat's values table(s) can hold gets a node slot 0, 1, ... in first-seen order.
        slot = {k: i - n_in for i, k in enumerate(inputs)}
        if len(slot) != n_in:
            raise Unsupported("repeated input keys")

        def add(key: int) -> None:
            if key not in slot:
                slot[key] = len(slot) - n_in

        for k in outputs:
            add(k)
        evals = list(net.node_evals)
        if recurrent:
            for node, *_rest, links in evals:
                add(node)
                for i, _w in links:
                    add(i)
        known = set(slot)  # keys neat's values table(s) hold before the first activation
        input_set = set(inputs)
        position: dict[int, int] = {}
        names: list[tuple[str, str]] = []
        stale = False
        preds: list[set[int]] = []
        sources: list[list[int]] = []
        node_weights: list[list[float]] = []
        for k, (node, act, agg, bias, response, links) in enumerate(evals):
            try:
                act_name, agg_name = activation_name(act), aggregation_name(agg)
            except ValueError as exc:
                raise Unsupported(str(exc)) from None
            if act_name not in lib.act_id or agg_name not in lib.agg_id:
                raise Unsupported(f"{act_name}/{agg_name} has no native implementation")
            if agg_name == "median" and len(links) >= MEDIAN_MAX:
                raise Unsupported(f"median over {len(links)} links (>= {MEDIAN_MAX}: CPython's timsort merges runs)")
            if type(bias) is not float or type(response) is not float:
                raise Unsupported(f"node {node}: bias/response are not Python floats")
            if node in position or node in input_set:
                raise Unsupported(f"node {node} is evaluated twice or is an input")
            srcs = [i for i, _w in links]
            weights = [w for _i, w in links]
            if not set(map(type, weights)) <= {float}:
                raise Unsupported(f"node {node}: a weight is not a Python float")
            sources.append(srcs)
            node_weights.append(weights)
            mine: set[int] = set()
            if not recurrent:
                if not known.issuperset(srcs):
                    raise Unsupported(f"node {node} reads {set(srcs) - known}, which neat's values table "
                                      "lacks (KeyError)")
                mine = {position[i] for i in srcs if i in position}
            position[node] = k
            known.add(node)
            add(node)
            names.append((act_name, agg_name))
            preds.append(mine)
        n = len(evals)
        neighbours = [True] * n
        if not recurrent:
            keys = [e[0] for e in evals]
            later: set[int] = set()
            for k in range(n - 1, -1, -1):
                # a stale read: a value neat computes later in this activation (the previous one's)
                later.add(keys[k])
                stale = stale or not later.isdisjoint(sources[k])
                if k > 0:
                    neighbours[k - 1] = keys[k - 1] not in sources[k]
        pairable = [agg in ("sum", "mean") and len(e[5]) >= 2 for (_act, agg), e in zip(names, evals, strict=True)]
        raising = any(act in _RAISES_ON_OVERFLOW for act, _agg in names)
        reorder = not raising and not stale and n <= SCHEDULE_MAX_NODES
        if reorder:
            steps = _schedule(n, pairable, preds if not recurrent else [set() for _ in range(n)], neighbours)
        else:
            steps = _schedule(n, pairable, None, neighbours)
        order = [k for step in steps for k in step]
        n_links = sum(len(e[5]) for e in evals)
        node_i = np.zeros((n, len(_NODE_FIELDS)), dtype=np.int32)
        node_d = np.zeros((n, 2), dtype=np.float64)
        link_src = np.zeros(n_links, dtype=np.int32)
        link_w = np.zeros(n_links, dtype=np.float64)
        pos = 0
        for row, k in enumerate(order):
            node, _act, _agg, bias, response, links = evals[k]
            if links:
                link_src[pos:pos + len(links)] = [slot[i] for i in sources[k]]
                link_w[pos:pos + len(links)] = node_weights[k]
            pos += len(links)
            node_i[row, _N["dst"]] = slot[node]
            node_i[row, _N["act"]] = lib.act_id[names[k][0]]
            node_i[row, _N["agg"]] = lib.agg_id[names[k][1]]
            node_i[row, _N["n_links"]] = len(links)
            node_d[row] = (bias, response)
        row = 0
        self.n_pairs = 0
        for step in steps:
            if len(step) == 2:
                node_i[row, _N["pair"]] = 1
                self.n_pairs += 1
            row += len(step)
        self.n_in, self.n_out, self.n_slots = n_in, len(outputs), len(slot) - n_in
        self.node_i, self.node_d, self.link_src, self.link_w = node_i, node_d, link_src, link_w
        self.out_slot = np.array([slot[k] for k in outputs], dtype=np.int32)
        self.n_links = n_links


class _CPop(ctypes.Structure):
    _fields_ = [("n_genomes", ctypes.c_int64), ("hdr", ctypes.c_void_p), ("node_i", ctypes.c_void_p),
                ("node_link0", ctypes.c_void_p), ("node_d", ctypes.c_void_p), ("link_src", ctypes.c_void_p),
                ("link_w", ctypes.c_void_p), ("out_slot", ctypes.c_void_p), ("values", ctypes.c_void_p),
                ("status", ctypes.c_void_p), ("obs", ctypes.c_void_p), ("obs_stride", ctypes.c_int64),
                ("out", ctypes.c_void_p), ("out_stride", ctypes.c_int64)]


class _Packed:
    """Several plans concatenated into the arrays `rn_run` reads; rows[g] is plan g's obs/out row."""

    def __init__(self, plans: Sequence[_Plan], rows: Sequence[int]) -> None:
        n = len(plans)
        self.hdr = np.zeros((max(n, 1), len(_HDR_FIELDS)), dtype=np.int64)
        node0 = link0 = out0 = value0 = 0
        for g, (p, row) in enumerate(zip(plans, rows, strict=True)):
            h = self.hdr[g]
            h[_H["n_in"]], h[_H["n_slots"]], h[_H["n_out"]] = p.n_in, p.n_slots, p.n_out
            h[_H["node0"]], h[_H["n_nodes"]], h[_H["out0"]], h[_H["value0"]] = node0, len(p.node_i), out0, value0
            h[_H["recurrent"]], h[_H["row"]], h[_H["active"]] = int(p.recurrent), row, 0
            node0 += len(p.node_i)
            out0 += p.n_out
            value0 += p.n_slots * (2 if p.recurrent else 1)
            link0 += p.n_links

        def cat(parts: list[np.ndarray], dtype: Any, width: int | None = None) -> np.ndarray:
            shape = (0, width) if width else (0,)
            arr = np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)
            return np.ascontiguousarray(arr if arr.size else np.zeros(max(1, arr.size), dtype=dtype), dtype=dtype)

        self.node_i = cat([p.node_i for p in plans], np.int32, len(_NODE_FIELDS))
        self.node_d = cat([p.node_d for p in plans], np.float64, 2)
        counts = np.concatenate([p.node_i[:, _N["n_links"]] for p in plans]) if plans else np.zeros(0)
        self.node_link0 = np.zeros(max(1, len(counts)), dtype=np.int64)
        if len(counts):
            self.node_link0[1:len(counts)] = np.cumsum(counts.astype(np.int64))[:-1]
        self.link_src = cat([p.link_src for p in plans], np.int32)
        self.link_w = cat([p.link_w for p in plans], np.float64)
        self.out_slot = cat([p.out_slot for p in plans], np.int32)
        self.values = np.zeros(max(1, value0), dtype=np.float64)
        self.status = np.zeros(max(1, n), dtype=np.int32)
        self.c = _CPop(n, self.hdr.ctypes.data, self.node_i.ctypes.data, self.node_link0.ctypes.data,
                       self.node_d.ctypes.data, self.link_src.ctypes.data, self.link_w.ctypes.data,
                       self.out_slot.ctypes.data, self.values.ctypes.data, self.status.ctypes.data, 0, 0, 0, 0)
        self.ref = ctypes.byref(self.c)
        self.ptr = ctypes.addressof(self.c)

    def reset(self, which: Sequence[int] | None = None) -> None:
        """Fresh-network state (all values 0.0, buffer 0 active) for all or some of the plans."""
        if which is None:
            self.values[:] = 0.0
            self.hdr[:, _H["active"]] = 0
            return
        for g in which:
            h = self.hdr[g]
            n = int(h[_H["n_slots"]]) * (2 if h[_H["recurrent"]] else 1)
            self.values[int(h[_H["value0"]]):int(h[_H["value0"]]) + n] = 0.0
            h[_H["active"]] = 0


def _overflow() -> OverflowError:
    # What CPython's float_pow raises (PyErr_SetFromErrno with ERANGE).
    return OverflowError(errno.ERANGE, os.strerror(errno.ERANGE))


def _plan(net: Any) -> tuple[_Library, _Plan]:
    lib = library()
    if lib is None:
        raise Unsupported(unavailable_reason() or "native library unavailable")
    return lib, _Plan(net, lib)


# ---- the public objects --------------------------------------------------------------------------

class NativeNetwork:
    """One genome's network, computing what `reference` (neat's network) computes, natively.

    `activate(inputs)` takes any sequence of numbers (a list, an ndarray) and returns a list of
    floats like neat's; `activate_array(obs)` returns an ndarray (no list round trip). `reset()`
    restores a fresh network's state (neat's `RecurrentNetwork.reset`; for feed-forward networks,
    which neat gives no reset, the state of a newly created network). The native state is its own:
    `reference` is not advanced by these calls.
    """

    def __init__(self, net: Any) -> None:
        lib, plan = _plan(net)
        self.reference = net
        self.recurrent = plan.recurrent
        self.input_nodes, self.output_nodes = list(net.input_nodes), list(net.output_nodes)
        self._n_in, self._n_out = plan.n_in, plan.n_out
        self._packed = _Packed([plan], [0])
        self._in = np.zeros(max(1, plan.n_in), dtype=np.float64)
        self._in_view = self._in[: plan.n_in]
        self._pack = struct.Struct(f"@{plan.n_in}d").pack_into
        self._out = np.zeros(max(1, plan.n_out), dtype=np.float64)
        c = self._packed.c
        c.obs, c.obs_stride = self._in.ctypes.data, 0
        c.out, c.out_stride = self._out.ctypes.data, 0
        self._run = lib.run
        self._ptr = self._packed.ptr

    @classmethod
    def create(cls, genome: Any, config: Any) -> NativeNetwork:
        """Like neat's `create`: the network kind follows `config.genome_config.feed_forward`."""
        from toolkit.bundle import make_network as neat_network

        return cls(neat_network(genome, config))

    def _call(self, inputs: Any) -> None:
        if len(inputs) != self._n_in:
            raise RuntimeError(f"Expected {self._n_in:n} inputs, got {len(inputs):n}")
        if isinstance(inputs, np.ndarray):
            np.copyto(self._in_view, inputs)  # float64 (or safely cast) values, no list round trip
        else:
            self._pack(self._in, 0, *inputs)  # struct 'd': PyFloat_AsDouble, as float * float does
        if self._run(self._ptr):
            if int(self._packed.status[0]) == STATUS_OVERFLOW:
                raise _overflow()
            raise RuntimeError("native network: invalid program (this is a bug)")

    def activate(self, inputs: Sequence[float]) -> list[float]:
        self._call(inputs)
        return self._out[: self._n_out].tolist()

    def activate_array(self, obs: Any) -> np.ndarray:
        """`activate` for an array-like observation, returning a new float64 ndarray."""
        self._call(obs)
        return self._out[: self._n_out].copy()

    def reset(self) -> None:
        self._packed.reset()


def native_network(net: Any) -> Any:
    """A `NativeNetwork` computing what neat's `net` computes, or `net` itself where that is not
    possible (unsupported function, no compiler, ``ROVER_NATIVE=0``)."""
    if not enabled():
        return net
    try:
        return NativeNetwork(net)
    except Unsupported:
        return net


def make_network(genome: Any, config: Any, native: bool = True) -> Any:
    """neat-python's network for `genome`, evaluated natively when `native` and possible."""
    from toolkit.bundle import make_network as neat_network

    net = neat_network(genome, config)
    return native_network(net) if native else net


class NativePopulation:
    """N networks stepped in lockstep: `activate(obs)` maps (N, num_inputs) -> (N, num_outputs) in one
    C call; row g equals ``nets[g].activate(obs[g])`` bit for bit (each network keeps its own state).

    Built from neat networks (`from_genomes` builds them). Networks the interpreter cannot run
    exactly are evaluated with their own neat network after the C call (`fallback` lists them).
    With `strict` (default) an OverflowError of any genome (where neat raises) is raised after
    all rows are computed; otherwise `raised[g]` marks those rows (left NaN).
    """

    def __init__(self, nets: Sequence[Any], strict: bool = True) -> None:
        self.nets = list(nets)
        if not self.nets:
            raise ValueError("empty population")
        self.num_inputs = len(self.nets[0].input_nodes)
        self.num_outputs = len(self.nets[0].output_nodes)
        for net in self.nets:
            if len(net.input_nodes) != self.num_inputs or len(net.output_nodes) != self.num_outputs:
                raise ValueError("all networks of a population need the same numbers of inputs and outputs")
        self.strict = strict
        plans: list[_Plan] = []
        rows: list[int] = []
        self.fallback: list[int] = []
        self.fallback_reasons: dict[int, str] = {}
        lib = library() if enabled() else None
        for g, net in enumerate(self.nets):
            if lib is None:
                self.fallback.append(g)
                self.fallback_reasons[g] = unavailable_reason() or f"{ENV_SWITCH}=0 or {ENV_SWITCH_NET}=0"
                continue
            try:
                plans.append(_Plan(net, lib))
                rows.append(g)
            except Unsupported as exc:
                self.fallback.append(g)
                self.fallback_reasons[g] = str(exc)
        self._rows = np.array(rows, dtype=np.int64)
        self._packed = _Packed(plans, rows) if plans else None
        self._run = lib.run if lib is not None else None
        self.raised = np.zeros(len(self.nets), dtype=bool)
        # fallback networks keep neat's state; reset() rebuilds recurrent ones' state with neat's reset

    @classmethod
    def from_genomes(cls, genomes: Sequence[Any], config: Any, strict: bool = True) -> NativePopulation:
        from toolkit.bundle import make_network as neat_network

        return cls([neat_network(g, config) for g in genomes], strict=strict)

    @property
    def native_count(self) -> int:
        return len(self.nets) - len(self.fallback)

    def activate(self, obs: Any, out: np.ndarray | None = None) -> np.ndarray:
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        n = len(self.nets)
        if obs.shape != (n, self.num_inputs):
            raise ValueError(f"obs must have shape ({n}, {self.num_inputs}), got {obs.shape}")
        if out is None:
            out = np.empty((n, self.num_outputs), dtype=np.float64)
        elif out.shape != (n, self.num_outputs) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous float64 array of shape (N, num_outputs)")
        self.raised[:] = False
        if self._packed is not None:
            c = self._packed.c
            c.obs, c.obs_stride = obs.ctypes.data, self.num_inputs
            c.out, c.out_stride = out.ctypes.data, self.num_outputs
            if self._run(self._packed.ptr):
                bad = np.nonzero(self._packed.status[: len(self._rows)])[0]
                if np.any(self._packed.status[bad] == STATUS_BAD):
                    raise RuntimeError("native network: invalid program (this is a bug)")
                self.raised[self._rows[bad]] = True
                out[self._rows[bad]] = np.nan
        if self.fallback:
            rows = obs[self.fallback].tolist()
            for g, row in zip(self.fallback, rows, strict=True):
                try:
                    out[g] = self.nets[g].activate(row)
                except OverflowError:
                    self.raised[g] = True
                    out[g] = np.nan
        if self.strict and self.raised.any():
            raise OverflowError(errno.ERANGE, f"{os.strerror(errno.ERANGE)} (genomes "
                                f"{np.nonzero(self.raised)[0].tolist()})")
        return out

    @property
    def native_genomes(self) -> list[int]:
        """Indices into `nets` that the C interpreter runs, in the order of `headers` rows."""
        return self._rows.tolist()

    @property
    def headers(self) -> np.ndarray | None:
        """The per-genome header rows the C call reads (one per `native_genomes` entry; None if none).

        Writable: a recurrent network's double buffer flips its ``active`` column at each call.
        """
        return None if self._packed is None else self._packed.hdr

    def run_headers(self, hdr: np.ndarray, obs: np.ndarray, out: np.ndarray) -> np.ndarray | None:
        """One C call over the header rows `hdr` instead of the whole population.

        `hdr` holds copies of some `headers` rows whose ``row`` column names the obs/out row each
        reads and writes (a subset evaluated in lockstep, `toolkit.lockstep`). Returns None, or the
        per-row status (nonzero where a genome failed) when any failed. The population's own
        headers are left as they were.
        """
        if self._packed is None:
            raise ValueError("no genome of this population runs natively")
        # the C code trusts every offset it is given: check what a caller controls before the call
        if hdr.dtype != np.int64 or hdr.ndim != 2 or hdr.shape[1] != len(_HDR_FIELDS) or not hdr.flags.c_contiguous:
            raise ValueError(f"hdr must be a C-contiguous int64 array of shape (n, {len(_HDR_FIELDS)})")
        if len(hdr) > len(self._rows):
            raise ValueError(f"hdr has {len(hdr)} rows, the population runs {len(self._rows)} genomes natively")
        for arr, width, what in ((obs, self.num_inputs, "obs"), (out, self.num_outputs, "out")):
            if arr.dtype != np.float64 or arr.ndim != 2 or arr.shape[1] != width or not arr.flags.c_contiguous:
                raise ValueError(f"{what} must be a C-contiguous float64 array of shape (m, {width})")
        rows = hdr[:, _H["row"]]
        if len(hdr) and (rows.min() < 0 or rows.max() >= min(len(obs), len(out))):
            raise ValueError(f"hdr rows must index obs/out rows (0..{min(len(obs), len(out)) - 1})")
        c = self._packed.c
        saved = (c.hdr, c.n_genomes)
        c.hdr, c.n_genomes = hdr.ctypes.data, len(hdr)
        c.obs, c.obs_stride = obs.ctypes.data, self.num_inputs
        c.out, c.out_stride = out.ctypes.data, self.num_outputs
        try:
            failed = self._run(self._packed.ptr)
        finally:
            c.hdr, c.n_genomes = saved
        return self._packed.status[: len(hdr)].copy() if failed else None

    def reset(self, which: Sequence[int] | None = None) -> None:
        """Fresh state for all networks or for the genome indices in `which` (episodes ending apart)."""
        targets = range(len(self.nets)) if which is None else [int(g) for g in which]
        if self._packed is not None:
            pos = {int(g): i for i, g in enumerate(self._rows.tolist())}
            if which is None:
                self._packed.reset()
            else:
                self._packed.reset([pos[g] for g in targets if g in pos])
        fb = set(self.fallback)
        for g in targets:
            if g in fb and hasattr(self.nets[g], "reset"):
                self.nets[g].reset()


def supported(net: Any) -> str | None:
    """None if `net` runs natively here, else the reason it falls back to neat-python."""
    if not enabled():
        return f"{ENV_SWITCH}=0 or {ENV_SWITCH_NET}=0"
    try:
        _plan(net)
    except Unsupported as exc:
        return str(exc)
    return None


__all__ = ["HEADER_COLUMNS", "NativeNetwork", "NativePopulation", "NativeUnavailable", "Unsupported", "build_library",
           "enabled", "library", "make_network", "native_network", "supported", "unavailable_reason"]
