"""Compiled kernels of the simulator (C99, built on first use, loaded with ctypes).

Each kernel mirrors a numpy implementation bit for bit and is optional: ``load`` returns None
when there is no compiler or ``ROVER_NATIVE=0``, and the caller keeps its numpy path. See
``sim/native/build.py`` for why and how.
"""

from sim.native.build import cache_dir, enabled, find_compiler, load

__all__ = ["cache_dir", "enabled", "find_compiler", "load"]
