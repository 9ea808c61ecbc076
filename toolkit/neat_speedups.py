"""Exact, opt-in speed-ups for neat-python 2.0.0's per-generation bookkeeping at wide input layers.

Why this exists: with 730 inputs, 2 outputs and ``initial_connection = full_direct`` every genome
carries ~1460 connection genes, and neat-python spends seconds per generation *before any fitness
evaluation*. Profiling neat-python 2.0.0 (see docs/performance.md) shows where:

* ``DefaultGenome.configure_crossover`` calls ``creates_cycle(list(self.connections), key)`` once per
  inherited gene of a feed-forward genome. That rebuilds a list of all genes so far and scans it, so a
  child costs O(genes^2): ~88% of the bookkeeping time (not the distance, as first assumed).
* Per-gene ``mutate`` / ``crossover`` / ``copy`` go through generic attribute machinery
  (``getattr``/``setattr`` by name, one method call per attribute per gene, pure-Python ``gauss``).
* ~150k new gene objects per generation make the cyclic GC scan the whole heap repeatedly.
* ``DefaultGenome.distance`` makes one Python method call per homologous gene.

Every replacement here computes *exactly* what neat-python computes, with the same random-number
calls in the same order, so a seeded run gives the same offspring, the same species and bit-identical
distances (tests/perf/ checks this against the unpatched library, including pickled bytes):

* crossover: ``creates_cycle(connections, (i, o))`` is true iff ``i == o`` or ``i`` is reachable from
  ``o`` over the connections present so far (its fix-point loop computes exactly that reachability,
  whatever the order). We track which nodes have outgoing connections and build a successor map only
  when a query can leave ``o``, instead of rescanning a list; the connection-gene crossover/copy is
  inlined (same ``random()`` calls: one per attribute, then the 75% disable draw only when a parent
  gene is disabled); inside ``reproduce`` each parent's ``{innovation: gene}`` map is built once.
* mutate: the structural part is neat's code verbatim; the per-connection attribute mutation is
  inlined with the same comparisons, the same ``random()`` draws (CPython 3.11's ``Random.gauss``
  body inlined on the very same instance) and the same clamp.
* reproduce runs with the cyclic GC paused (``install(pause_gc=False)`` to keep it running).
* distance: node terms are neat's own per-gene method calls (there are few nodes). Connection terms
  are vectorised: per-gene ``abs(w1 - w2)``, ``+ 1.0`` where ``enabled`` differs (``x + 0.0 == x`` for
  the non-negative ``x`` that ``abs`` returns, so adding the 0/1 mask is exact), ``* coefficient``,
  then summed with ``numpy.cumsum``, which adds strictly left to right -- the same order as neat's
  Python loop over ``self.connections`` (dict insertion order), starting from 0.0. Genes are looked up
  by interned key with ``searchsorted``; per-genome arrays are built once per ``speciate`` call.

Fast paths apply only to neat-python's own classes with their own methods (``DefaultConnectionGene``
with attributes ``weight``/``enabled``, unmodified ``FloatAttribute``/``BoolAttribute``/``BaseGene``
methods); anything else (a user gene class, a subclass overriding ``distance``) falls back to calling
neat-python's code, so the patch never changes semantics, it only loses speed.

Trade-off: ``install()`` patches neat-python *classes* process-wide (``DefaultGenome.configure_crossover``,
``DefaultGenome.mutate``, ``DefaultReproduction.reproduce`` and the ``GenomeDistanceCache`` used by
``DefaultSpeciesSet.speciate``).
That keeps genomes plain ``neat.DefaultGenome`` objects (champion bundles and ``toolkit.safe_pickle``
are untouched, and the INI keeps its ``[DefaultGenome]`` section -- neat-python reads the section
named after the genome class, so a ``FastGenome`` subclass would force a different config file and a
different pickled class). The cost is global state: call ``uninstall()`` (or use ``installed()``) to
restore the originals. Equivalence was proven against neat-python 2.0.0 only; ``install()`` refuses
other versions unless ``force=True``.
"""

