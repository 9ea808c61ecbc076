"""Build and run C on the host with the system compilers.

Why here: every numeric mode is checked by compiling the generated C with gcc and clang at several
optimisation levels under the flags users are told to use (``-std=c99 -ffp-contract=off``) and
comparing bit patterns with the Python reference; this module is that one build-and-run step.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

from codegen.targets.errors import TargetError

STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off")


def available_compilers() -> list[str]:
    """The C compilers of the host among gcc and clang."""
    return [cc for cc in ("gcc", "clang") if shutil.which(cc)]


def build(files: dict[str, str], main_sources: Sequence[str], out_dir: Path, *, cc: str = "gcc",
          opt: str = "-O2", extra_flags: Sequence[str] = (), exe: str = "prog") -> Path:
    """Write ``files`` into ``out_dir`` and compile ``main_sources`` (names in files) to ``exe``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out_dir / name).write_text(text)
    exe_path = out_dir / exe
    cmd = [cc, *STRICT_FLAGS, opt, *extra_flags, "-I", str(out_dir),
           *[str(out_dir / s) for s in main_sources], "-o", str(exe_path), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise TargetError(f"{cc} failed ({' '.join(cmd)}):\n{proc.stderr}")
    return exe_path


def run(exe: Path, stdin: str, timeout: float = 60.0) -> str:
    """Run a built program with ``stdin``, returning stdout (raises on a non-zero exit)."""
    proc = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise TargetError(f"{exe} exited {proc.returncode}: {proc.stderr}")
    return proc.stdout


def build_and_run(files: dict[str, str], main_sources: Sequence[str], stdin: str, *, cc: str = "gcc",
                  opt: str = "-O2", extra_flags: Sequence[str] = ()) -> str:
    """Compile in a temporary directory and run once."""
    with tempfile.TemporaryDirectory(prefix="rover-host-") as tmp:
        exe = build(files, main_sources, Path(tmp), cc=cc, opt=opt, extra_flags=extra_flags)
        return run(exe, stdin)
