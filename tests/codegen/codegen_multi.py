"""Many generated controllers in one harness binary, so the zoo costs one compile per compiler/flag.

Each program is rendered with its own `--name` prefix (which also tests that prefixes keep
controllers apart when linked together) and dispatched by index: `a <idx> <hex inputs...>`,
`r <idx>`. Replies are the output bit patterns in hex, like the toolkit's own harness.
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path

from codegen.ir import Program
from codegen.render import render
from codegen.verify import BASE_FLAGS, hexbits

HARNESS = r"""
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
%(includes)s

#define MAX_IN %(max_in)d
typedef void (*act_fn)(const double *, double *);
typedef void (*reset_fn)(void);
static const act_fn acts[] = { %(acts)s };
static const reset_fn resets[] = { %(resets)s };
static const int nin[] = { %(nin)s };
static const int nout[] = { %(nout)s };
static char line[64 + MAX_IN * 18];

int main(void)
{
    double in[MAX_IN], out[64];
    while (fgets(line, sizeof line, stdin)) {
        char *p = line + 1;
        long idx = strtol(p, &p, 10);
        if (line[0] == 'r') {
            resets[idx]();
            printf("ok\n");
        } else {
            int i;
            for (i = 0; i < nin[idx]; i++) {
                uint64_t b = (uint64_t)strtoull(p, &p, 16);
                memcpy(&in[i], &b, sizeof b);
            }
            acts[idx](in, out);
            for (i = 0; i < nout[idx]; i++) {
                uint64_t b;
                memcpy(&b, &out[i], sizeof b);
                printf("%%s%%016llx", i ? " " : "", (unsigned long long)b);
            }
            printf("\n");
        }
    }
    return 0;
}
"""


def build_multi(programs: Sequence[Program], workdir: Path, compiler: str, opt: str) -> Path:
    d = Path(workdir) / f"multi-{compiler}{opt}"
    d.mkdir(parents=True, exist_ok=True)
    names = [f"zoo{i}" for i in range(len(programs))]
    cfiles = []
    for prog, name in zip(programs, names, strict=True):
        for fname, text in render(prog, "c", name).items():
            (d / fname).write_text(text)
        cfiles.append(str(d / f"{name}.c"))
    src = HARNESS % {
        "includes": "\n".join(f'#include "{n}.h"' for n in names),
        "max_in": max(p.num_inputs for p in programs),
        "acts": ", ".join(f"{n}_activate" for n in names),
        "resets": ", ".join(f"{n}_reset" for n in names),
        "nin": ", ".join(str(p.num_inputs) for p in programs),
        "nout": ", ".join(str(p.num_outputs) for p in programs),
    }
    # One translation unit (the generated .c files #included): one compiler process instead of one
    # per controller. Every generated symbol carries its controller's prefix, so they cannot clash.
    unity = "\n".join(f'#include "{Path(c).name}"' for c in cfiles) + "\n" + src
    (d / "multi.c").write_text(unity)
    exe = d / "multi"
    cmd = [compiler, *BASE_FLAGS, opt, "-o", str(exe), str(d / "multi.c"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return exe


def run_multi(exe: Path, script: Sequence[tuple[str, int, Sequence[float] | None]]) -> list[list[int]]:
    """Run ("a"|"r", program index, inputs) commands; returns output bits for each "a"."""
    lines = []
    for cmd, idx, vec in script:
        lines.append(f"r {idx}" if cmd == "r" else f"a {idx} " + " ".join(hexbits(v) for v in vec or ()))
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    replies = proc.stdout.splitlines()
    assert len(replies) == len(lines)
    return [[int(w, 16) for w in rep.split()] for (cmd, _i, _v), rep in zip(script, replies, strict=True) if cmd == "a"]
