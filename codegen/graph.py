"""Graphviz picture of a compiled program: what `toolkit inspect --graph` draws.

Why draw the *program* and not the genome: the picture should show what the firmware computes
(pruned nodes gone, unused inputs gone), with links labelled by weight and recurrent links dashed.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

from codegen.ir import Program
from codegen.text import dot_string as _q


def to_dot(program: Program, input_names: Sequence[str] | None = None) -> str:
    """DOT source: inputs left, outputs right, one box per node evaluation."""
    lines = ["digraph program {", "  rankdir=LR;", '  node [fontname="Helvetica", fontsize=10];',
             '  edge [fontname="Helvetica", fontsize=8];']
    lines.append("  subgraph cluster_inputs { label=\"used inputs\"; color=gray;")
    for i in program.used_inputs:
        name = input_names[i] if input_names and i < len(input_names) else f"in[{i}]"
        lines.append(f"    i{i} [shape=ellipse, label={_q(f'{name}')}];")
    lines.append("  }")
    outputs = {ref.key: j for j, ref in enumerate(program.outputs)}
    for pos, n in enumerate(program.nodes):
        label = f"{n.key}\n{n.activation}({n.aggregation})\nb={n.bias:.3g} r={n.response:.3g}"
        if n.key in outputs:
            label = f"out[{outputs[n.key]}] " + label
        shape = "doubleoctagon" if n.key in outputs else ("box" if n.links else "box, style=dashed")
        lines.append(f"  n{pos} [shape={shape}, label={_q(label)}];")
    zeros = set()
    for pos, n in enumerate(program.nodes):
        for lk in n.links:
            src = lk.source
            attrs = [f"label={_q(f'{lk.weight:.3g}')}"]
            if src.kind == "input":
                tail = f"i{src.index}"
            elif src.kind == "zero":
                tail = f"z{src.key}"
                zeros.add(src.key)
            else:
                tail = f"n{src.index}"
                if program.recurrent:
                    attrs.append("style=dashed")
            lines.append(f"  {tail} -> n{pos} [{', '.join(attrs)}];")
    for key in sorted(zeros):
        lines.append(f"  z{key} [shape=plaintext, label={_q(f'{key} (never evaluated: 0.0)')}];")
    for j, ref in enumerate(program.outputs):
        if ref.kind == "zero":
            lines.append(f"  zo{j} [shape=plaintext, label={_q(f'out[{j}] = 0.0 (node {ref.key} never evaluated)')}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def render_picture(dot_source: str, path: Path) -> Path:
    """Run Graphviz `dot` to write `path` (.png or .svg, by suffix); `.dot` writes the source."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt == "dot":
        path.write_text(dot_source)
        return path
    if fmt not in ("png", "svg", "pdf"):
        raise ValueError(f"--graph {path}: use a .png, .svg, .pdf or .dot file name")
    dot = shutil.which("dot")
    if dot is None:
        raise RuntimeError("Graphviz 'dot' is not installed (apt-get install graphviz); use a .dot file name instead")
    proc = subprocess.run([dot, f"-T{fmt}", "-o", str(path)], input=dot_source, text=True, capture_output=True,
                          timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"dot failed: {proc.stderr.strip()}")
    return path
