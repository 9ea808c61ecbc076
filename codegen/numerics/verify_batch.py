"""Many programs in one numeric mode through each real target with one build (one VM run).

Why batched: checking a zoo of genomes one build at a time costs a compiler run (or a VM start)
per genome and target. Here every program is rendered with its own name prefix (``z0``, ``z1``,
...), the generated ``.c`` files are ``#include``d into one translation unit with a dispatch
table, and a job list ``(program index, trace)`` is run through it: one compile per target and
flag set, one Unicorn image per chunk of steps, one MicroPython VM for all modules. The
per-program macros of the generated C (``FX_*``, ``ABS``) are ``#undef``ed between the includes;
everything else the generated code defines is prefixed by its name, or is the shared portable
math header (include-guarded). Outputs compare with ``verify_modes.first_mismatch`` as usual.
"""

from __future__ import annotations

import struct
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from codegen.ir import Program
from codegen.numerics.render_modes import ModeSpec, render_c, render_micropython
from codegen.numerics.verify_modes import _parse_words, word
from codegen.targets import host
from codegen.targets.errors import TargetError

Job = tuple[int, Sequence[Sequence[Any]]]  # (program index, converted trace: reset first)
_MACROS = ("FX_SAT", "FX_ADD", "FX_MUL", "FX_DIV_N", "FX_ABS", "FX_TABLE_ATTR", "FX_TABLE_READ", "ABS")


def names_for(programs: Sequence[Program]) -> list[str]:
    return [f"z{i}" for i in range(len(programs))]


def batch_sources(programs: Sequence[Program], spec: ModeSpec) -> tuple[dict[str, str], str]:
    """All controllers' files, and the C text that includes every ``<name>.c`` plus the dispatch tables."""
    files: dict[str, str] = {}
    inc: list[str] = ["#include <stdint.h>"]
    names = names_for(programs)
    for prog, name in zip(programs, names, strict=True):
        files.update(render_c(prog, spec, name))
        inc.append(f'#include "{name}.c"')
        inc += [f"#undef {m}" for m in _MACROS]
    T = spec.ctype
    inc += [f"typedef void (*batch_act_fn)(const {T} *, {T} *);", "typedef void (*batch_reset_fn)(void);",
            f"static batch_act_fn const batch_acts[] = {{ {', '.join(n + '_activate' for n in names)} }};",
            f"static batch_reset_fn const batch_resets[] = {{ {', '.join(n + '_reset' for n in names)} }};",
            f"static const int batch_nin[] = {{ {', '.join(str(p.num_inputs) for p in programs)} }};",
            f"static const int batch_nout[] = {{ {', '.join(str(p.num_outputs) for p in programs)} }};",
            f"#define BATCH_COUNT {len(programs)}",
            f"#define BATCH_NI {max([1, *(p.num_inputs for p in programs)])}",
            f"#define BATCH_NO {max([1, *(p.num_outputs for p in programs)])}"]
    return files, "\n".join(inc) + "\n"


