"""Lockstep SITL steps per second for each bus, next to the in-process simulation's steps per second.

The in-process number is the same episode with the bus quantisation modelled in Python (no
process, no sockets); the SITL numbers add encoding with cantools/pymavlink, loopback UDP, the
firmware process, and the harness's bit-for-bit check of every command against neat-python.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

STEPS = 2000


def _controller():
    champions = sorted((Path(__file__).resolve().parents[1] / "champions").glob("*.pkl"))
    from toolkit.controllers import controller_from_source

    if champions:
        return controller_from_source(champions[0]), champions[0].name
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "hil"))
    from conftest import _bred_champion

    path = _bred_champion(Path(tempfile.mkdtemp()) / "champion.pkl")
    return controller_from_source(path), "bred test champion (no champions/*.pkl yet)"


def main() -> int:
    from hil.sitl import SitlOptions, run_inprocess, run_sitl

    ctrl, name = _controller()
    print(f"champion: {name}; {STEPS} steps per measurement (back-to-back episodes)")
    rows = []
    for bus in ("can", "mavlink"):
        opts = SitlOptions(bus=bus, steps=STEPS, episodes=10**6, compare_inprocess=False)
        run_sitl(ctrl, SitlOptions(bus=bus, steps=10))  # build + warm caches outside the timing
        r = run_sitl(ctrl, opts)
        rows.append((f"sitl {bus}", r["steps"], r["wall_s"]))
        t0, n = time.perf_counter(), 0
        seed = 0
        while n < STEPS:
            ep = run_inprocess(ctrl, SitlOptions(bus=bus, seed=seed), steps=STEPS - n)
            n += ep.steps
            seed += 1
        rows.append((f"in-process ({bus} quantisation)", n, time.perf_counter() - t0))
    base = {
        b: s / w
        for (label, s, w) in rows
        if label.startswith("in-process")
        for b in [label.split("(")[1].split()[0]]
    }
    print(f"{'run':36s} {'steps':>7s} {'wall s':>8s} {'steps/s':>9s} {'vs in-process':>14s}")
    for label, steps, wall in rows:
        rate = steps / wall
        bus = "can" if "can" in label else "mavlink"
        print(f"{label:36s} {steps:7d} {wall:8.2f} {rate:9.0f} {rate / base[bus]:13.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