from __future__ import annotations

import functools
import gc
import random as _stdlib_random
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import count
from math import cos as _cos
from math import log as _log
from math import sin as _sin
from math import sqrt as _sqrt
from operator import attrgetter
from typing import Any

import neat
import neat.attributes
import neat.genes
import neat.genome
import neat.reproduction
import neat.species
import numpy as np
from neat.attributes import BoolAttribute, FloatAttribute
from neat.genes import BaseGene, DefaultConnectionGene
from neat.genome import DefaultGenome
from neat.species import GenomeDistanceCache

__all__ = [
    "VERIFIED_NEAT_VERSION",
    "FastGenomeDistanceCache",
    "fast_configure_crossover",
    "fast_distance",
    "fast_mutate",
    "install",
    "installed",
    "is_installed",
    "sparse_initial_connection",
    "uninstall",
]

VERIFIED_NEAT_VERSION = "2.0.0"

# neat-python's originals, captured at import so uninstall() can always restore them and the
# fast paths can tell "neat's own method" from a user's override.
_ORIG_CONFIGURE_CROSSOVER = DefaultGenome.configure_crossover
_ORIG_MUTATE = DefaultGenome.mutate
_ORIG_GENOME_DISTANCE = DefaultGenome.distance
_ORIG_DISTANCE_CACHE = neat.species.GenomeDistanceCache
_ORIG_REPRODUCE = neat.reproduction.DefaultReproduction.reproduce
_ORIG_CONN_DISTANCE = DefaultConnectionGene.distance
_ORIG_BASE_CROSSOVER = BaseGene.crossover
_ORIG_BASE_COPY = BaseGene.copy
_ORIG_BASE_MUTATE = BaseGene.mutate
_ORIG_FLOAT_MUTATE = FloatAttribute.mutate_value
_ORIG_FLOAT_CLAMP = FloatAttribute.clamp
_ORIG_FLOAT_INIT = FloatAttribute.init_value
_ORIG_BOOL_MUTATE = BoolAttribute.mutate_value

_new_object = object.__new__
_TWOPI = _stdlib_random.TWOPI
_get_weight = attrgetter("weight")
_get_enabled = attrgetter("enabled")


# --------------------------------------------------------------------------------------------------
# Which connection-gene classes may take the inlined paths
# --------------------------------------------------------------------------------------------------

_fast_conn_class_cache: dict[type, bool] = {}


def _fast_conn_class(cls: type) -> bool:
    """True when ``cls`` behaves exactly like neat's DefaultConnectionGene (weight float, enabled bool).

    Checked per class (cached) rather than assumed, so a user gene class or a patched method makes
    us call neat-python's code instead of our inlined copy of it.
    """
    ok = _fast_conn_class_cache.get(cls)
    if ok is None:
        attrs = getattr(cls, "_gene_attributes", None)
        ok = bool(
            issubclass(cls, DefaultConnectionGene)
            and cls.crossover is _ORIG_BASE_CROSSOVER
            and cls.copy is _ORIG_BASE_COPY
            and cls.mutate is _ORIG_BASE_MUTATE
            and cls.distance is _ORIG_CONN_DISTANCE
            and cls.__init__ is DefaultConnectionGene.__init__
            and attrs is not None
            and len(attrs) == 2
            and type(attrs[0]) is FloatAttribute
            and attrs[0].name == "weight"
            and type(attrs[1]) is BoolAttribute
            and attrs[1].name == "enabled"
            and FloatAttribute.mutate_value is _ORIG_FLOAT_MUTATE
            and FloatAttribute.clamp is _ORIG_FLOAT_CLAMP
            and FloatAttribute.init_value is _ORIG_FLOAT_INIT
            and BoolAttribute.mutate_value is _ORIG_BOOL_MUTATE
        )
        _fast_conn_class_cache[cls] = ok
    return ok