_HOST_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* stdin: "r <idx>" resets program idx; "a <idx> <word>..." activates it and prints its output words */
int main(void)
{
    static %(T)s in[BATCH_NI];
    static %(T)s out[BATCH_NO];
    char tok[64];
    int i;
    long idx;
    while (scanf("%%63s %%ld", tok, &idx) == 2) {
        if (idx < 0 || idx >= BATCH_COUNT) {
            return 3;
        }
        if (tok[0] == 'r') {
            batch_resets[idx]();
            continue;
        }
        for (i = 0; i < batch_nin[idx]; i++) {
            if (scanf("%%63s", tok) != 1) {
                return 2;
            }
            %(parse)s
        }
        batch_acts[idx](in, out);
        printf("O");
        for (i = 0; i < batch_nout[idx]; i++) {
            %(emit)s
        }
        printf("\n");
    }
    (void)batch_nout;
    return 0;
}
"""

_PARSE = {
    "float64": "{ unsigned long long b = strtoull(tok, NULL, 16); memcpy(&in[i], &b, sizeof in[i]); }",
    "float32": "{ uint32_t u = (uint32_t)strtoul(tok, NULL, 16); memcpy(&in[i], &u, sizeof in[i]); }",
    "fixed": "in[i] = (int32_t)strtol(tok, NULL, 10);",
}
_EMIT = {
    "float64": 'unsigned long long b; memcpy(&b, &out[i], sizeof b); printf(" %016llx", b);',
    "float32": 'uint32_t u; memcpy(&u, &out[i], sizeof u); printf(" %08lx", (unsigned long)u);',
    "fixed": 'printf(" %ld", (long)out[i]);',
}


def host_outputs_batch(programs: Sequence[Program], spec: ModeSpec, jobs: Sequence[Job], *, cc: str = "gcc",
                       opt: str = "-O2", extra_flags: Sequence[str] = ()) -> list[list[list[Any]]]:
    """Every job through one host binary holding all ``programs``; one output trace per job."""
    files, text = batch_sources(programs, spec)
    files["batch_main.c"] = text + _HOST_MAIN % {"T": spec.ctype, "parse": _PARSE[spec.numeric],
                                                 "emit": _EMIT[spec.numeric]}
    flags = ["-Wdouble-promotion"] if spec.numeric == "float32" else []
    lines: list[str] = []
    for idx, trace in jobs:
        lines.append(f"r {idx}")
        lines += [f"a {idx} " + " ".join(word(x, spec) for x in v) for v in trace]
    out_text = host.build_and_run(files, ["batch_main.c"], "\n".join(lines) + "\n", cc=cc, opt=opt,
                                  extra_flags=[*flags, *extra_flags])
    rows = [_parse_words(line.split()[1:], spec) for line in out_text.splitlines() if line.startswith("O")]
    return _split(rows, jobs)


def _split(rows: list[list[Any]], jobs: Sequence[Job]) -> list[list[list[Any]]]:
    want = sum(len(t) for _i, t in jobs)
    if len(rows) != want:
        raise TargetError(f"batch run returned {len(rows)} output rows, expected {want}")
    out, k = [], 0
    for _idx, trace in jobs:
        out.append(rows[k:k + len(trace)])
        k += len(trace)
    return out


def cortex_m_outputs_batch(programs: Sequence[Program], spec: ModeSpec, jobs: Sequence[Job], board: str, *,
                           opt: str = "-O2", harness_bytes: int = 96 << 10,
                           softdouble: bool | None = None) -> list[list[list[Any]]]:
    """Every job on ``board`` in Unicorn: one ELF for all ``programs``, run in chunks of whole jobs.

    The harness arrays take about ``harness_bytes`` of the emulated RAM (the rest is stack); a
    chunk holds as many whole jobs as fit. ``softdouble`` False links libgcc's double add/sub
    instead of ``rover_softdouble.c`` (to show the old behaviour).
    """
    from codegen.targets import cortex_m

    files, text = batch_sources(programs, spec)
    ni = max([1, *(p.num_inputs for p in programs)])
    no = max([1, *(p.num_outputs for p in programs)])
    width = 8 if spec.numeric == "float64" else 4
    longest = max((len(t) for _i, t in jobs), default=1)
    cap = max(harness_bytes // (3 + width * (ni + no)), longest)
    with tempfile.TemporaryDirectory(prefix=f"rover-batch-{board}-") as tmp:
        b = cortex_m.build_batch(files, text, board, Path(tmp), ctype=spec.ctype, max_steps=cap, opt=opt,
                                 softdouble=softdouble)
        rows: list[list[Any]] = []
        chunk: list[Job] = []
        for job in [*jobs, None]:
            if job is None or (chunk and sum(len(t) for _i, t in chunk) + len(job[1]) > cap):
                rows += cortex_m.run_batch(b, chunk, ni, no, [p.num_outputs for p in programs])
                chunk = []
            if job is not None:
                chunk.append(job)
    return _split(rows, jobs)


_VM_DRIVER = """
import sys, struct, binascii, gc
if '/lib' not in sys.path:
    sys.path.append('/lib')
