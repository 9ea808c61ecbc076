"""Seconds to build a large genome's network: neat-python's `create` vs the toolkit's linear-time one.

Why: `toolkit inspect`/`export` once took more than 5 minutes on a 5,000-node / 50,000-link genome,
81 of 85 s of a 1,000-node case inside neat-python's quadratic `feed_forward_layers`. The toolkit
now performs the same set operations from indexes (codegen/prune.py; tests/codegen/test_prune.py
checks node-for-node equality). Baseline and candidate are measured here, in the same run, on the
same seeded genome; then the whole `toolkit export` of a 5,000-node / 50,000-link genome is timed
against its target (issue 19: under 60 s).
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "codegen")]

from codegen_zoo import zoo_config_text  # noqa: E402
from test_prune import _random_dag  # noqa: E402

from codegen.prune import network_node_evals  # noqa: E402

EXPORT_TARGET_S = 60.0


def main() -> int:
    g, cfg = _random_dag(2, 30, 1000, 2, 10_000, True)
    t0 = time.perf_counter()
    _net, ref = network_node_evals(g, cfg.genome_config, True, reference=True)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    _none, fast = network_node_evals(g, cfg.genome_config, True)
    t_fast = time.perf_counter() - t0
    assert fast == ref, "the fast construction differs from neat-python's"
    print(f"1,000 nodes / 10,000 links: neat-python create {t_ref:.2f} s, toolkit {t_fast:.3f} s, "
          f"ratio {t_ref / t_fast:.0f}x (identical node evaluations)")

    big, _cfg = _random_dag(1, 30, 5000, 2, 50_000, True)
    with tempfile.TemporaryDirectory() as tmp:
        pk, ini = Path(tmp) / "big.pickle", Path(tmp) / "big.ini"
        pk.write_bytes(pickle.dumps(big))
        ini.write_text(zoo_config_text(True, 30, 2, 0))
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "toolkit.cli", "export", str(pk), "--config", str(ini),
                               "--target", "c", "--out", str(Path(tmp) / "out")], capture_output=True, text=True,
                              cwd=ROOT)
        t_export = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stderr)
        return 1
    ok = t_export < EXPORT_TARGET_S
    print(f"toolkit export, 5,002 nodes / 50,000 links: {t_export:.1f} s (target < {EXPORT_TARGET_S:.0f} s: "
          f"{'met' if ok else 'MISSED'})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
