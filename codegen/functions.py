"""The neat-python built-ins the compiler knows, by name, and how it recognises them.

Why identity and not names: a neat-python config can map a built-in *name* to a user function
(`config.genome_config.add_activation("tanh", my_tanh)`). The compiler only reproduces
neat-python's own functions, so a node is compilable only when the function object neat-python
would call *is* the built-in one.
"""

from __future__ import annotations

from typing import Any

from neat.activations import ActivationFunctionSet
from neat.aggregations import AggregationFunctionSet

ACTIVATIONS: dict[str, Any] = dict(ActivationFunctionSet().functions)
AGGREGATIONS: dict[str, Any] = dict(AggregationFunctionSet().functions)

_ACT_BY_ID = {id(f): n for n, f in ACTIVATIONS.items()}
_AGG_BY_ID = {id(f): n for n, f in AGGREGATIONS.items()}

# Activations whose neat-python definition clamps with Python's max()/min().
CLAMPING_ACTIVATIONS = frozenset({"sigmoid", "tanh", "sin", "gauss", "softplus", "clamped", "log", "exp", "hat"})
# libm functions each activation calls at run time (through an opaque pointer in C).
LIBM_CALLS: dict[str, tuple[str, ...]] = {
    "sigmoid": ("exp",), "tanh": ("tanh",), "sin": ("sin",), "gauss": ("exp", "pow"), "elu": ("exp",),
    "selu": ("exp",), "softplus": ("exp", "log"), "log": ("log",), "exp": ("exp",), "square": ("pow",),
    "cube": ("pow",),
}
POW_ACTIVATIONS = frozenset({"gauss", "square", "cube"})


def activation_name(func: Any) -> str:
    """The built-in name of an activation function object; `ValueError` for anything custom."""
    try:
        return _ACT_BY_ID[id(func)]
    except KeyError:
        raise ValueError(f"activation {getattr(func, '__name__', func)!r} is not a neat-python built-in") from None


def aggregation_name(func: Any) -> str:
    """The built-in name of an aggregation function object; `ValueError` for anything custom."""
    try:
        return _AGG_BY_ID[id(func)]
    except KeyError:
        raise ValueError(f"aggregation {getattr(func, '__name__', func)!r} is not a neat-python built-in") from None
