"""A restricted unpickler for genomes and champion bundles.

Why: a pickle is a program. `pickle.load` on a file someone mailed you runs whatever callable the
file names (`os.system`, `subprocess.Popen`, `builtins.eval`, ...). Genomes and champion bundles
only ever need builtin containers (built by opcodes, no globals), neat-python's genome and gene
classes, and numpy float scalars (neat-python's fitness is often a `numpy.float64`). Every other
global is refused *when the unpickler meets it*, before anything it names can be called, with a
`ToolkitError` naming the refused global.

The allow-list is closed and explicit: numpy's `dtype` and `scalar` are wrapped so only plain
numeric dtypes can be built (no object dtype, no structured dtype), and the protocol 0-2 helpers
(`copyreg._reconstructor`, `_codecs.encode`) are wrapped so they only do what old pickles of those
same classes need.
"""

from __future__ import annotations

import io
import os
import pickle
from collections.abc import Callable
from typing import Any

from toolkit.errors import ToolkitError

__all__ = ["safe_load", "safe_loads", "ALLOWED_GLOBALS"]

# numpy dtype strings a fitness scalar may legitimately carry: booleans, integers and IEEE floats.
_NUMERIC_DTYPES = frozenset(
    {"b1", "?", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f2", "f4", "f8", "float64", "float32",
     "float16", "int64", "int32", "int16", "int8", "uint64", "uint32", "uint16", "uint8", "bool"}
)


def _neat_class(module: str, name: str) -> Callable[[], Any]:
    def get() -> Any:
        import importlib

        return getattr(importlib.import_module(module), name)

    return get


class _DtypeSpec:
    """Stand-in for `numpy.dtype` while unpickling: records a numeric dtype name and byte order.

    numpy pickles a dtype as `dtype(name, align, copy)` followed by BUILD with a state tuple; a
    forged state could describe fields, object items or odd sizes. This stand-in accepts only the
    state numpy writes for a plain numeric dtype, and `_checked_scalar` builds the real dtype.
    """

    __slots__ = ("name", "byteorder")

    def __init__(self, name: str) -> None:
        self.name = name
        self.byteorder = "="

    def __setstate__(self, state: Any) -> None:
        if (
            not isinstance(state, tuple)
            or len(state) not in (8, 9)
            or state[0] not in (3, 4)
            or state[1] not in ("<", ">", "=", "|")
            or any(x is not None for x in state[2:5])
            or state[5:8] != (-1, -1, 0)
            or (len(state) == 9 and state[8] is not None)
        ):
            raise ToolkitError("refused numpy dtype with an unexpected state in pickle")
        self.byteorder = state[1]

    def to_numpy(self) -> Any:
        import numpy

        dt = numpy.dtype(self.name)
        if self.byteorder in "<>":
            dt = dt.newbyteorder(self.byteorder)
        return dt


def _checked_dtype(obj: Any, align: Any = False, copy: Any = False) -> _DtypeSpec:
    """`numpy.dtype` restricted to numeric dtypes given by name (how numpy pickles them)."""
    if not isinstance(obj, str) or obj not in _NUMERIC_DTYPES:
        raise ToolkitError(f"refused numpy dtype {obj!r} in pickle: only numeric dtypes are allowed")
    if not isinstance(align, bool) or not isinstance(copy, bool):
        raise ToolkitError("refused numpy dtype with non-boolean flags in pickle")
    return _DtypeSpec(obj)


def _checked_scalar(dtype: Any, data: Any = None) -> Any:
    """`numpy._core.multiarray.scalar` for numeric dtypes with exactly itemsize bytes of data."""
    import numpy

    if not isinstance(dtype, _DtypeSpec):
        raise ToolkitError("refused numpy scalar without a numeric dtype in pickle")
    dt = dtype.to_numpy()
    if dt.kind not in "biuf" or dt.fields is not None or dt.hasobject:
        raise ToolkitError(f"refused numpy scalar of dtype {dt!r} in pickle: only numeric scalars are allowed")
    if not isinstance(data, bytes) or len(data) != dt.itemsize:
        raise ToolkitError("refused numpy scalar with malformed data in pickle")
    return numpy.frombuffer(data, dtype=dt)[0]


def _checked_reconstructor(cls: Any, base: Any, state: Any) -> Any:
    """`copyreg._reconstructor` (protocol 0/1) only for allowed classes with base `object`."""
    if cls not in _allowed_classes() or base is not object or state is not None:
        raise ToolkitError(f"refused copyreg._reconstructor({cls!r}, {base!r}, ...) in pickle")
    return object.__new__(cls)