# --------------------------------------------------------------------------------------------------
# Crossover
# --------------------------------------------------------------------------------------------------


def _reaches(succ: dict[Any, list[Any]], start: Any, target: Any) -> bool:
    """Is ``target`` reachable from ``start`` along ``succ`` edges? (neat's creates_cycle, minus i == o)."""
    nxt = succ.get(start)
    if not nxt:
        return False
    seen = {start}
    stack = [start]
    while stack:
        for m in succ.get(stack.pop(), ()):
            if m == target:
                return True
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return False


_parent_cache: dict[int, tuple[Any, dict[int, Any], set[int]]] | None = None


def _parent_maps(
    cache: dict[int, tuple[Any, dict[int, Any], set[int]]], parent: Any
) -> tuple[dict[int, Any], set[int]]:
    """A parent's ``{innovation: gene}`` map and its key set, built as neat builds them, once per reproduce."""
    entry = cache.get(id(parent))
    if entry is None or entry[0] is not parent:
        innovations = {cg.innovation: cg for cg in parent.connections.values()}
        entry = (parent, innovations, set(innovations.keys()))
        cache[id(parent)] = entry  # holding `parent` keeps its id() from being reused
    return entry[1], entry[2]


def fast_configure_crossover(
    self: DefaultGenome, genome1: DefaultGenome, genome2: DefaultGenome, config: Any
) -> None:
    """Drop-in for ``DefaultGenome.configure_crossover`` (neat-python 2.0.0), same result and RNG calls.

    The loop, the set of innovations it iterates and every ``random()`` draw are neat's; only the
    cycle test (incremental reachability instead of O(n) rescans) and the per-gene crossover/copy
    (inlined for DefaultConnectionGene) differ in *how* they compute the same values.
    """
    if genome1.fitness > genome2.fitness:
        parent1, parent2 = genome1, genome2
    else:
        parent1, parent2 = genome2, genome1

    cache = _parent_cache
    if cache is None:
        parent1_innovations = {cg.innovation: cg for cg in parent1.connections.values()}
        parent2_innovations = {cg.innovation: cg for cg in parent2.connections.values()}
        # Built exactly as neat builds it: the iteration order of this set decides the order of the
        # random() draws and of the child's connection dict.
        all_innovations = set(parent1_innovations.keys()) | set(parent2_innovations.keys())
    else:
        # Inside reproduce(): parents are last generation's genomes and never change while it runs,
        # so their {innovation: gene} maps and key sets are built once, not once per child. A cached
        # set has the same contents *and* hash-table layout as a freshly built one, so the union
        # below iterates in the same order as neat's `set(...) | set(...)`.
        parent1_innovations, keys1 = _parent_maps(cache, parent1)
        parent2_innovations, keys2 = _parent_maps(cache, parent2)
        if keys2 is keys1:
            # `s | s` is a plain copy (CPython short-cuts it), while neat's `set(x) | set(x)` merges
            # into a resized table: a different iteration order. Give the union a distinct operand.
            keys2 = set(parent2_innovations.keys())
        all_innovations = keys1 | keys2

    rnd = neat.genes.random  # the very function BaseGene.crossover draws from
    feed_forward = config.feed_forward
    conns = self.connections
    # creates_cycle(list(conns), (i, o)) <=> i == o or i is reachable from o. Reachability can only
    # leave o if o is the source of some connection, so we track sources and build the successor
    # map only when a query needs it (never, for a genome of direct input->output connections).
    sources = {a for a, _ in conns} if feed_forward else set()
    succ: dict[Any, list[Any]] | None = None

    fast_cls: type | None = None  # last class that passed _fast_conn_class (saves a call per gene)
    for innovation_num in all_innovations:
        cg1 = parent1_innovations.get(innovation_num)
        if cg1 is None:
            # Genes only in the less fit parent are not inherited (neat draws nothing for them).
            continue
        cg2 = parent2_innovations.get(innovation_num)
        cls = cg1.__class__
        if cls is not fast_cls and _fast_conn_class(cls):
            fast_cls = cls
        if cg2 is not None:
            if cg1.key != cg2.key:
                warnings.warn(
                    f"Innovation number collision: innovation {innovation_num} assigned to both "
                    f"{cg1.key} and {cg2.key}. Treating as disjoint genes.",
                    RuntimeWarning,
                    stacklevel=2,
                )
                new_gene = cg1.copy()
            elif cls is fast_cls:
                new_gene = _new_object(cls)
                new_gene.key = cg1.key
                new_gene.innovation = cg1.innovation
                new_gene.weight = cg1.weight if rnd() > 0.5 else cg2.weight
                e1 = cg1.enabled
                e2 = cg2.enabled
                new_gene.enabled = e1 if rnd() > 0.5 else e2
                if not e1 or not e2:
                    if rnd() < 0.75:
                        new_gene.enabled = False
            else:
                new_gene = cg1.crossover(cg2)
        elif cls is fast_cls:
            new_gene = _new_object(cls)
            new_gene.key = cg1.key
            new_gene.innovation = cg1.innovation
            new_gene.weight = cg1.weight
            new_gene.enabled = cg1.enabled
        else:
            new_gene = cg1.copy()

        key = new_gene.key
        if feed_forward:
            i, o = key
            if i == o:
                continue
            if o in sources:
                if succ is None:
                    succ = {}
                    for a, b in conns:
                        succ.setdefault(a, []).append(b)
                if _reaches(succ, o, i):
                    continue
            if succ is not None and key not in conns:
                succ.setdefault(i, []).append(o)
            sources.add(i)
        conns[key] = new_gene

    # Node genes: few of them, so neat's own per-gene methods (exactness for free).
    parent1_set = parent1.nodes
    parent2_set = parent2.nodes
    for key, ng1 in parent1_set.items():
        ng2 = parent2_set.get(key)
        assert key not in self.nodes
        if ng2 is None:
            self.nodes[key] = ng1.copy()
        else:
            self.nodes[key] = ng1.crossover(ng2)


