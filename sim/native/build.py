"""Build-on-first-use of the toolkit's small C kernels, loaded with ctypes.

`build_shared` is the one builder: the simulator's LIDAR kernel (`load`) and the network
interpreter of `toolkit.native_net` both go through it.

Why compile at run time instead of shipping an extension module: the kernels are a few hundred
lines of C99 that must reproduce numpy's float64 results bit for bit (sim/native/lidar_kernel.c
says how), which only needs the system C compiler with conservative flags. Building here keeps
``pip install -e .`` a pure-Python install, needs no per-platform wheels and no numba, and still
lets a machine without a compiler run everything through the numpy code (slower, same bits).

How it stays safe:

* the library is cached under ``${XDG_CACHE_HOME:-~/.cache}/rover-toolkit/native/``, named by a
  hash of the sources, the compiler (resolved path, size, mtime, extra ``$CC`` words), the flags
  and the platform, so a changed source or compiler never loads a stale build;
* a build compiles in a private folder in that directory and ``os.replace``-s the library into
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
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")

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
    """The compiler's path: ``$CC`` if set (its first word), else the first of gcc, cc, clang on PATH."""
    names = [shlex.split(os.environ["CC"])[0]] if os.environ.get("CC", "").strip() else []
    for name in [*names, "gcc", "cc", "clang"]:
        path = shutil.which(name)
        if path:
            return path
    return None


def compiler_command() -> list[str] | None:
    """`find_compiler` plus the rest of ``$CC`` (``CC="gcc -m64"``) when ``$CC`` is what it found."""
    path = find_compiler()
    if path is None:
        return None
    words = shlex.split(os.environ.get("CC", ""))
    return [path, *words[1:]] if words and shutil.which(words[0]) == path else [path]


def cache_key(files: Mapping[str, str | bytes], compiler: Sequence[str], flags: Sequence[str],
              extra: Sequence[str] = ()) -> str:
    """A short hash of everything the built library depends on: sources, compiler, flags, platform."""
    real = os.path.realpath(compiler[0])
    try:
        st = os.stat(real)
        stamp = f"{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        stamp = "?"
    h = hashlib.sha256()
    for fname in sorted(files):
        text = files[fname]
        h.update(fname.encode() + b"\0" + (text if isinstance(text, bytes) else text.encode()) + b"\0")
    for part in (real, stamp, *compiler[1:], "|", *flags, "|", *extra, platform.machine(), sys.platform,
                 str(ctypes.sizeof(ctypes.c_void_p))):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:20]


def _warn(name: str, why: str) -> None:
    if name not in _WARNED:
        _WARNED.add(name)
        warnings.warn(f"rover-toolkit: native {name} unavailable ({why}); using the numpy code "
                      f"(same results, slower). Set ROVER_NATIVE=0 to silence this.",
                      RuntimeWarning, stacklevel=3)


class BuildError(RuntimeError):
    """The compiler ran and failed (a broken source or toolchain: no point retrying elsewhere)."""


def _compile(compiler: Sequence[str], files: Mapping[str, str | bytes], main: str, flags: Sequence[str],
             libs: Sequence[str], target: Path) -> None:
    """Compile ``files[main]`` (beside the other files) into ``target`` through a private build folder.

    Raises OSError when the directory is unusable, BuildError when the compiler fails.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".build-{target.stem}.", dir=target.parent))
    try:
        for fname, text in files.items():
            (work / fname).write_bytes(text if isinstance(text, bytes) else text.encode())
        tmp = work / "out.so"
        cmd = [*compiler, *flags, str(work / main), "-o", str(tmp), *libs]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.SubprocessError) as exc:
            raise BuildError(f"{compiler[0]}: {exc}") from exc
        if run.returncode != 0 or not tmp.exists():
            raise BuildError(f"{' '.join(cmd)} failed: {(run.stderr or run.stdout).strip()[-400:]}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)  # atomic: readers see no file or a whole one, never a partial one
    finally:
        shutil.rmtree(work, ignore_errors=True)


def default_directories() -> list[Path]:
    """The cache first; a private temporary directory when the cache is not writable."""
    user = os.getuid() if hasattr(os, "getuid") else "user"
    return [cache_dir(), Path(tempfile.gettempdir()) / f"rover-toolkit-native-{user}"]


def build_shared(stem: str, files: Mapping[str, str | bytes], main: str, flags: Sequence[str],
                 compiler: Sequence[str], load: Callable[[Path], T], libs: Sequence[str] = ("-lm",),
                 extra_key: Sequence[str] = (), directories: Sequence[Path] | None = None) -> T:
    """Build (unless cached) the shared library ``<stem>-<key>.so`` from `files` and `load` it.

    One builder for every C kernel of the toolkit (this package's LIDAR kernel and
    `toolkit.native_net`'s interpreter), so caching, atomic replacement and fallbacks are decided
    once. A cached file that does not load (corrupt, foreign) is rebuilt once; a directory that
    cannot be written moves on to the next. BuildError (the compiler failed) is raised at once;
    any other failure raises RuntimeError listing what was tried. `load` may raise its own error.
    """
    key = cache_key(files, compiler, [*flags, *libs], extra_key)
    errors = []
    for directory in (default_directories() if directories is None else directories):
        target = Path(directory) / f"{stem}-{key}.so"
        for attempt in range(2):
            if attempt or not target.exists():
                try:
                    _compile(compiler, files, main, flags, libs, target)
                except OSError as exc:  # directory not writable, disk full, ...
                    errors.append(f"{directory}: {exc}")
                    break
            try:
                return load(target)
            except OSError as exc:  # a corrupt or foreign cached file: rebuild it once
                errors.append(f"loading {target}: {exc}")
    raise RuntimeError("; ".join(errors))


def _build_and_load(name: str) -> ctypes.CDLL:
    compiler = compiler_command()
    if compiler is None:
        raise RuntimeError("no C compiler found (gcc, cc, clang or $CC)")
    source = (_HERE / f"{name}.c").read_bytes()
    return build_shared(name, {f"{name}.c": source}, f"{name}.c", FLAGS, compiler, lambda p: ctypes.CDLL(str(p)))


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


def load_with_includes(name: str, includes: Sequence[str] = (), python_api: bool = False) -> ctypes.CDLL | None:
    """Like `load`, for a kernel that ``#include``-s other sources of this folder (``includes``).

    Why: the batched engine's kernel (``batch_kernel.c``) includes ``lidar_kernel.c`` so that its
    batched scans run the very ``rl_scan`` of ``FastLidar``; the included files are part of the
    cache key, so a change to either rebuilds. ``python_api``: load with ``ctypes.PyDLL`` (the
    GIL stays held during calls), for kernels that call back into Python (pymunk's collision
    callbacks run inside ``cpSpaceStep``).
    """
    if not enabled():
        return None
    key = f"{name}+{'+'.join(includes)}{'/py' if python_api else ''}"
    with _LOCK:
        if key in _LOADED:
            return _LOADED[key]
        try:
            compiler = compiler_command()
            if compiler is None:
                raise RuntimeError("no C compiler found (gcc, cc, clang or $CC)")
            files = {f"{n}.c": (_HERE / f"{n}.c").read_bytes() for n in (name, *includes)}
            opener = ctypes.PyDLL if python_api else ctypes.CDLL
            lib: ctypes.CDLL | None = build_shared(name, files, f"{name}.c", FLAGS, compiler,
                                                   lambda p: opener(str(p)))
        except Exception as exc:  # any failure means: the caller's Python path
            _warn(name, str(exc))
            lib = None
        _LOADED[key] = lib
        return lib
