"""Cross-compile controllers for Cortex-M and AVR; execute Cortex-M ELFs in Unicorn.

Why emulate: "verified" should mean verified on the target's instruction set, FPU and soft-float
library (libgcc's double routines on an M4F, no FPU at all on an M0). The harness is linked with a
tiny startup (``firmware_templates/boards/cortex_m``); the host writes inputs into a RAM section
that the startup never touches, runs from the reset vector to ``harness_done`` and reads outputs
back, so no semihosting or UART model is needed. The same run counts instructions per
``<name>_activate`` call (Unicorn code hook) and the stack it uses (SP low-water mark, and a
painted-stack high-water mark for the whole program).

Boards: ``cortex-m4`` (M4F: ``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16``),
``cortex-m0`` (``-mcpu=cortex-m0 -mthumb``, soft float; meant for fixed point). AVR ATmega328P is
build-and-size only (``avr_build``).

Double arithmetic is in software on both boards (the M4F's FPU is single precision). Float64
sources carry ``rover_softdouble.c`` (correctly rounded add/sub whose definitions replace
libgcc's, which misrounds some subtractions on the M4; docs/numerics.md), and their
``portable_math.h`` holds a copy for these cores; ``build(..., softdouble=False)`` or ``ROVER_LIBGCC_DOUBLE=1`` leaves
it out, to show the old behaviour.

RAM: the verification ELF is linked with the RAM size of the board's real part (``BOARD_PARTS``:
STM32F401RE 96 KiB, STM32F030R8 8 KiB), and the harness arrays are sized to what is left of it, so a
trace longer than they hold runs in chunks (the controller's state carries over between them).
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from codegen.targets.errors import TargetError
from codegen.templating import TEMPLATE_ROOT, render

BOARD_FLAGS: dict[str, tuple[str, ...]] = {
    "cortex-m4": ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"),
    "cortex-m0": ("-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft"),
}
COMMON_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-ffunction-sections",
                "-fdata-sections", "-fno-common")
AVR_FLAGS = ("-mmcu=atmega328p", "-std=c99", "-Os", "-Wall", "-Wextra", "-Werror", "-ffunction-sections",
             "-fdata-sections")
_BOARD_DIR = TEMPLATE_ROOT / "boards" / "cortex_m"
FLASH_BASE, FLASH_SIZE = 0x00000000, 1 << 20
RAM_BASE, RAM_SIZE = 0x20000000, 256 << 10
SCS_BASE, SCS_SIZE = 0xE000E000, 0x1000
_PAINT = 0xA5
# The part each board stands for (the PlatformIO env of its project): name, flash base, flash and
# RAM bytes. Verification builds use its RAM size (flash stays the emulator's 1 MiB at 0, so the
# footprint of a too-big controller can still be measured).
BOARD_PARTS: dict[str, tuple[str, int, int, int]] = {
    "cortex-m4": ("STM32F401RE", 0x08000000, 512 << 10, 96 << 10),
    "cortex-m0": ("STM32F030R8", 0x08000000, 64 << 10, 8 << 10),
}
# RAM kept free for the stack (and newlib's few static bytes) when sizing the harness arrays
STACK_RESERVE: dict[str, int] = {"cortex-m4": 8 << 10, "cortex-m0": 1536}
SOFTDOUBLE_FILE = "rover_softdouble.c"
SOFTDOUBLE_SOURCE = TEMPLATE_ROOT / "numerics" / SOFTDOUBLE_FILE


def softdouble_default() -> bool:
    """Whether builds link the toolkit's double add/sub (default) or libgcc's (``ROVER_LIBGCC_DOUBLE=1``).

    Why an environment switch: ``toolkit verify --board`` must be shown to fail on the old
    behaviour, and the command line is not this module's to extend.
    """
    return os.environ.get("ROVER_LIBGCC_DOUBLE", "") not in ("1", "yes", "true")


def toolchain_id(board: str) -> str:
    """The compiler's version line and the hash of the libgcc it links for ``board`` (cache keys)."""
    import hashlib

    if shutil.which("arm-none-eabi-gcc") is None:
        return "none"
    ver = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    lib = subprocess.run(["arm-none-eabi-gcc", *BOARD_FLAGS[board], "-print-libgcc-file-name"], capture_output=True,
                         text=True).stdout.strip()
    digest = hashlib.sha256(Path(lib).read_bytes()).hexdigest()[:16] if lib and Path(lib).is_file() else "?"
    return f"{ver} libgcc {digest}"