# --------------------------------------------------------------------------------------------------
# Mutation
# --------------------------------------------------------------------------------------------------


def fast_mutate(self: DefaultGenome, config: Any) -> None:
    """Drop-in for ``DefaultGenome.mutate`` (neat-python 2.0.0), same result and RNG calls.

    The structural block is neat's code; the connection-attribute loop inlines
    ``FloatAttribute.mutate_value`` (weight) and ``BoolAttribute.mutate_value`` (enabled) with the
    config values read once instead of once per gene.
    """
    random = neat.genome.random
    if config.single_structural_mutation:
        div = max(
            1,
            (config.node_add_prob + config.node_delete_prob + config.conn_add_prob + config.conn_delete_prob),
        )
        r = random()
        if r < (config.node_add_prob / div):
            self.mutate_add_node(config)
        elif r < ((config.node_add_prob + config.node_delete_prob) / div):
            self.mutate_delete_node(config)
        elif r < ((config.node_add_prob + config.node_delete_prob + config.conn_add_prob) / div):
            self.mutate_add_connection(config)
        elif r < (
            (config.node_add_prob + config.node_delete_prob + config.conn_add_prob + config.conn_delete_prob)
            / div
        ):
            self.mutate_delete_connection()
    else:
        if random() < config.node_add_prob:
            self.mutate_add_node(config)

        if random() < config.node_delete_prob:
            self.mutate_delete_node(config)

        if random() < config.conn_add_prob:
            self.mutate_add_connection(config)

        if random() < config.conn_delete_prob:
            self.mutate_delete_connection()

    _mutate_connections(self.connections, config)

    for ng in self.nodes.values():
        ng.mutate(config)


