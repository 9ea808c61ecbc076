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
import re
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from codegen.interface import ExportFacts, manifest_view
from codegen.ir import Program
from codegen.render import interface, render

if TYPE_CHECKING:
    from codegen.numerics.render_modes import ModeSpec


def is_default_mode(spec: ModeSpec | None) -> bool:
    """float64 + libm: the genome compiler's own code, exact against neat-python on this libm."""
    return spec is None or (spec.numeric == "float64" and spec.math == "libm")


def render_files(program: Program, target: str, name: str = "controller",
                 spec: ModeSpec | None = None, facts: ExportFacts | None = None) -> dict[str, str]:
    """The target's source files for `spec` (None: float64/libm, exactly the compiler's `render`).

    `facts` (source, layout, output meaning) only change comments and macros, never the arithmetic.
    """
    if is_default_mode(spec):
        return render(program, target, name, facts=facts)
    from codegen.numerics.render_modes import render_c, render_micropython

    assert spec is not None
    if target == "c":
        return render_c(program, spec, name, facts)
    if target == "micropython":
        return render_micropython(program, spec, name, facts)
    raise ValueError(f"unknown target {target!r}")


def export_interface(program: Program, target: str, name: str = "controller", spec: ModeSpec | None = None,
                     facts: ExportFacts | None = None) -> dict[str, Any]:
    """The interface the rendered files describe (the manifest's `inputs`, `outputs`, `exactness`...)."""
    if spec is None:
        return interface(program, name, target, facts=facts)
    return interface(program, name, target, spec.numeric, spec.math, spec.frac_bits, facts)


def mode_manifest(spec: ModeSpec | None) -> dict[str, Any]:
    """The numeric-mode fields recorded in the manifest (so a build knows its API's value type)."""
    if spec is None:
        return {"numeric": "float64", "math": "libm"}
    out: dict[str, Any] = {"numeric": spec.numeric, "math": spec.math}
    if spec.numeric == "fixed":
        out.update({"frac_bits": spec.frac_bits, "table_bits": spec.table_bits})
    return out


class ExistingExport(ValueError):
    """`--out` already holds an export (or files the new one would overwrite) and `force` was not given."""


_EXPORT_FILE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}\Z")


def _manifest_files(path: Path) -> list[str] | None:
    """The file names a toolkit export manifest at `path` lists (itself included), None if it is not one."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != "rover-toolkit-export":
        return None
    names = list(doc.get("files") or {}) if isinstance(doc.get("files"), dict) else []
    return [n for n in names if isinstance(n, str)] + [path.name]


def check_out_dir(out_dir: Path, files: dict[str, str], force: bool) -> list[str]:
    """Refuse to clobber another export in `out_dir` unless `force`; return the old files to remove.

    Why: `toolkit export` used to overwrite silently (a float64 export replaced by fixed-point files
    with another function signature, with the old `portable_math.h` left beside them). A directory
    holds another export when it has a toolkit `*.manifest.json`, or any file the new export would
    overwrite. Other files (a firmware project's own sources) are neither refused nor touched. With
    `force`, the old manifests' files that the new export does not write are returned for removal
    -- only plain file names, only regular files, never anything outside `out_dir`.
    """
    out_dir = Path(out_dir)
    if not out_dir.exists():
        return []
    if not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir} exists and is not a directory")
    entries = {e.name: e for e in os.scandir(out_dir)}
    old: dict[str, list[str]] = {}
    for fname, entry in entries.items():
        if fname.endswith(".manifest.json") and entry.is_file(follow_symlinks=False):
            listed = _manifest_files(out_dir / fname)
            if listed is not None:
                old[fname] = listed
    clash = sorted(f for f in files if Path(f).parts and Path(f).parts[0] in entries)
    if (old or clash) and not force:
        what = f"another export ({', '.join(sorted(old))})" if old else f"files it would overwrite ({', '.join(clash[:3])})"
        raise ExistingExport(f"{out_dir} already holds {what}; pass --force to replace it, or choose another --out")
    stale = []
    for listed in old.values():
        for fname in listed:
            entry = entries.get(fname)
            if (fname not in files and _EXPORT_FILE.match(fname) and entry is not None
                    and entry.is_file(follow_symlinks=False) and fname not in stale):
                stale.append(fname)
    return sorted(stale)


def write_files_atomic(files: dict[str, str], out_dir: Path, remove: list[str] | tuple[str, ...] = ()) -> dict[str, Path]:
    """Write `files` (relative paths, sub-folders allowed) into `out_dir` all or nothing.

    Everything is written and fsynced in a temporary sibling first; then either that directory is
    renamed to `out_dir`, or each file is `os.replace`d into the existing `out_dir` (and the names in
    `remove`, an older export's leftovers from `check_out_dir`, are deleted after that).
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
            for fname in remove:
                if _EXPORT_FILE.match(fname) and fname not in files:
                    (out_dir / fname).unlink(missing_ok=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {fname: out_dir / fname for fname in files}


MANIFEST_VERSION = 2  # docs/manifest.md; 1 had no interface fields


def export_program(program: Program, target: str, out_dir: Path, name: str = "controller",
                   extra: dict[str, Any] | None = None, spec: ModeSpec | None = None,
                   facts: ExportFacts | None = None, force: bool = False) -> dict[str, Path]:
    """Render `program` for `target` (in numeric mode `spec`) into `out_dir` plus `<name>.manifest.json`.

    An `out_dir` that already holds an export (or files this one would overwrite) is refused with
    `ExistingExport` unless `force`; with `force` the old export's files that the new one does not
    write are removed, so no stale `portable_math.h` outlives a mode change.
    """
    files = render_files(program, target, name, spec, facts)
    iface = manifest_view(export_interface(program, target, name, spec, facts))
    manifest = {
        "format": "rover-toolkit-export",
        "manifest_version": MANIFEST_VERSION,
        "schema": "docs/manifest.md",
        "target": target,
        "name": name,
        **mode_manifest(spec),
        "value_type": iface.pop("value_type"),
        "exactness": iface.pop("exactness"),
        "toolkit_version": iface.pop("toolkit_version"),
        "source_sha256": iface["source"]["sha256"],
        "interface": {k: iface[k] for k in ("layout", "layout_note", "control_dt_s", "scenario", "output_note")},
        "inputs": iface["inputs"],
        "outputs": iface["outputs"],
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in files.items()},
        "reference": program.reference,
        "pruning": program.report.to_dict() if program.report else None,
        **(extra or {}),
    }
    files[f"{name}.manifest.json"] = json.dumps(manifest, indent=2, allow_nan=False) + "\n"
    stale = check_out_dir(out_dir, files, force)
    return write_files_atomic(files, out_dir, remove=stale)
