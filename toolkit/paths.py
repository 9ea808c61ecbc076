"""Output paths checked before the work that fills them starts.

Why: an evaluation, a verification or a SITL run can take minutes; finding out afterwards that
`--report` names a directory or an unwritable folder loses the whole result. Each command checks
its output paths first with these, so a bad path is one line and exit 2 before anything runs.
"""

from __future__ import annotations

import os
from pathlib import Path

from toolkit.errors import ToolkitError

__all__ = ["writable_file", "writable_dir"]


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def writable_file(path: str | os.PathLike[str] | None, what: str) -> Path | None:
    """`path` as a `Path` if a file can be written there (it or its nearest existing folder is writable)."""
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise ToolkitError(f"{what} {p} is a directory, not a file")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise ToolkitError(f"{what} {p} is not writable")
        return p
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise ToolkitError(f"{what} {p}: {base} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ToolkitError(f"{what} {p}: cannot create files in {base}")
    return p


def writable_dir(path: str | os.PathLike[str] | None, what: str) -> Path | None:
    """`path` as a `Path` if it is (or can be created as) a writable directory."""
    if path is None:
        return None
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ToolkitError(f"{what} {p} exists and is not a directory")
    base = p if p.exists() else _nearest_existing(p.parent)
    if not base.is_dir():
        raise ToolkitError(f"{what} {p}: {base} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ToolkitError(f"{what} {p}: {base} is not writable")
    return p