def _inline_gauss_source() -> Any:
    """The ``random.Random`` instance behind ``neat.attributes.gauss``, if its gauss may be inlined.

    ``Random.gauss`` is pure Python (stdlib ``random.py``); inlining its body saves a call per
    mutated weight. Allowed only for an exact ``random.Random`` whose ``gauss`` is the stdlib one, on
    CPython 3.11 (the project's Python, whose code we copied), and only when neat's ``random`` is
    that instance's ``random`` -- then the draws are literally the same calls. Else: None.
    """
    gauss = neat.attributes.gauss
    inst = getattr(gauss, "__self__", None)
    if (
        sys.version_info[:2] == (3, 11)
        and type(inst) is _stdlib_random.Random
        and getattr(gauss, "__func__", None) is _stdlib_random.Random.gauss
        and neat.attributes.random == inst.random
    ):
        return inst
    return None


def _mutate_connections(connections: dict[Any, Any], config: Any) -> None:
    """Mutate every connection gene in dict order, inlined for neat's own connection class."""
    fast_cls: type | None = None
    for cg in connections.values():
        if _fast_conn_class(cg.__class__):
            fast_cls = cg.__class__
        break
    if fast_cls is None:
        for cg in connections.values():
            cg.mutate(config)
        return

    w_attr, e_attr = fast_cls._gene_attributes
    rnd = neat.attributes.random
    gauss = neat.attributes.gauss
    inst = _inline_gauss_source()
    w_mutate_rate = getattr(config, w_attr.mutate_rate_name)
    w_mutate_power = getattr(config, w_attr.mutate_power_name)
    w_replace_rate = getattr(config, w_attr.replace_rate_name)
    w_replace_cut = w_replace_rate + w_mutate_rate  # neat: `r < replace_rate + mutate_rate`
    w_min = getattr(config, w_attr.min_value_name)
    w_max = getattr(config, w_attr.max_value_name)
    w_init_mean = getattr(config, w_attr.init_mean_name)
    w_init_stdev = getattr(config, w_attr.init_stdev_name)
    w_init_type = getattr(config, w_attr.init_type_name).lower()
    w_init_gauss = ("gauss" in w_init_type) or ("normal" in w_init_type)
    w_init = w_attr.init_value
    e_rate = getattr(config, e_attr.mutate_rate_name)
    e_rate_if_true = e_rate
    e_rate_if_true += getattr(config, e_attr.rate_to_false_add_name)
    e_rate_if_false = e_rate
    e_rate_if_false += getattr(config, e_attr.rate_to_true_add_name)

    for cg in connections.values():
        if cg.__class__ is not fast_cls:
            cg.mutate(config)
            continue
        r = rnd()
        if r < w_mutate_rate:
            if inst is None:
                v = cg.weight + gauss(0.0, w_mutate_power)
            else:  # Random.gauss(0.0, w_mutate_power), CPython 3.11's body verbatim
                z = inst.gauss_next
                inst.gauss_next = None
                if z is None:
                    x2pi = rnd() * _TWOPI
                    g2rad = _sqrt(-2.0 * _log(1.0 - rnd()))
                    z = _cos(x2pi) * g2rad
                    inst.gauss_next = _sin(x2pi) * g2rad
                v = cg.weight + (0.0 + z * w_mutate_power)
            # neat: max(min(v, max_value), min_value). min(a, b) is b only if b < a, and max(m, lo)
            # is lo only if lo > m, so these conditionals return the same object, NaN included.
            if w_max < v:
                v = w_max
            if w_min > v:
                v = w_min
            cg.weight = v
        elif r < w_replace_cut:
            if w_init_gauss and inst is not None:  # FloatAttribute.init_value, gaussian branch
                z = inst.gauss_next
                inst.gauss_next = None
                if z is None:
                    x2pi = rnd() * _TWOPI
                    g2rad = _sqrt(-2.0 * _log(1.0 - rnd()))
                    z = _cos(x2pi) * g2rad
                    inst.gauss_next = _sin(x2pi) * g2rad
                v = w_init_mean + z * w_init_stdev
                if w_max < v:
                    v = w_max
                if w_min > v:
                    v = w_min
                cg.weight = v
            else:
                cg.weight = w_init(config)
        mutate_rate = e_rate_if_true if cg.enabled else e_rate_if_false
        if mutate_rate > 0:
            if rnd() < mutate_rate:
                cg.enabled = rnd() < 0.5


