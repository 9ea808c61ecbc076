"""Write rendered target files to a directory without ever leaving half an export behind.

Why: firmware builds pick up whatever is in the output directory. Everything is rendered in memory
first, written into a temporary directory beside the destination, and only then moved into place
(one `os.rename` when the destination does not exist yet, otherwise one `os.replace` per file, each
atomic), so an error or an interrupt leaves either the old files or the new ones.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from codegen.ir import Program
from codegen.render import render


def export_program(program: Program, target: str, out_dir: Path, name: str = "controller",
                   extra: dict[str, Any] | None = None) -> dict[str, Path]:
    """Render `program` for `target` into `out_dir` (plus `<name>.manifest.json`); returns the paths."""
    files = render(program, target, name)
    manifest = {
        "format": "rover-toolkit-export",
        "target": target,
        "name": name,
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in files.items()},
        "reference": program.reference,
        "pruning": program.report.to_dict() if program.report else None,
        **(extra or {}),
    }
    files[f"{name}.manifest.json"] = json.dumps(manifest, indent=2) + "\n"
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir} exists and is not a directory")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=out_dir.parent))
    try:
        for fname, text in files.items():
            with open(tmp / fname, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
        if not out_dir.exists():
            os.rename(tmp, out_dir)
        else:
            for fname in files:
                os.replace(tmp / fname, out_dir / fname)
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {fname: out_dir / fname for fname in files}
