"""Ready-to-build firmware projects around a rendered controller (``toolkit export --project DIR``).

Why generated: a user should go from a verified genome to firmware without writing glue. The
project holds the controller sources (any numeric mode), a control loop (``main.c``) that talks to
the robot through a four-function HAL (``hal.h``), a Makefile, and, for microcontroller boards,
an Arduino sketch folder and a PlatformIO ``platformio.ini``. The host project builds and runs on
the development machine: it reads sensor lines on stdin and prints ``v omega`` lines.
"""

from __future__ import annotations

from pathlib import Path

from codegen.ir import Program
from codegen.numerics.render_modes import ModeSpec, render_c
from codegen.targets.errors import TargetError
from codegen.templating import TEMPLATE_ROOT, render

BOARDS = ("host", "cortex-m4", "cortex-m0", "avr")
_PIO = {"cortex-m4": ("ststm32", "nucleo_f401re", "nucleo_f401re"),
        "cortex-m0": ("ststm32", "nucleo_f030r8", "nucleo_f030r8"),
        "avr": ("atmelavr", "uno", "uno")}


def project_files(program: Program, spec: ModeSpec, board: str, name: str = "controller") -> dict[str, str]:
    """Every file of the project for ``board``, rendered in memory (relative path -> text)."""
    if board not in BOARDS:
        raise TargetError(f"unknown board {board!r} for a project (choose from {', '.join(BOARDS)})")
    if board == "avr" and spec.numeric != "fixed":
        raise TargetError("the AVR project needs --numeric fixed (ATmega328P has no FPU; double is 32-bit there)")
    controller = render_c(program, spec, name)
    from codegen.targets.cortex_m import BOARD_FLAGS

    ctx = {"name": name, "NAME": name.upper(), "board": board, "mode": spec.label(), "numeric": spec.numeric,
           "cpu_flags": " ".join(BOARD_FLAGS.get(board, ())),
           "T": spec.ctype, "value_doc": {"fixed": f"Q{31 - spec.frac_bits}.{spec.frac_bits} integers",
                                          "float32": "floats", "float64": "doubles"}[spec.numeric]}
    files: dict[str, str] = dict(controller)
    files["hal.h"] = render("boards/project/hal.h.j2", **ctx)
    files["main.c"] = render("boards/project/main.c.j2", **ctx)
    files["Makefile"] = render("boards/project/Makefile.j2", **ctx)
    if board == "host":
        files["hal_host.c"] = render("boards/project/hal_host.c.j2", **ctx)
    else:
        files["hal_mcu.c"] = render("boards/project/hal_mcu.c.j2", **ctx)
        platform, pio_board, env = _PIO[board]
        files["platformio.ini"] = render("boards/project/platformio.ini.j2", pio_platform=platform,
                                         pio_board=pio_board, pio_env=env, **ctx)
        sketch = f"arduino/{name}/"
        files[sketch + f"{name}.ino"] = render("boards/project/sketch.ino.j2", **ctx)
        for fname, text in controller.items():
            files[sketch + fname] = text
    if board in BOARD_FLAGS:  # the Cortex-M boards: the same startup (FPU enabled only where there is one)
        for fname in ("startup.c", "link.ld"):
            files[fname] = (TEMPLATE_ROOT / "boards" / "cortex_m" / fname).read_text()
    return files


def write_project(program: Program, spec: ModeSpec, board: str, out_dir: Path, name: str = "controller") -> list[Path]:
    """Write the project for ``board`` into ``out_dir`` atomically; returns the files written.

    Rendered in memory and moved into place through a temporary sibling directory
    (``codegen.export.write_files_atomic``), so a failure never leaves half a project.
    """
    from codegen.export import write_files_atomic

    files = project_files(program, spec, board, name)
    return list(write_files_atomic(files, Path(out_dir)).values())