# --------------------------------------------------------------------------------------------------
# Distance
# --------------------------------------------------------------------------------------------------


class _ConnArrays:
    """One genome's connection genes as arrays, in ``genome.connections`` iteration order."""

    __slots__ = ("codes", "enabled", "n", "perm", "sorted_codes", "weights")

    def __init__(self, connections: dict[Any, Any], intern: dict[Any, int], counter: Iterator[int]) -> None:
        n = len(connections)
        self.n = n
        # Interned gene keys: equal keys get equal codes (the counter is shared by all genomes of one
        # cache; a value drawn for an already-known key is simply skipped, codes stay unique).
        self.codes = np.fromiter(map(intern.setdefault, connections, counter), np.int64, n)
        values = connections.values()
        self.weights = np.fromiter(map(_get_weight, values), np.float64, n)
        self.enabled = np.fromiter(map(_get_enabled, values), np.float64, n)
        self.perm = np.argsort(self.codes, kind="stable")
        self.sorted_codes = self.codes[self.perm]


def _conn_arrays_ok(connections: dict[Any, Any]) -> bool:
    """Vectorised distance is exact only for neat's own connection-gene class and its distance.

    Values need no per-gene type check: weights and flags are converted to float64, which is exact
    for bool/int/float (what neat stores: floats and bools), so ``abs(w1 - w2)`` and
    ``e1 != e2`` on the arrays give what Python gives on the objects.
    """
    return all(_fast_conn_class(c) for c in set(map(type, connections.values())))


def _connection_term(a: _ConnArrays, b: _ConnArrays, weight_coeff: float) -> tuple[float, int]:
    """Sum (in a's order) of homologous-gene distances, and the number of homologous genes."""
    if a.n == 0 or b.n == 0:
        return 0.0, 0
    pos = np.searchsorted(b.sorted_codes, a.codes)
    np.minimum(pos, b.n - 1, out=pos)
    found = b.sorted_codes[pos] == a.codes
    bi = b.perm[pos[found]]
    terms = np.abs(a.weights[found] - b.weights[bi])
    terms += a.enabled[found] != b.enabled[bi]
    terms *= weight_coeff
    matched = int(terms.size)
    if matched == 0:
        return 0.0, 0
    # cumsum adds left to right: the same sequence of float additions as neat's `+=` loop.
    return float(np.cumsum(terms)[-1]), matched


def _node_distance(self: DefaultGenome, other: DefaultGenome, config: Any) -> float:
    """neat's node term, line for line (nodes are few; their own distance methods are used)."""
    node_distance = 0.0
    if self.nodes or other.nodes:
        disjoint_nodes = 0
        for k2 in other.nodes:
            if k2 not in self.nodes:
                disjoint_nodes += 1
        for k1, n1 in self.nodes.items():
            n2 = other.nodes.get(k1)
            if n2 is None:
                disjoint_nodes += 1
            else:
                node_distance += n1.distance(n2, config)
        max_nodes = max(len(self.nodes), len(other.nodes))
        node_distance = (
            node_distance + (config.compatibility_disjoint_coefficient * disjoint_nodes)
        ) / max_nodes
    return node_distance


def _distance_from_arrays(
    g0: DefaultGenome, g1: DefaultGenome, a0: _ConnArrays, a1: _ConnArrays, config: Any
) -> float:
    node_distance = _node_distance(g0, g1, config)
    connection_distance = 0.0
    if a0.n or a1.n:
        total, matched = _connection_term(a0, a1, config.compatibility_weight_coefficient)
        disjoint_connections = (a0.n - matched) + (a1.n - matched)
        max_conn = max(a0.n, a1.n)
        connection_distance = (
            total + (config.compatibility_disjoint_coefficient * disjoint_connections)
        ) / max_conn
    return node_distance + connection_distance


