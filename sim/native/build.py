"""Build-on-first-use of the simulator's small C kernels, loaded with ctypes.

Why compile at run time instead of shipping an extension module: the kernels are a few hundred
lines of C99 that must reproduce numpy's float64 results bit for bit (sim/native/lidar_kernel.c
says how), which only needs the system C compiler with conservative flags. Building here keeps
``pip install -e .`` a pure-Python install, needs no per-platform wheels and no numba, and still
lets a machine without a compiler run everything through the numpy code (slower, same bits).

How it stays safe:

* the library is cached under ``${XDG_CACHE_HOME:-~/.cache}/rover-toolkit/native/``, named by a
  hash of the source, the compiler (resolved path, size, mtime), the flags and the platform, so a
  changed source or compiler never loads a stale build;
* a build compiles into a unique temporary file in that directory and ``os.replace``-s it into
  place, so parallel pytest-xdist workers, evolution workers and concurrent processes either see
  no library or a complete one, never a half-written file (two racing builds both succeed and
  one of the identical files wins);
* flags are fixed: ``-O2 -fPIC -shared -ffp-contract=off -fno-fast-math`` (no ``-march=native``:
  a cache directory may be shared by machines of different CPUs, and contraction to FMA would
  change roundings);
* if no compiler is found, the build fails or the library does not load, ``load`` returns None
  after one ``RuntimeWarning`` per kernel and process, and callers use their numpy path.
  ``ROVER_NATIVE=0`` turns every kernel off (no build, no warning); the tests use it to compare.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path

FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
_HERE = Path(__file__).resolve().parent
_LOCK = threading.Lock()
_LOADED: dict[str, ctypes.CDLL | None] = {}
_WARNED: set[str] = set()


def enabled() -> bool:
    """False when ``ROVER_NATIVE=0`` (also ``false``/``no``/``off``): numpy paths only."""
    return os.environ.get("ROVER_NATIVE", "1").strip().lower() not in ("0", "false", "no", "off")


def cache_dir() -> Path:
    """``${XDG_CACHE_HOME:-~/.cache}/rover-toolkit/native``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rover-toolkit" / "native"


def find_compiler() -> str | None:
    """``$CC`` if set (first word), else the first of cc, gcc, clang on PATH."""
    names = [os.environ["CC"].split()[0]] if os.environ.get("CC", "").strip() else []
    for name in [*names, "cc", "gcc", "clang"]:
        path = shutil.which(name)
        if path:
            return path
    return None


def _key(source: bytes, compiler: str) -> str:
    real = os.path.realpath(compiler)
    try:
        st = os.stat(real)
        stamp = f"{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        stamp = "?"
    h = hashlib.sha256()
    for part in (source, real.encode(), stamp.encode(), " ".join(FLAGS).encode(),
                 platform.machine().encode(), sys.platform.encode(), str(ctypes.sizeof(ctypes.c_void_p)).encode()):
        h.update(part)
        h.update(b"\0")
    return h.hexdigest()[:20]


def _warn(name: str, why: str) -> None:
    if name not in _WARNED:
        _WARNED.add(name)
        warnings.warn(f"rover-toolkit: native {name} unavailable ({why}); using the numpy code "
                      f"(same results, slower). Set ROVER_NATIVE=0 to silence this.",
                      RuntimeWarning, stacklevel=3)


class BuildError(RuntimeError):
    """The compiler ran and failed (a broken source or toolchain: no point retrying elsewhere)."""


def _compile(compiler: str, source: Path, target: Path) -> None:
    """Compile ``source`` into ``target`` through a temporary file in the same directory.

    Raises OSError when the directory is unusable, BuildError when the compiler fails.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        cmd = [compiler, *FLAGS, str(source), "-o", tmp, "-lm"]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.SubprocessError) as exc:
            raise BuildError(f"{compiler}: {exc}") from exc
        if run.returncode != 0:
            raise BuildError(f"{' '.join(cmd)} failed: {(run.stderr or run.stdout).strip()[-400:]}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)  # atomic: readers see no file or a whole one, never a partial one
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _build_and_load(name: str) -> ctypes.CDLL:
    source = _HERE / f"{name}.c"
    compiler = find_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler found (cc, gcc, clang or $CC)")
    key = _key(source.read_bytes(), compiler)
    errors = []
    user = os.getuid() if hasattr(os, "getuid") else "user"
    # the cache first; a private temporary directory when the cache is not writable
    for directory in (cache_dir(), Path(tempfile.gettempdir()) / f"rover-toolkit-native-{user}"):
        target = directory / f"{name}-{key}.so"
        for attempt in range(2):
            if attempt or not target.exists():
                try:
                    _compile(compiler, source, target)
                except OSError as exc:  # directory not writable, disk full, ...
                    errors.append(f"{directory}: {exc}")
                    break
            try:
                return ctypes.CDLL(str(target))
            except OSError as exc:  # a corrupt or foreign cached file: rebuild it once
                errors.append(f"loading {target}: {exc}")
    raise RuntimeError("; ".join(errors))


def load(name: str) -> ctypes.CDLL | None:
    """The compiled kernel ``sim/native/<name>.c`` (built and cached on first use), or None.

    None when ``ROVER_NATIVE=0`` or when it cannot be built or loaded (one warning per process).
    """
    if not enabled():
        return None
    with _LOCK:
        if name in _LOADED:
            return _LOADED[name]
        try:
            lib: ctypes.CDLL | None = _build_and_load(name)
        except Exception as exc:  # any failure (BuildError included) means: use the numpy code
            _warn(name, str(exc))
            lib = None
        _LOADED[name] = lib
        return lib