def _checked_codecs_encode(text: Any, encoding: Any = "utf-8") -> bytes:
    """`_codecs.encode` as protocol 2 uses it for bytes: latin-1 text to bytes, nothing else."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise ToolkitError("refused _codecs.encode call in pickle")
    return text.encode("latin-1")


def _object() -> type:
    return object


def _checked_set(items: Any = ()) -> set[Any]:
    """`set` as protocol 0-3 pickles it: `set([items])`, from a list or tuple only."""
    if not isinstance(items, list | tuple):
        raise ToolkitError("refused set() call with a non-list argument in pickle")
    return set(items)


def _checked_frozenset(items: Any = ()) -> frozenset[Any]:
    """`frozenset` as protocol 0-3 pickles it, from a list or tuple only."""
    if not isinstance(items, list | tuple):
        raise ToolkitError("refused frozenset() call with a non-list argument in pickle")
    return frozenset(items)


# (module, name) -> zero-argument function returning the object the unpickler may use.
ALLOWED_GLOBALS: dict[tuple[str, str], Callable[[], Any]] = {
    ("neat.genome", "DefaultGenome"): _neat_class("neat.genome", "DefaultGenome"),
    ("neat.genes", "DefaultNodeGene"): _neat_class("neat.genes", "DefaultNodeGene"),
    ("neat.genes", "DefaultConnectionGene"): _neat_class("neat.genes", "DefaultConnectionGene"),
    ("numpy", "dtype"): lambda: _checked_dtype,
    ("numpy._core.multiarray", "scalar"): lambda: _checked_scalar,
    ("numpy.core.multiarray", "scalar"): lambda: _checked_scalar,  # pickles from numpy 1.x
    ("copyreg", "_reconstructor"): lambda: _checked_reconstructor,
    ("copy_reg", "_reconstructor"): lambda: _checked_reconstructor,
    ("builtins", "object"): _object,
    ("__builtin__", "object"): _object,
    ("_codecs", "encode"): lambda: _checked_codecs_encode,
    ("builtins", "set"): lambda: _checked_set,
    ("__builtin__", "set"): lambda: _checked_set,
    ("builtins", "frozenset"): lambda: _checked_frozenset,
    ("__builtin__", "frozenset"): lambda: _checked_frozenset,
}


def _allowed_classes() -> tuple[type, ...]:
    from neat.genes import DefaultConnectionGene, DefaultNodeGene
    from neat.genome import DefaultGenome

    return (DefaultGenome, DefaultNodeGene, DefaultConnectionGene)


class _RestrictedUnpickler(pickle.Unpickler):
    """`pickle.Unpickler` whose every global lookup goes through the allow-list."""

    def find_class(self, module: str, name: str) -> Any:  # noqa: D401 - pickle API
        getter = ALLOWED_GLOBALS.get((module, name))
        if getter is None and module.split(".")[:2] == ["neat", "iznn"]:
            # A real neat-python class, not an attack: say what it is instead of "malicious".
            raise ToolkitError(f"'{module}.{name}' is a neat-python spiking (Izhikevich) network gene: "
                               "spiking networks are not supported (only FeedForwardNetwork and "
                               "RecurrentNetwork genomes compile); nothing in the file was run")
        if getter is None and module.split(".")[:2] == ["neat", "ctrnn"]:
            raise ToolkitError(f"'{module}.{name}' is a neat-python CTRNN object: continuous-time networks "
                               "are not supported (pickle the genome, not the network); nothing in the file was run")
        if getter is None:
            raise ToolkitError(
                f"refused to unpickle global '{module}.{name}': a genome or champion bundle may only "
                "contain builtin containers, neat-python genome/gene classes and numpy numeric scalars "
                "(this file may be malicious; nothing in it was run)"
            )
        return getter()

    def persistent_load(self, pid: Any) -> Any:
        raise ToolkitError("refused pickle with a persistent id: not a genome or champion bundle")


def safe_loads(data: bytes) -> Any:
    """Unpickle `data`, admitting only the classes a genome or champion bundle needs.

    Raises `ToolkitError` for refused globals and for malformed pickles (truncated, wrong opcodes),
    so a caller never sees a raw `UnpicklingError` or a half-built object.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError("safe_loads expects bytes")
    try:
        return _RestrictedUnpickler(io.BytesIO(bytes(data))).load()
    except ToolkitError:
        raise
    except RecursionError as exc:
        raise ToolkitError("refused pickle: nesting too deep") from exc
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, KeyError, IndexError, AttributeError,
            AssertionError, ImportError, MemoryError, OverflowError, UnicodeDecodeError) as exc:
        raise ToolkitError(f"not a valid genome pickle: {type(exc).__name__}: {exc}") from exc


def safe_load(path: str | os.PathLike[str]) -> Any:
    """Read `path` and unpickle it with `safe_loads`; a missing file is a `ToolkitError` too."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise ToolkitError(f"cannot read {os.fspath(path)}: {exc.strerror or exc}") from exc
    return safe_loads(data)
