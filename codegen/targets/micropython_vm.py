"""Run generated MicroPython modules in the real MicroPython VM (WebAssembly port under Node).

Why a real VM: CPython running the generated module proves the source, not the target. MicroPython
has its own float formatting/parsing, its own libm (musl-derived: ``math.tanh(0.3)`` differs from
glibc's in the last bit) and 31-bit small ints. Values cross the VM boundary as IEEE bit patterns
(hex of ``struct.pack('<d', v)``) or exact ints, never as printed decimals.

Also compiles modules with ``mpy-cross`` (PyPI) and imports the ``.mpy`` in the VM, so the
bytecode path (constants serialised by mpy-cross, parsed by the VM) is checked as well.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import struct
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from codegen.targets.errors import TargetError

NPM_PACKAGE = "@micropython/micropython-webassembly-pyscript"
NPM_VERSION = "1.27.0"
_RUNNER = Path(__file__).with_name("mp_vm_runner.mjs")
_REPO_ROOT = Path(__file__).resolve().parents[2]


def package_dir() -> Path:
    """Directory of the installed npm package (repo-local ``node_modules`` or $ROVER_MICROPYTHON_VM)."""
    override = os.environ.get("ROVER_MICROPYTHON_VM")
    base = Path(override) if override else _REPO_ROOT / "node_modules" / NPM_PACKAGE
    return base


def available() -> bool:
    """True when Node and the npm package are installed (``npm ci`` at the repo root)."""
    return shutil.which("node") is not None and (package_dir() / "micropython.mjs").is_file()


def _require() -> None:
    if shutil.which("node") is None:
        raise TargetError("MicroPython VM needs Node.js ('node' not on PATH; Debian package nodejs)")
    if not (package_dir() / "micropython.mjs").is_file():
        raise TargetError(f"MicroPython VM not installed: run 'npm ci' in {_REPO_ROOT} "
                          f"(installs {NPM_PACKAGE}@{NPM_VERSION} into node_modules/)")


def run_script(script: str, files: dict[str, bytes | str] | None = None, *, heapsize: int = 8 << 20,
               timeout: float = 120.0) -> str:
    """Run ``script`` in a fresh VM with ``files`` (absolute VM paths) on its filesystem; return stdout.

    ``/lib`` is on the VM's ``sys.path``, so modules written there are importable.
    """
    _require()
    job = {
        "package": str(package_dir()),
        "heapsize": heapsize,
        "files": [{"path": p, "b64": base64.b64encode(d.encode() if isinstance(d, str) else d).decode()}
                  for p, d in (files or {}).items()],
        "script": script,
    }
    proc = subprocess.run(["node", str(_RUNNER)], input=json.dumps(job), capture_output=True, text=True,
                          timeout=timeout)
    if proc.returncode != 0:
        raise TargetError(f"MicroPython VM failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}")
    try:
        result = json.loads(proc.stdout)
    except json.JSONDecodeError as exc:
        raise TargetError(f"MicroPython VM gave no result: {proc.stdout[-500:]} {proc.stderr[-500:]}") from exc
    if result["error"]:
        raise TargetError(f"MicroPython raised: {result['error']}\n{result['stdout'][-2000:]}")
    return result["stdout"]


def compile_mpy(source: str, module_name: str = "controller") -> bytes:
    """Compile ``source`` to ``.mpy`` bytecode with mpy-cross (PyPI ``mpy-cross``)."""
    try:
        import mpy_cross  # noqa: PLC0415 - optional tool, imported when used
    except ImportError as exc:  # pragma: no cover - declared dependency
        raise TargetError("mpy-cross not installed (pip install mpy-cross)") from exc
    with tempfile.TemporaryDirectory(prefix="rover-mpy-") as tmp:
        src = Path(tmp) / f"{module_name}.py"
        out = Path(tmp) / f"{module_name}.mpy"
        src.write_text(source)
        proc = mpy_cross.run(str(src), "-o", str(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        stdout, stderr = proc.communicate(timeout=60)
        if proc.returncode != 0 or not out.is_file():
            raise TargetError(f"mpy-cross failed: {stderr.decode(errors='replace')}")
        return out.read_bytes()


def vm_version() -> str:
    """``sys.implementation`` of the VM, e.g. "micropython 1.27.0 (mpy 774)"."""
    out = run_script("import sys\nv=sys.implementation\nprint(v.name, '.'.join(str(i) for i in v.version[:3]),"
                     " getattr(v, '_mpy', 0))")
    name, ver, mpy = out.split()
    return f"{name} {ver} (mpy {mpy})"


@dataclass(frozen=True)
class VMRun:
    """Outputs of a module run in the VM; ``heap_bytes`` is set when allocation was measured."""

    outputs: list[list[list[float]]] | list[list[list[int]]]
    heap_bytes: int | None = None


def _hex64(v: float) -> str:
    return struct.pack("<d", v).hex()


_DRIVER = """
import sys, struct, binascii, gc
if '/lib' not in sys.path:
    sys.path.append('/lib')
