"""Registering the Gymnasium env ids without importing Gymnasium first.

``import sim`` must make ``gymnasium.make("RoverIndoor-v0")`` work, but importing gymnasium costs
~130 ms, and most imports of ``sim`` (``sim.layout`` from the command line, codegen and hil, which
only need the sensor layout) never make an env. Gymnasium 1.x has no plugin entry points, so the
registration waits for gymnasium instead: if it is already imported, the ids are registered at
once; otherwise a one-shot import hook registers them the moment ``gymnasium`` finishes importing,
which is necessarily before anyone can call ``gymnasium.make``.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import ModuleType
from typing import Any

from sim.scenarios import SCENARIOS


def register(gym: ModuleType) -> None:
    """Register every scenario's env id (idempotent: a second import of sim changes nothing)."""
    for s in SCENARIOS.values():
        if s.env_id not in gym.registry:
            gym.register(id=s.env_id, entry_point=s.env_entry_point)


class _Loader(importlib.abc.Loader):
    """Gymnasium's own loader, then our registration."""

    def __init__(self, inner: importlib.abc.Loader) -> None:
        self.inner = inner

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.inner.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.inner.exec_module(module)
        register(module)

    def __getattr__(self, name: str) -> Any:  # get_resource_reader, is_package, ... as the inner one
        return getattr(self.inner, name)


class _RegisterOnGymnasiumImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself: it only wraps the loader of the real ``gymnasium`` spec, once."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        uninstall()  # one shot; also keeps the lookup below from coming back here
        spec = importlib.util.find_spec("gymnasium")
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader)
        return spec


_HOOK = _RegisterOnGymnasiumImport()


def uninstall() -> None:
    if _HOOK in sys.meta_path:
        sys.meta_path.remove(_HOOK)


def install() -> None:
    """Register now if gymnasium is imported, else when it is."""
    gym = sys.modules.get("gymnasium")
    if gym is not None and hasattr(gym, "registry"):
        register(gym)
    elif _HOOK not in sys.meta_path:
        sys.meta_path.insert(0, _HOOK)