def _uses_neat_distance(genome: Any) -> bool:
    return type(genome).distance in (_ORIG_GENOME_DISTANCE, fast_distance)


def fast_distance(self: DefaultGenome, other: DefaultGenome, config: Any) -> float:
    """Bit-identical ``DefaultGenome.distance`` without per-call caching (builds both arrays)."""
    if not (_uses_neat_distance(self) and _uses_neat_distance(other)):
        return self.distance(other, config)
    if not (_conn_arrays_ok(self.connections) and _conn_arrays_ok(other.connections)):
        return _ORIG_GENOME_DISTANCE(self, other, config)
    intern: dict[Any, int] = {}
    counter = count()
    a0 = _ConnArrays(self.connections, intern, counter)
    a1 = _ConnArrays(other.connections, intern, counter)
    return _distance_from_arrays(self, other, a0, a1, config)


class FastGenomeDistanceCache(GenomeDistanceCache):
    """``neat.species.GenomeDistanceCache`` with exact vectorised distances and per-genome arrays.

    One instance lives for one ``speciate`` call (that is how neat uses it), during which genomes do
    not change, so caching each genome's arrays by identity is safe. Distances, the ``distances``
    dict (and so the reported mean/stdev), hits and misses are exactly neat's.
    """

    def __init__(self, config: Any) -> None:
        super().__init__(config)
        self._arrays: dict[int, tuple[Any, _ConnArrays | None]] = {}
        self._intern: dict[Any, int] = {}
        self._counter = count()

    def _arrays_for(self, genome: Any) -> _ConnArrays | None:
        entry = self._arrays.get(id(genome))
        if entry is None or entry[0] is not genome:
            arrays = None
            if _uses_neat_distance(genome) and _conn_arrays_ok(genome.connections):
                arrays = _ConnArrays(genome.connections, self._intern, self._counter)
            # Keep the genome referenced so its id() cannot be reused while cached.
            entry = (genome, arrays)
            self._arrays[id(genome)] = entry
        return entry[1]

    def __call__(self, genome0: Any, genome1: Any) -> float:
        g0 = genome0.key
        g1 = genome1.key
        d = self.distances.get((g0, g1))
        if d is None:
            a0 = self._arrays_for(genome0)
            a1 = self._arrays_for(genome1)
            if a0 is None or a1 is None:
                d = genome0.distance(genome1, self.config)
            else:
                d = _distance_from_arrays(genome0, genome1, a0, a1, self.config)
            self.distances[g0, g1] = d
            self.distances[g1, g0] = d
            self.misses += 1
        else:
            self.hits += 1
        return d


# --------------------------------------------------------------------------------------------------
# install / uninstall
# --------------------------------------------------------------------------------------------------


_pause_gc = True


@functools.wraps(_ORIG_REPRODUCE)
def fast_reproduce(self: Any, *args: Any, **kwargs: Any) -> Any:
    """``DefaultReproduction.reproduce`` with a per-call parent cache and (optionally) the GC paused.

    The parent cache lets ``fast_configure_crossover`` index each parent once per generation. The GC
    pause: a generation at 730 inputs allocates ~150k gene objects; every 700 allocations trigger a
    young collection and every few dozen of those a full-heap scan over the ~300k live genes, which
    costs about as much as the sped-up reproduction itself. Genes form no reference cycles, so the
    cyclic collector has nothing to find here; it resumes (and catches up once) when reproduce
    returns. Neither changes any value or random draw.
    """
    global _parent_cache
    previous = _parent_cache
    _parent_cache = {}
    was_enabled = gc.isenabled()
    if _pause_gc:
        gc.disable()
    try:
        return _ORIG_REPRODUCE(self, *args, **kwargs)
    finally:
        _parent_cache = previous
        if was_enabled:
            gc.enable()