import {module} as _M
_fixed = {fixed}
_f = open('/inputs.txt')
_out = []
for _line in _f:
    _line = _line.strip()
    if _line == 'RESET':
        _M.reset()
        print('T')
        continue
    if not _line:
        continue
    _w = _line.split(' ')
    if _fixed:
        _x = [int(_t) for _t in _w]
    else:
        _x = [struct.unpack('<d', binascii.unhexlify(_t))[0] for _t in _w]
    _y = _M.activate(_x)
    if _fixed:
        print('R ' + ' '.join(str(_v) for _v in _y))
    else:
        print('R ' + ' '.join(binascii.hexlify(struct.pack('<d', _v)).decode() for _v in _y))
_f.close()
"""

_ALLOC_PROBE = """
if _fixed and hasattr(_M, 'activate_into'):
    _M.reset()
    _o = [0] * _M.NUM_OUTPUTS
    _x = [int(_t) for _t in _w]
    _M.activate_into(_x, _o)
    gc.collect()
    gc.disable()
    _a0 = gc.mem_alloc()
    _i = 0
    while _i < 20:
        _M.activate_into(_x, _o)
        _i += 1
    _a1 = gc.mem_alloc()
    gc.enable()
    print('H', _a1 - _a0)
"""


def run_traces(module_source: str | bytes, traces: Sequence[Sequence[Sequence[float]]] |
               Sequence[Sequence[Sequence[int]]], *, fixed: bool = False, module_name: str = "controller",
               mpy: bool = False, measure_alloc: bool = False) -> VMRun:
    """Run each trace (a list of input vectors, ``reset()`` first) through ``activate`` in the VM.

    ``module_source`` is Python text, or ``.mpy`` bytes when ``mpy`` is true (see ``compile_mpy``).
    Floats go in and come out as exact bit patterns; fixed-point values as ints. With
    ``measure_alloc`` (fixed mode) the heap growth of 20 ``activate_into`` calls with the GC
    disabled is returned: 0 proves that no intermediate left the small-int range.
    """
    lines: list[str] = []
    for trace in traces:
        lines.append("RESET")
        for vec in trace:
            lines.append(" ".join(str(int(v)) for v in vec) if fixed else " ".join(_hex64(float(v)) for v in vec))
    ext = "mpy" if mpy else "py"
    files: dict[str, bytes | str] = {f"/lib/{module_name}.{ext}": module_source, "/inputs.txt": "\n".join(lines) + "\n"}
    script = _DRIVER.format(module=module_name, fixed=bool(fixed))
    if measure_alloc:
        script += _ALLOC_PROBE
    out = run_script(script, files)
    result: list[list[list[float]]] = []
    heap: int | None = None
    for line in out.splitlines():
        if line == "T":
            result.append([])
        elif line.startswith("R"):
            words = line.split()[1:]
            if fixed:
                result[-1].append([int(w) for w in words])  # type: ignore[list-item]
            else:
                result[-1].append([struct.unpack("<d", bytes.fromhex(w))[0] for w in words])
        elif line.startswith("H "):
            heap = int(line.split()[1])
        elif line.strip():
            raise TargetError(f"unexpected VM output: {line[:200]}")
    return VMRun(result, heap)  # type: ignore[arg-type]
