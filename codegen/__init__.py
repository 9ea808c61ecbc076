"""The genome compiler: genome -> pruned graph -> IR -> target sources, and the bit-exact verifier.

* `codegen.prune`    neat-python's own network, minus node evaluations no output reads.
* `codegen.ir`       `Program`: ordered node evaluations with resolved operands (JSON-printable).
* `codegen.render`   Jinja2 templates in `firmware_templates/` -> C99 or MicroPython sources.
* `codegen.export`   atomic writes of rendered files.
* `codegen.verify`   build, run and compare IEEE bit patterns against neat-python (open and closed
  loop); the environment for closed loop is passed in, so this package never imports `sim`.
* `codegen.graph`    Graphviz picture of a program.
* `codegen.numerics`, `codegen.targets`: numeric modes and board targets (see their own docs).

Semantics and exactness limits: docs/compiler.md.
"""
