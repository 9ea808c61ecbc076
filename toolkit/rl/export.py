"""A SAC policy as dependency-free float32 C, so the dense baseline's footprint is measured, not guessed.

The deterministic actor (Linear+ReLU x 3, Linear, tanh) is rendered with the footprint report's own
template (`firmware_templates/numerics/dense_mlp_f32.c.j2`, the "dense MLP 3x256" row of
`toolkit export --report`), with the trained weights as hex-float constants instead of random
ones. Same API as the genome compiler's float32 mode: `controller_reset()`,
`controller_activate(const float *in, float *out)`.

Not bit-exact against torch (no claim is made): torch sums a dot product in its own blocked order
and uses its own tanhf, the C code sums left to right and uses the toolkit's portable tanhf.
`check_c` builds the export on the host and reports the max abs difference from the torch policy
(float32 rounding: ~1e-6 on actions in [-1, 1]).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitError


def _lit(x: float) -> str:
    from codegen.numerics.constants import trim_hex

    text = trim_hex(float(x).hex()) + "f"
    return f"({text})" if text.startswith("-") else text


def sac_c_files(policy: Any, name: str = "controller") -> tuple[dict[str, str], int]:
    """(files, weight count) of the float32 C export of an `RLPolicy`."""
    from codegen.numerics.portable_c import render_header
    from codegen.templating import render

    layers = []
    weights = 0
    sizes = [policy.num_inputs]
    for w, b in policy.layers():
        w = np.asarray(w, dtype=np.float32)
        b = np.asarray(b, dtype=np.float32)
        layers.append({"n_in": int(w.shape[1]), "n_out": int(w.shape[0]),
                       "w": [[_lit(v) for v in row] for row in w.tolist()], "b": [_lit(v) for v in b.tolist()]})
        sizes.append(int(w.shape[0]))
        weights += w.size + b.size
    hidden = sizes[1:-1]
    header = render("numerics/controller_mode.h.j2", name=name, NAME=name.upper(),
                    banner=[f"SAC policy ({' x '.join(map(str, hidden))} ReLU MLP, tanh output), float32"],
                    numeric="float32", T="float", num_inputs=policy.num_inputs, num_outputs=policy.num_outputs,
                    used_inputs=list(range(policy.num_inputs)), recurrent=False, frac_bits=0, sat=0)
    src = render("numerics/dense_mlp_f32.c.j2", name=name, NAME=name.upper(), sizes=sizes, layers=layers,
                 widest=max(hidden))
    return {f"{name}.h": header, f"{name}.c": src, "portable_mathf.h": render_header("float32")}, int(weights)


_MAIN = """#include <stdio.h>
#include "{name}.h"
int main(void) {{
    float in[{n_in}], out[{n_out}];
    for (;;) {{
        for (int i = 0; i < {n_in}; i++) if (scanf("%a", &in[i]) != 1) return 0;
        {name}_activate(in, out);
        for (int j = 0; j < {n_out}; j++) printf("%a%c", (double)out[j], j + 1 < {n_out} ? ' ' : '\\n');
    }}
}}
"""


def check_c(policy: Any, files: dict[str, str], vectors: list[list[float]], name: str = "controller",
            cc: str = "gcc") -> float:
    """Build the export on the host, run it on `vectors` (rounded to float32), return the max abs difference."""
    if shutil.which(cc) is None:
        raise ToolkitError(f"{cc} not found: cannot check the C export")
    with tempfile.TemporaryDirectory(prefix="rover-sac-c-") as tmp:
        d = Path(tmp)
        for fname, text in files.items():
            (d / fname).write_text(text)
        (d / "main.c").write_text(_MAIN.format(name=name, n_in=policy.num_inputs, n_out=policy.num_outputs))
        exe = d / "main"
        proc = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-I", str(d),
                               str(d / f"{name}.c"), str(d / "main.c"), "-lm", "-o", str(exe)],
                              capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise ToolkitError(f"{cc} failed on the SAC export: {proc.stderr.strip()[:2000]}")
        x32 = [[float(np.float32(v)) for v in vec] for vec in vectors]
        stdin = "".join(" ".join(v.hex() for v in vec) + "\n" for vec in x32)
        run = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, timeout=600)
        got = [[float.fromhex(t) for t in line.split()] for line in run.stdout.splitlines()]
    if len(got) != len(vectors):
        raise ToolkitError(f"the SAC export answered {len(got)} of {len(vectors)} vectors")
    return max(float(np.max(np.abs(np.asarray(policy(v)) - np.asarray(g)))) for v, g in zip(x32, got, strict=True))


def export_sac(path: str | Path, out_dir: str | Path, name: str = "controller", check: int = 200,
               seed: int = 0) -> dict[str, Any]:
    """Write the float32 C export of the policy at `path` into `out_dir` (atomic) plus a manifest."""
    from codegen.export import write_files_atomic
    from codegen.numerics.footprint import host_size
    from codegen.render import check_name
    from codegen.targets.errors import TargetError
    from toolkit.rl.policies import load_rl_policy

    try:
        check_name(name)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    policy = load_rl_policy(path)
    files, weights = sac_c_files(policy, name)
    rng = np.random.default_rng(seed)
    lows = np.asarray([float(s["low"]) for s in policy.layout["inputs"]])
    highs = np.asarray([float(s["high"]) for s in policy.layout["inputs"]])
    vectors = (lows + (highs - lows) * rng.random((check, policy.num_inputs))).tolist() if check else []
    max_err = check_c(policy, files, vectors, name) if vectors else None
    try:
        fp = host_size(files, name)
        size = {"host_gcc_Os": {"flash": int(fp.flash), "ram": int(fp.ram)}}
    except (TargetError, OSError) as exc:
        size = {"error": str(exc)}
    manifest = {
        "format": "rover-toolkit-export", "target": "c", "name": name, "numeric": "float32", "math": "portable",
        "source": {"path": str(path), "kind": "rl-policy", "algorithm": policy.algorithm},
        "weights": weights, "architecture": policy.data["arch"],
        "files": {f: hashlib.sha256(t.encode()).hexdigest() for f, t in files.items()},
        "check": {"vectors": len(vectors), "max_abs_error_vs_torch": max_err,
                  "note": "float32, not bit-exact against torch (summation order, tanhf)"},
        "size": size,
    }
    files[f"{name}.manifest.json"] = json.dumps(manifest, indent=2) + "\n"
    written = write_files_atomic(files, Path(out_dir))
    return {**manifest, "written": written}