_fixed = {fixed}
_measure = {measure}
_M = None
_name = None
_vecs = []


def _probe():
    # heap growth of activate_into over every input vector of the module, GC off: 0 = no big ints
    _o = [0] * _M.NUM_OUTPUTS
    _M.reset()
    gc.collect()
    gc.disable()
    _a0 = gc.mem_alloc()
    _i = 0
    _n = len(_vecs)
    while _i < _n:
        _M.activate_into(_vecs[_i], _o)
        _i += 1
    _a1 = gc.mem_alloc()
    gc.enable()
    print('H ' + _name + ' ' + str(_a1 - _a0))


_f = open('/inputs.txt')
for _line in _f:
    _line = _line.strip()
    if not _line:
        continue
    if _line[0] == 'M':
        if _name is not None:
            if _measure:
                _probe()
            del sys.modules[_name]
            _M = None
            _vecs = []
            gc.collect()
        _name = _line[2:]
        _M = __import__(_name)
        continue
    if _line == 'RESET':
        _M.reset()
        continue
    _w = _line.split(' ')
    if _fixed:
        _x = [int(_t) for _t in _w]
    else:
        _x = [struct.unpack('<d', binascii.unhexlify(_t))[0] for _t in _w]
    if _measure:
        _vecs.append(_x)
    _y = _M.activate(_x)
    if _fixed:
        print('R ' + ' '.join(str(_v) for _v in _y))
    else:
        print('R ' + ' '.join(binascii.hexlify(struct.pack('<d', _v)).decode() for _v in _y))
_f.close()
if _measure and _name is not None:
    _probe()
"""


def vm_outputs_batch(programs: Sequence[Program], spec: ModeSpec, jobs: Sequence[Job], *, mpy: bool = False,
                     heap: dict[int, int] | None = None) -> list[list[list[Any]]]:
    """Every job in one real MicroPython VM (modules ``/lib/z<i>.py`` or mpy-cross ``.mpy``).

    Jobs of one program should be adjacent: the driver imports a module when its index changes
    and drops the previous one (``gc.collect``), so the heap holds one module at a time. With
    ``heap`` (a dict, fixed mode), it receives per program index the bytes that ``activate_into``
    allocated over all of that program's input vectors with the GC disabled (0 expected).
    """
    from codegen.targets import micropython_vm as vm

    names = names_for(programs)
    fixed = spec.numeric == "fixed"
    used = sorted({i for i, _t in jobs})
    files: dict[str, bytes | str] = {}
    for i in used:
        src = render_micropython(programs[i], spec, names[i])[f"{names[i]}.py"]
        if mpy:
            files[f"/lib/{names[i]}.mpy"] = vm.compile_mpy(src, names[i])
        else:
            files[f"/lib/{names[i]}.py"] = src
    lines: list[str] = []
    current = None
    for idx, trace in jobs:
        if idx != current:
            lines.append(f"M {names[idx]}")
            current = idx
        lines.append("RESET")
        for v in trace:
            lines.append(" ".join(str(int(x)) for x in v) if fixed
                         else " ".join(struct.pack("<d", float(x)).hex() for x in v))
    files["/inputs.txt"] = "\n".join(lines) + "\n"
    measure = heap is not None
    out = vm.run_script(_VM_DRIVER.format(fixed=fixed, measure=measure), files, timeout=600.0)
    rows: list[list[Any]] = []
    for line in out.splitlines():
        if line.startswith("H ") and heap is not None:
            _h, name, nbytes = line.split()
            heap[names.index(name)] = int(nbytes)
        elif line.startswith("R"):
            w = line.split()[1:]
            rows.append([int(x) for x in w] if fixed else [struct.unpack("<d", bytes.fromhex(x))[0] for x in w])
        elif line.strip():
            raise TargetError(f"unexpected VM output: {line[:200]}")
    return _split(rows, jobs)