def link_script(board: str) -> str:
    """``link.ld`` with the RAM length of ``board``'s real part (the emulator's flash map kept)."""
    text = (_BOARD_DIR / "link.ld").read_text()
    old = "RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 256K"
    if old not in text:
        raise TargetError("boards/cortex_m/link.ld: RAM line not found (template changed?)")
    return text.replace(old, f"RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = {BOARD_PARTS[board][3] >> 10}K")


def toolchain_available(board: str = "cortex-m4") -> bool:
    """True when the cross compiler for ``board`` is on PATH (and Unicorn imports, for Cortex-M)."""
    if board == "avr":
        return shutil.which("avr-gcc") is not None
    if shutil.which("arm-none-eabi-gcc") is None:
        return False
    try:
        import elftools  # noqa: F401
        import unicorn  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class Footprint:
    """Bytes of one object/program: flash = text (incl. rodata) + data; RAM = data + bss."""

    text: int
    data: int
    bss: int

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss


def size_of(path: Path, tool: str = "arm-none-eabi-size") -> Footprint:
    """Berkeley ``size`` of an object or ELF."""
    proc = subprocess.run([tool, "-B", str(path)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise TargetError(f"{tool} failed: {proc.stderr}")
    text, data, bss = (int(x) for x in proc.stdout.splitlines()[1].split()[:3])
    return Footprint(text, data, bss)


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise TargetError(f"{cmd[0]} failed:\n{' '.join(cmd)}\n{proc.stderr}")


@dataclass
class Build:
    """A linked harness ELF plus the controller's own footprint."""

    board: str
    elf: Path
    controller_object: Footprint  # controller.o alone
    linked_delta: Footprint  # harness ELF minus the same harness without the controller
    symbols: dict[str, tuple[int, int]] = field(default_factory=dict)  # name -> (address, size)
    ctype: str = "double"
    softdouble: bool = False  # rover_softdouble.c linked (replacing libgcc's double add/sub)
    ram_note: str = ""  # set when one step does not fit the part's RAM and the emulator's map was used


def harness_capacity(board: str, num_inputs: int, num_outputs: int, width: int, static_ram: int,
                     ram: int | None = None) -> int:
    """Steps the harness arrays can hold in ``board``'s real RAM (or ``ram`` bytes) next to ``static_ram``
    bytes and the stack."""
    per_step = 1 + width * (max(num_inputs, 1) + max(num_outputs, 1))
    free = (ram or BOARD_PARTS[board][3]) - STACK_RESERVE[board] - static_ram - 64  # 64: harness_steps, alignment
    cap = free // per_step
    if cap < 1:
        part, _f0, _flash, ram = BOARD_PARTS[board]
        raise TargetError(f"one step of {num_inputs} inputs and {num_outputs} outputs ({per_step} B) does not fit "
                          f"{board}'s RAM ({part}: {ram >> 10} KiB, {static_ram} B static, "
                          f"{STACK_RESERVE[board]} B kept for the stack)")
    return cap


def build(files: dict[str, str], board: str, out_dir: Path, *, ctype: str, name: str = "controller",
          max_steps: int = 256, opt: str = "-O2", softdouble: bool | None = None) -> Build:
    """Cross-compile ``files`` (controller sources) with the harness and startup for ``board``.

    The harness holds ``max_steps`` steps or, when fewer fit the board's real RAM, as many as fit
    (``run`` feeds longer traces in chunks). Float64 sources carry ``rover_softdouble.c`` (in
    ``portable_math.h``) on these cores; ``softdouble`` False (default: ``softdouble_default()``) compiles it with
    ``-DROVER_LIBGCC_DOUBLE``, so libgcc's add/sub are linked instead.
    """
    if board not in BOARD_FLAGS:
        raise TargetError(f"unknown board {board!r} (choose from {', '.join(BOARD_FLAGS)})")
    if shutil.which("arm-none-eabi-gcc") is None:
        raise TargetError("arm-none-eabi-gcc not found (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    use_sd = (softdouble_default() if softdouble is None else softdouble) and SOFTDOUBLE_FILE in files
    out_dir.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (out_dir / fname).write_text(text)
    cc = "arm-none-eabi-gcc"
    flags = [*BOARD_FLAGS[board], *[f for f in COMMON_FLAGS if f != "-O2"], opt, "-I", str(out_dir)]
    ldflags = ["--specs=nano.specs", "--specs=nosys.specs", "-nostartfiles", "-Wl,--gc-sections",
               "-T", str(out_dir / "link.ld")]
    ctrl_o = out_dir / f"{name}.o"
    # float64 sources carry rover_softdouble.c in portable_math.h on these cores; -DROVER_LIBGCC_DOUBLE leaves it out
    old_double = [] if use_sd or SOFTDOUBLE_FILE not in files else ["-DROVER_LIBGCC_DOUBLE"]
    _run([cc, *flags, *old_double, "-c", str(out_dir / f"{name}.c"), "-o", str(ctrl_o)])
    ctrl = size_of(ctrl_o)
    width = _FMT[ctype][1]
    header = (out_dir / f"{name}.h").read_text()
    ni, no = (_header_count(header, name, k) for k in ("INPUTS", "OUTPUTS"))
    note = ""
    try:
        cap = harness_capacity(board, ni, no, width, ctrl.ram)
        (out_dir / "link.ld").write_text(link_script(board))
    except TargetError as exc:  # still run it, in the emulator's 256 KiB, and say so
        cap = harness_capacity(board, ni, no, width, ctrl.ram, RAM_SIZE)
        (out_dir / "link.ld").write_text((_BOARD_DIR / "link.ld").read_text())
        note = f"{exc}; linked with the emulator's {RAM_SIZE >> 10} KiB of RAM instead"
    cap = min(max(max_steps, 1), cap)
    (out_dir / "harness.c").write_text(render("boards/cortex_m/harness_mcu.c.j2", name=name, NAME=name.upper(),
                                              T=ctype, max_steps=cap))
    objs = [ctrl_o]
    for src, obj in ((out_dir / "harness.c", out_dir / "harness.o"), (_BOARD_DIR / "startup.c", out_dir / "startup.o")):
        _run([cc, *flags, "-c", str(src), "-o", str(obj)])
        objs.append(obj)
    _run([cc, *flags, "-DHARNESS_BASELINE", "-c", str(out_dir / "harness.c"), "-o", str(out_dir / "base.o")])
    elf = out_dir / "harness.elf"
    base = out_dir / "baseline.elf"
    _run([cc, *flags, *ldflags, *map(str, objs), "-o", str(elf), "-lm"])
    _run([cc, *flags, *ldflags, str(out_dir / "base.o"), str(objs[2]), "-o", str(base), "-lm"])
    full, zero = size_of(elf), size_of(base)
    delta = Footprint(full.text - zero.text, full.data - zero.data, full.bss - zero.bss)
    return Build(board, elf, ctrl, delta, _symbols(elf), ctype, use_sd, note)


def _header_count(header: str, name: str, what: str) -> int:
    import re

    m = re.search(rf"#define\s+{name.upper()}_NUM_{what}\s+(\d+)", header)
    if not m:
        raise TargetError(f"{name}.h: {name.upper()}_NUM_{what} not found")
    return int(m.group(1))


def _symbols(elf: Path) -> dict[str, tuple[int, int]]:
    from elftools.elf.elffile import ELFFile
    from elftools.elf.sections import SymbolTableSection

    out: dict[str, tuple[int, int]] = {}
    with elf.open("rb") as fh:
        ef = ELFFile(fh)
        for sec in ef.iter_sections():
            if isinstance(sec, SymbolTableSection):
                for sym in sec.iter_symbols():
                    if sym.name and sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT", "STT_NOTYPE"):
                        out[sym.name] = (sym["st_value"], sym["st_size"])
    return out


def _segments(elf: Path) -> list[tuple[int, bytes]]:
    from elftools.elf.elffile import ELFFile

    segs = []
    with elf.open("rb") as fh:
        ef = ELFFile(fh)
        for seg in ef.iter_segments():
            if seg["p_type"] == "PT_LOAD" and seg["p_filesz"]:
                segs.append((seg["p_paddr"], seg.data()))
    return segs


@dataclass
class RunResult:
    """Outputs (raw words per step) and measurements of one emulated run."""

    outputs: list[list[Any]]
    instructions_per_call: list[int]
    stack_activate: int  # bytes below SP-at-entry used inside <name>_activate
    stack_total: int  # painted-stack high-water mark of the whole run
    total_instructions: int


_FMT = {"double": ("<d", 8), "float": ("<f", 4), "int32_t": ("<i", 4)}


def run(b: Build, traces: Sequence[Sequence[Sequence[Any]]], num_inputs: int, num_outputs: int, *,
        name: str = "controller", count: bool = True, max_instructions: int = 200_000_000) -> list[RunResult]:
    """Execute ``traces`` (each: reset, then one activate per vector) in Unicorn; one result per trace.

    A trace longer than the harness arrays runs in chunks in the same emulation (no reset in
    between), so any genome whose controller and one step of inputs fit the board's RAM verifies.
    """
    sym = b.symbols
    for need in ("harness_steps", "harness_reset", "harness_in", "harness_out", "harness_chunk_done",
                 "Reset_Handler", f"{name}_activate", "_estack", "_ebss"):
        if need not in sym:
            raise TargetError(f"symbol {need} missing from {b.elf}")
    return [_run_one(b, trace, num_inputs, num_outputs, name, count, max_instructions) for trace in traces]


def _new_uc(b: Build) -> Any:
    """A Unicorn instance for ``b``'s core with the emulator's flash, RAM and SCS mapped and the ELF loaded."""
    from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
    from unicorn.arm_const import UC_CPU_ARM_CORTEX_M0, UC_CPU_ARM_CORTEX_M4

    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4 if b.board == "cortex-m4" else UC_CPU_ARM_CORTEX_M0)
    uc.mem_map(FLASH_BASE, FLASH_SIZE)
    uc.mem_map(RAM_BASE, RAM_SIZE)
    uc.mem_map(SCS_BASE, SCS_SIZE)  # CPACR lives here: the startup enables the FPU through it
    for addr, data in _segments(b.elf):
        uc.mem_write(addr, data)
    return uc


def _run_one(b: Build, trace: Sequence[Sequence[Any]], num_inputs: int, num_outputs: int, name: str, count: bool,
             max_instructions: int) -> RunResult:
    from unicorn import UC_HOOK_CODE, UcError
    from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_PC, UC_ARM_REG_SP

    fmt, width = _FMT[b.ctype]
    sym = b.symbols
    cap = sym["harness_reset"][1]
    uc = _new_uc(b)
    stack_top = sym["_estack"][0]
    stack_floor = sym["_heap_start"][0] if "_heap_start" in sym else sym["_ebss"][0] + 0x4000
    uc.mem_write(stack_floor, bytes([_PAINT]) * (stack_top - stack_floor))
    ni, no = max(num_inputs, 1), max(num_outputs, 1)
    counts: list[int] = []
    state = {"on": False, "ret": 0, "n": 0, "sp0": 0, "spmin": 0, "total": 0}
    act = sym[f"{name}_activate"][0] & ~1

    def hook(u: Any, address: int, size: int, user: Any) -> None:
        state["total"] += 1
        if state["on"]:
            if address == state["ret"]:
                state["on"] = False
                counts.append(state["n"])
            else:
                state["n"] += 1
                sp = u.reg_read(UC_ARM_REG_SP)
                if sp < state["spmin"]:
                    state["spmin"] = sp
        elif address == act:
            state["on"] = True
            state["ret"] = u.reg_read(UC_ARM_REG_LR) & ~1
            state["n"] = 1
            state["sp0"] = state["spmin"] = u.reg_read(UC_ARM_REG_SP)

    if count:
        uc.hook_add(UC_HOOK_CODE, hook)
    uc.reg_write(UC_ARM_REG_SP, stack_top)
    done = sym["harness_chunk_done"][0] & ~1
    outs: list[list[Any]] = []
    start = sym["Reset_Handler"][0] | 1
    chunks = [trace[k:k + cap] for k in range(0, len(trace), cap)] or [trace]
    for ci, chunk in enumerate(chunks):
        steps = len(chunk)
        uc.mem_write(sym["harness_steps"][0], struct.pack("<I", steps))
        if steps:
            uc.mem_write(sym["harness_reset"][0], bytes([1 if ci == 0 else 0] + [0] * (steps - 1)))
            uc.mem_write(sym["harness_in"][0], b"".join(struct.pack(fmt, v) for vec in chunk
                                                         for v in (list(vec) + [0] * (ni - len(vec)))))
        try:
            uc.emu_start(start, done, count=max_instructions)
        except UcError as exc:
            raise TargetError(f"Unicorn fault at pc=0x{uc.reg_read(UC_ARM_REG_PC):08x}: {exc}") from exc
        pc = uc.reg_read(UC_ARM_REG_PC)
        if pc != done:
            raise TargetError(f"emulation stopped at 0x{pc:08x}, not harness_chunk_done (instruction limit?)")
        raw = bytes(uc.mem_read(sym["harness_out"][0], steps * no * width))
        outs += [[struct.unpack_from(fmt, raw, (i * no + j) * width)[0] for j in range(num_outputs)]
                 for i in range(steps)]
        start = uc.reg_read(UC_ARM_REG_LR) | 1  # resume in main, after the call
    stack = bytes(uc.mem_read(stack_floor, stack_top - stack_floor))
    used = next((i for i, c in enumerate(stack) if c != _PAINT), len(stack))
    if used == 0:
        raise TargetError(f"the stack overflowed the {stack_top - stack_floor} B left in {b.board}'s RAM")
    return RunResult(outs, counts, state["sp0"] - state["spmin"] if counts else 0,
                     (stack_top - stack_floor) - used, state["total"])


def avr_build(files: dict[str, str], out_dir: Path, name: str = "controller") -> Footprint:
    """Compile and link the (fixed-point) controller for ATmega328P with avr-gcc and return its size.

    Linked (with a main that calls it) because on AVR const data lands in RAM unless it is in
    PROGMEM: only the linked image shows the real RAM use.
    """
    if shutil.which("avr-gcc") is None:
        raise TargetError("avr-gcc not found (Debian: gcc-avr avr-libc)")
    out_dir.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (out_dir / fname).write_text(text)
    main = out_dir / "avr_main.c"
    buffers = (f'#include "{name}.h"\n'
               f"static volatile int32_t in_[{name.upper()}_NUM_INPUTS > 0 ? {name.upper()}_NUM_INPUTS : 1];\n"
               f"int32_t out_[{name.upper()}_NUM_OUTPUTS > 0 ? {name.upper()}_NUM_OUTPUTS : 1];\n")
    main.write_text(buffers + f"int main(void) {{ {name}_reset(); {name}_activate((const int32_t *)in_, out_); "
                    f"return (int)out_[0]; }}\n")
    elf, base = out_dir / f"{name}.avr.elf", out_dir / "avr_base.elf"
    (out_dir / "avr_base.c").write_text(buffers + "int main(void) { out_[0] = in_[0]; return (int)out_[0]; }\n")
    _run(["avr-gcc", *AVR_FLAGS, "-I", str(out_dir), str(out_dir / f"{name}.c"), str(main), "-Wl,--gc-sections",
          "-o", str(elf)])
    _run(["avr-gcc", *AVR_FLAGS, "-I", str(out_dir), str(out_dir / "avr_base.c"), "-o", str(base)])
    full, zero = size_of(elf, "avr-size"), size_of(base, "avr-size")
    return Footprint(full.text - zero.text, full.data - zero.data, full.bss - zero.bss)


def build_and_run(files: dict[str, str], board: str, traces: Sequence[Sequence[Sequence[Any]]], num_inputs: int,
                  num_outputs: int, *, ctype: str, name: str = "controller", count: bool = True,
                  opt: str = "-O2", softdouble: bool | None = None) -> tuple[Build, list[RunResult]]:
    """Build in a temporary directory and run every trace."""
    steps = max((len(t) for t in traces), default=1)
    with tempfile.TemporaryDirectory(prefix=f"rover-{board}-") as tmp:
        b = build(files, board, Path(tmp), ctype=ctype, name=name, max_steps=max(steps, 1), opt=opt,
                  softdouble=softdouble)
        res = run(b, traces, num_inputs, num_outputs, name=name, count=count)
        return b, res


_BATCH_MAIN = """
/* Batched emulated-target harness (generated): step i runs program harness_prog[i] (after its
 * reset when harness_reset[i]) on harness_in[i * BATCH_NI...] into harness_out[i * BATCH_NO...]. */
#define H_MAX_STEPS %(max_steps)d

volatile uint32_t harness_steps __attribute__((section(".harness")));
volatile uint8_t harness_reset[H_MAX_STEPS] __attribute__((section(".harness")));
volatile uint16_t harness_prog[H_MAX_STEPS] __attribute__((section(".harness")));
%(T)s harness_in[H_MAX_STEPS * BATCH_NI] __attribute__((section(".harness")));
%(T)s harness_out[H_MAX_STEPS * BATCH_NO] __attribute__((section(".harness")));

int main(void)
{
    uint32_t i;
    for (i = 0; i < harness_steps; i++) {
        uint16_t p = harness_prog[i];
        if (harness_reset[i]) {
            batch_resets[p]();
        }
        batch_acts[p](&harness_in[i * BATCH_NI], &harness_out[i * BATCH_NO]);
    }
    (void)batch_nin;
    (void)batch_nout;
    return 0;
}
"""


def build_batch(files: dict[str, str], main_text: str, board: str, out_dir: Path, *, ctype: str,
                max_steps: int = 1024, opt: str = "-O2", softdouble: bool | None = None) -> Build:
    """Cross-compile many controllers in one translation unit (``main_text`` includes their ``.c``
    files and defines ``batch_acts``/``batch_resets``, see ``codegen.numerics.verify_batch``) with a
    dispatching harness and the startup for ``board``. No footprint: the ELF is for bit checks.
    ``rover_softdouble.c`` is linked as in ``build``."""
    if board not in BOARD_FLAGS:
        raise TargetError(f"unknown board {board!r} (choose from {', '.join(BOARD_FLAGS)})")
    if shutil.which("arm-none-eabi-gcc") is None:
        raise TargetError("arm-none-eabi-gcc not found (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    out_dir.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (out_dir / fname).write_text(text)
    (out_dir / "batch.c").write_text(main_text + _BATCH_MAIN % {"T": ctype, "max_steps": max_steps})
    cc = "arm-none-eabi-gcc"
    flags = [*BOARD_FLAGS[board], *[f for f in COMMON_FLAGS if f != "-O2"], opt, "-I", str(out_dir)]
    ldflags = ["--specs=nano.specs", "--specs=nosys.specs", "-nostartfiles", "-Wl,--gc-sections",
               "-T", str(_BOARD_DIR / "link.ld")]
    elf = out_dir / "batch.elf"
    use_sd = (softdouble_default() if softdouble is None else softdouble) and SOFTDOUBLE_FILE in files
    old_double = [] if use_sd or SOFTDOUBLE_FILE not in files else ["-DROVER_LIBGCC_DOUBLE"]
    _run([cc, *flags, *old_double, *ldflags, str(out_dir / "batch.c"), str(_BOARD_DIR / "startup.c"), "-o",
          str(elf), "-lm"])
    zero = Footprint(0, 0, 0)
    return Build(board, elf, zero, zero, _symbols(elf), ctype, use_sd)


def run_batch(b: Build, jobs: Sequence[tuple[int, Sequence[Sequence[Any]]]], batch_ni: int, batch_no: int,
              num_outputs: Sequence[int], max_instructions: int = 2_000_000_000) -> list[list[Any]]:
    """Run ``jobs`` ((program index, trace), reset before each trace) in one emulation of a
    ``build_batch`` ELF; returns one row of outputs per step, in job order."""
    from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, Uc, UcError
    from unicorn.arm_const import UC_ARM_REG_PC, UC_ARM_REG_SP, UC_CPU_ARM_CORTEX_M0, UC_CPU_ARM_CORTEX_M4

    fmt, width = _FMT[b.ctype]
    sym = b.symbols
    for need in ("harness_steps", "harness_reset", "harness_prog", "harness_in", "harness_out", "harness_done",
                 "Reset_Handler", "_estack"):
        if need not in sym:
            raise TargetError(f"symbol {need} missing from {b.elf}")
    progs = [i for i, t in jobs for _ in t]
    resets = [1 if k == 0 else 0 for _i, t in jobs for k in range(len(t))]
    steps = len(progs)
    if steps == 0:
        return []
    if steps > sym["harness_reset"][1]:
        raise TargetError(f"{steps} steps exceed harness capacity {sym['harness_reset'][1]}")
    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4 if b.board == "cortex-m4" else UC_CPU_ARM_CORTEX_M0)
    uc.mem_map(FLASH_BASE, FLASH_SIZE)
    uc.mem_map(RAM_BASE, RAM_SIZE)
    uc.mem_map(SCS_BASE, SCS_SIZE)
    for addr, data in _segments(b.elf):
        uc.mem_write(addr, data)
    uc.mem_write(sym["harness_steps"][0], struct.pack("<I", steps))
    uc.mem_write(sym["harness_reset"][0], bytes(resets))
    uc.mem_write(sym["harness_prog"][0], struct.pack(f"<{steps}H", *progs))
    blob = b"".join(struct.pack(fmt, v) for _i, t in jobs for vec in t
                    for v in (list(vec) + [0] * (batch_ni - len(vec))))
    uc.mem_write(sym["harness_in"][0], blob)
    uc.reg_write(UC_ARM_REG_SP, sym["_estack"][0])
    done = sym["harness_done"][0] & ~1
    try:
        uc.emu_start(sym["Reset_Handler"][0] | 1, done, count=max_instructions)
    except UcError as exc:
        raise TargetError(f"Unicorn fault at pc=0x{uc.reg_read(UC_ARM_REG_PC):08x}: {exc}") from exc
    if uc.reg_read(UC_ARM_REG_PC) != done:
        raise TargetError(f"emulation stopped at 0x{uc.reg_read(UC_ARM_REG_PC):08x}, not harness_done")
    raw = bytes(uc.mem_read(sym["harness_out"][0], steps * batch_no * width))
    return [[struct.unpack_from(fmt, raw, (s * batch_no + j) * width)[0] for j in range(num_outputs[p])]
            for s, p in enumerate(progs)]
