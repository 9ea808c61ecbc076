"""libFuzzer harness for the firmware's frame decoding, CAN and MAVLink.

`build_fuzzer` compiles fuzz_link.c with the firmware's own link, core and generated protocol code
under `clang -fsanitize=fuzzer,address,undefined`; `run_fuzzer` runs it for a bounded time on a
scratch copy of the committed corpus (hil/fuzz/corpus/<bus>/, seeds made by `seed_corpus` from
real exchanges) so the repository's corpus only changes when someone means it to.

    python -m hil.fuzz --bus can --seconds 60          # the longer run behind `make fuzz`
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from hil import wire
from hil.build import TEMPLATES, BuildError, Firmware
from sim.layout import make_layout  # (hil.wire imports sim.layout already)
from sim.scenarios import SCENARIO_NAMES

CORPUS = Path(__file__).resolve().parent / "fuzz" / "corpus"
SAN = ("-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=undefined")


@dataclass
class FuzzResult:
    ok: bool
    runs: int
    seconds: float
    exit_status: int
    tail: str


def build_fuzzer(fw: Firmware, out_dir: Path, cc: str = "clang") -> Path:
    """A libFuzzer binary from a built firmware's source directory (same generated sources)."""
    if shutil.which(cc) is None:
        raise BuildError(f"{cc} not found: libFuzzer needs clang")
    out_dir.mkdir(parents=True, exist_ok=True)
    src = fw.src_dir
    srcs = [
        src / "fw_core.c",
        src / "fw_main.c",
        src / "controller.c",
        TEMPLATES / "fuzz_link.c",
        TEMPLATES / "hal_fuzz.c",
    ]
    flags = ["-g", "-O1", "-std=c99", "-ffp-contract=off", "-I", str(src), "-I", str(TEMPLATES)]
    if fw.bus == "can":
        srcs += [src / "link_can.c", src / "rover_can.c"]
        flags += ["-DFW_BUS_CAN"]
    else:
        from hil.build import mavlink_headers

        srcs += [src / "link_mavlink.c"]
        flags += ["-DFW_BUS_MAVLINK", "-isystem", str(mavlink_headers(fw.src_dir.parent))]
    exe = out_dir / f"fuzz_{fw.bus}"
    proc = subprocess.run(
        [cc, *SAN, *flags, *map(str, srcs), "-o", str(exe), "-lm"], capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise BuildError(proc.stdout + proc.stderr)
    return exe


def run_fuzzer(
    exe: Path, bus: str, seconds: int = 5, workdir: Path | None = None, extra: list[str] | None = None
) -> FuzzResult:
    """A bounded run: -max_total_time, on a scratch corpus seeded from the committed one."""
    work = Path(workdir or tempfile.mkdtemp(prefix=f"fuzz-{bus}-"))
    scratch = work / "corpus"
    scratch.mkdir(parents=True, exist_ok=True)
    seeds = CORPUS / bus
    cmd = [
        str(exe),
        str(scratch),
        str(seeds),
        f"-max_total_time={seconds}",
        "-max_len=1024",
        "-print_final_stats=1",
        f"-artifact_prefix={work}/",
        *(extra or []),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60)
    text = proc.stdout + proc.stderr
    runs = 0
    for line in text.splitlines():
        if line.startswith("stat::number_of_executed_units:"):
            runs = int(line.split(":")[-1])
    return FuzzResult(proc.returncode == 0, runs, float(seconds), proc.returncode, text[-3000:])


def _record(payload: bytes) -> bytes:
    return bytes([len(payload)]) + payload


def seed_corpus(bus: str, wl: wire.WireLayout, out: Path) -> list[Path]:
    """Seeds from real traffic: whole exchanges, single frames, and a few classic malformations."""
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 1, wl.width)
    if bus == "can":
        from hil.can_db import CanWire
        from hil.vcan import pack_frame

        w = CanWire(wl)
        frames = [pack_frame(w.message(i, d)) for i, d in (*w.encode_sensors(obs, 1), w.encode_sync(1, 0))]
        frames2 = [pack_frame(w.message(i, d)) for i, d in (*w.encode_sensors(obs, 2), w.encode_sync(2, 100))]
    else:
        from hil.mavlink_link import MavlinkSimLink

        link = MavlinkSimLink(wl, wire.MavScales())
        try:
            frames = [*link.sensor_payloads(obs, 1, 0), link.sync_payload(1, 0)]
            frames2 = [*link.sensor_payloads(obs, 2, 100), link.sync_payload(2, 100)]
        finally:
            link.close()
    seeds = {
        "exchange": b"".join(map(_record, frames)),
        "two_exchanges": b"".join(map(_record, frames + frames2)),
        "sync_only": _record(frames[-1]),
        "duplicate_sync": _record(frames[-1]) * 2,
        "restart": b"".join(map(_record, frames2 + frames)),
        "truncated": b"".join(_record(f[:-1]) for f in frames),
    }
    paths = []
    for name, data in seeds.items():
        p = out / f"seed_{name}"
        p.write_bytes(data)
        paths.append(p)
    return paths


def _genome_controller(layout: dict) -> dict[str, str]:
    """A real generated controller (a seeded random program through codegen's renderer) to link against.

    The fuzzer exercises the frame decoders around it, so any program of the layout's width will
    do; a codegen sample program keeps hil from importing the toolkit's neat-python configs.
    """
    from codegen.numerics.sample_programs import random_program
    from codegen.render import render

    program = random_program(1, ("tanh", "sigmoid"), ("sum",), num_inputs=len(layout["inputs"]), num_outputs=2)
    files = render(program, "c", "controller")
    return {k: v for k, v in files.items() if k in ("controller.h", "controller.c")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bus", choices=("can", "mavlink"), default="can")
    ap.add_argument("--seconds", type=int, default=60)
    ap.add_argument("--scenario", choices=SCENARIO_NAMES, default="indoor",
                    help="whose default layout to fuzz (rescue and inspection add the tilt decode paths)")
    ap.add_argument(
        "--seed-corpus", action="store_true", help="rewrite hil/fuzz/corpus/<bus>/seed_* from real traffic"
    )
    args = ap.parse_args(argv)
    from hil.build import build_firmware

    layout = make_layout(args.scenario).to_dict()
    wl = wire.wire_layout(layout)
    if args.seed_corpus:
        for p in seed_corpus(args.bus, wl, CORPUS / args.bus):
            print(p)
        return 0
    fw = build_firmware(_genome_controller(layout), wl, args.bus)
    exe = build_fuzzer(fw, fw.src_dir.parent / "fuzz")
    res = run_fuzzer(exe, args.bus, args.seconds)
    print(json.dumps({"bus": args.bus, "ok": res.ok, "runs": res.runs, "seconds": res.seconds}))
    if not res.ok:
        print(res.tail, file=sys.stderr)
    return 0 if res.ok else 1


if __name__ == "__main__":
    sys.exit(main())
