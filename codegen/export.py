"""Write rendered target files to a directory without ever leaving half an export behind.

Why: firmware builds pick up whatever is in the output directory. Everything is rendered in memory
first, written into a temporary directory beside the destination, and only then moved into place
(one `os.rename` when the destination does not exist yet, otherwise one `os.replace` per file, each
atomic), so an error or an interrupt leaves either the old files or the new ones.

The numeric modes (docs/numerics.md) go through the same path: `render_files` picks the genome
compiler's renderer for float64/libm (the default, unchanged) and `codegen.numerics.render_modes`
otherwise; board projects (`toolkit export --project`) are written with `write_files_atomic` too.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from codegen.ir import Program
from codegen.render import render

if TYPE_CHECKING:
    from codegen.numerics.render_modes import ModeSpec


def is_default_mode(spec: ModeSpec | None) -> bool:
    """float64 + libm: the genome compiler's own code, exact against neat-python on this libm."""
    return spec is None or (spec.numeric == "float64" and spec.math == "libm")


def render_files(program: Program, target: str, name: str = "controller",
                 spec: ModeSpec | None = None) -> dict[str, str]:
    """The target's source files for `spec` (None: float64/libm, exactly the compiler's `render`)."""
    if is_default_mode(spec):
        return render(program, target, name)
    from codegen.numerics.render_modes import render_c, render_micropython

    assert spec is not None
    if target == "c":
        return render_c(program, spec, name)
    if target == "micropython":
        return render_micropython(program, spec, name)
    raise ValueError(f"unknown target {target!r}")


def mode_manifest(spec: ModeSpec | None) -> dict[str, Any]:
    """The numeric-mode fields recorded in the manifest (so a build knows its API's value type)."""
    if spec is None:
        return {"numeric": "float64", "math": "libm"}
    out: dict[str, Any] = {"numeric": spec.numeric, "math": spec.math}
    if spec.numeric == "fixed":
        out.update({"frac_bits": spec.frac_bits, "table_bits": spec.table_bits})
    return out


def write_files_atomic(files: dict[str, str], out_dir: Path) -> dict[str, Path]:
    """Write `files` (relative paths, sub-folders allowed) into `out_dir` all or nothing.

    Everything is written and fsynced in a temporary sibling first; then either that directory is
    renamed to `out_dir`, or each file is `os.replace`d into the existing `out_dir`.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir} exists and is not a directory")
    for fname in files:
        if Path(fname).is_absolute() or ".." in Path(fname).parts:
            raise ValueError(f"refusing to write {fname!r} outside {out_dir}")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        for fname, text in files.items():
            path = tmp / fname
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        if not out_dir.exists():
            os.rename(tmp, out_dir)
        else:
            for fname in files:
                (out_dir / fname).parent.mkdir(parents=True, exist_ok=True)
                os.replace(tmp / fname, out_dir / fname)
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {fname: out_dir / fname for fname in files}


def export_program(program: Program, target: str, out_dir: Path, name: str = "controller",
                   extra: dict[str, Any] | None = None, spec: ModeSpec | None = None) -> dict[str, Path]:
    """Render `program` for `target` (in numeric mode `spec`) into `out_dir` plus `<name>.manifest.json`."""
    files = render_files(program, target, name, spec)
    manifest = {
        "format": "rover-toolkit-export",
        "target": target,
        "name": name,
        **mode_manifest(spec),
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in files.items()},
        "reference": program.reference,
        "pruning": program.report.to_dict() if program.report else None,
        **(extra or {}),
    }
    files[f"{name}.manifest.json"] = json.dumps(manifest, indent=2) + "\n"
    return write_files_atomic(files, out_dir)