def is_installed() -> bool:
    """Whether the patches are active in this process."""
    return DefaultGenome.configure_crossover is fast_configure_crossover


def install(force: bool = False, pause_gc: bool = True) -> bool:
    """Patch neat-python in this process; returns True if it changed anything (idempotent).

    Patched: ``DefaultGenome.configure_crossover``, ``DefaultGenome.mutate``, the
    ``GenomeDistanceCache`` name that ``DefaultSpeciesSet.speciate`` looks up at call time and
    ``DefaultReproduction.reproduce`` (wrapped, see ``fast_reproduce``; ``pause_gc`` pauses the cyclic
    GC inside it). Only the main (reproducing) process needs it; evaluation workers do not.
    """
    if not force and getattr(neat, "__version__", None) != VERIFIED_NEAT_VERSION:
        raise RuntimeError(
            f"toolkit.neat_speedups was verified against neat-python {VERIFIED_NEAT_VERSION}, "
            f"found {getattr(neat, '__version__', 'unknown')}; pass force=True after re-running tests/perf"
        )
    if is_installed():
        return False
    global _pause_gc
    _pause_gc = bool(pause_gc)
    DefaultGenome.configure_crossover = fast_configure_crossover
    DefaultGenome.mutate = fast_mutate
    neat.species.GenomeDistanceCache = FastGenomeDistanceCache
    neat.reproduction.DefaultReproduction.reproduce = fast_reproduce
    _fast_conn_class_cache.clear()
    return True


def uninstall() -> bool:
    """Restore neat-python's original methods; returns True if it changed anything (idempotent)."""
    if not is_installed():
        return False
    DefaultGenome.configure_crossover = _ORIG_CONFIGURE_CROSSOVER
    DefaultGenome.mutate = _ORIG_MUTATE
    neat.species.GenomeDistanceCache = _ORIG_DISTANCE_CACHE
    neat.reproduction.DefaultReproduction.reproduce = _ORIG_REPRODUCE
    _fast_conn_class_cache.clear()
    return True


@contextmanager
def installed(enabled: bool = True, pause_gc: bool = True) -> Iterator[None]:
    """Context manager: speed-ups active inside (if ``enabled``), previous state restored after."""
    was = is_installed()
    was_pause_gc = _pause_gc
    try:
        uninstall()
        if enabled:
            install(pause_gc=pause_gc)
        yield
    finally:
        uninstall()
        if was:
            install(pause_gc=was_pause_gc)


# --------------------------------------------------------------------------------------------------
# Sparse initial connection (documentation helper)
# --------------------------------------------------------------------------------------------------


def sparse_initial_connection(mode: str = "fs_neat_nohidden", fraction: float | None = None) -> str:
    """The neat-python ``initial_connection`` value for a sparse start (FS-NEAT or a random fraction).

    neat-python 2.0.0 already implements both, so no custom genome code is needed:
    ``fs_neat_nohidden`` (alias ``fs_neat`` when num_hidden = 0) connects ONE randomly chosen input to
    every output (FS-NEAT, Whiteson et al. 2005: evolution then adds the inputs it needs);
    ``partial_direct P`` connects a random fraction P of all input->output pairs. Both shrink the
    ~1460-gene genomes of the 730-input layout, which cuts bookkeeping and network cost together.
    """
    if mode in ("fs_neat", "fs_neat_nohidden", "fs_neat_hidden"):
        if fraction is not None:
            raise ValueError("FS-NEAT takes no fraction")
        return mode
    if mode in ("partial_direct", "partial_nodirect", "partial"):
        if fraction is None or not 0.0 <= fraction <= 1.0:
            raise ValueError("partial connection needs a fraction in [0, 1]")
        return f"{mode} {fraction!r}"
    raise ValueError(f"unknown sparse initial_connection mode {mode!r}")
