"""`make soak`: the long lockstep run of hil/soak.py against a champion file.

    python -m toolkit.soak [PATH] [--steps 100000] [--bus can] [--fault SPEC]

The entry point lives in the command layer because it loads a file (safe loader, validation);
hil/soak.py runs and judges the soak.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hil.soak import DEFAULT_FAULTS, soak
from toolkit.controllers import controller_from_source
from toolkit.errors import ToolkitError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("source", nargs="?", default=None, help="champion (default: the first in champions/)")
    ap.add_argument("--bus", choices=("can", "mavlink"), default="can")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--fault", action="append", default=None, help=f"fault specs (default {DEFAULT_FAULTS})")
    ap.add_argument("--rss-growth-kib", type=int, default=256, help="allowed RSS growth, first to last sample")
    args = ap.parse_args(argv)
    source = args.source or next(iter(sorted(Path("champions").glob("*.pkl"))), None)
    if source is None:
        print("no champion: pass PATH or put one in champions/", file=sys.stderr)
        return 2
    try:
        summary = soak(controller_from_source(source), args.bus, args.steps, args.fault, args.rss_growth_kib)
    except ToolkitError as exc:
        print(f"soak: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
