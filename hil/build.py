"""Build the SITL firmware: render the layout-specific sources, generate the protocol code, compile.

Protocol code is generated, never written: the CAN pack/unpack C comes from the DBC through
`cantools generate_c_source`, the MAVLink headers from pymavlink's own XML through `mavgen`. The
result is a self-contained directory (a board project could be made from it) and one native
executable. Builds are cached by the hash of everything that goes in, so tests pay once.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from codegen.templating import TEMPLATE_ROOT, environment
from hil import wire
from hil.can_db import render_dbc
from hil.wire import WireLayout

TEMPLATES = TEMPLATE_ROOT / "firmware"
REPO = Path(__file__).resolve().parent.parent
DEFAULT_BUILD_ROOT = REPO / "build" / "hil"

STATIC_SOURCES = ("fw_core.c", "fw_main.c", "hal_posix.c", "main_posix.c")
STATIC_HEADERS = ("fw.h", "fw_core.h", "fw_quant.h", "fw_crc8.h", "hal.h", "hal_posix.h")
# The firmware is C99 and builds warning-free under these; -ffp-contract=off keeps the arithmetic
# the one the Python reference does (no fused multiply-add).
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-D_DEFAULT_SOURCE")
MAVLINK_SIM_SYSID = 51  # the simulator's MAVLink identity (the firmware is 1/1, as a vehicle)


class BuildError(RuntimeError):
    """The firmware did not build: carries the compiler's output."""


@dataclass(frozen=True)
class Firmware:
    """A built firmware: the executable and the directory holding every source that made it."""

    exe: Path
    src_dir: Path
    bus: str
    wl: WireLayout
    dbc_path: Path | None


def _f32_hex(x: float) -> str:
    return float(struct.unpack("<f", struct.pack("<f", x))[0]).hex()


def mavlink_lidar_chunks(wl: WireLayout) -> list[dict]:
    """OBSTACLE_DISTANCE chunks: first input, count, and the float32 angle_offset (FRD, clockwise)."""
    inc = 360.0 / wl.n_lidar
    out = []
    for part in wl.parts_mavlink:
        if part.kind != "lidar":
            continue
        offset = (360.0 - (part.first + part.count - 1) * inc) % 360.0
        out.append(
            {"first": part.first, "count": part.count, "offset": offset, "offset_hex": _f32_hex(offset)}
        )
    return out


def mavlink_increment(wl: WireLayout) -> float:
    return 360.0 / wl.n_lidar


def render_layout_sources(wl: WireLayout, scales: wire.MavScales) -> dict[str, str]:
    """The layout-specific sources: fw_layout.h, link_can.c and the DBC."""
    env = environment("firmware", trim_blocks=False)
    chunks = mavlink_lidar_chunks(wl)
    layout_h = env.get_template("fw_layout.h.j2").render(
        wl=wl,
        mav_lidar=chunks,
        mav_increment=_f32_hex(mavlink_increment(wl)),
        v_max_hex=float(scales.v_max_mps).hex(),
        w_max_hex=float(scales.omega_max_rps).hex(),
        tilt_full_scale_hex=wire.TILT_FULL_SCALE_RAD.hex(),
    )
    part_index = {p.name: i for i, p in enumerate(wl.parts_can)}
    link_can = env.get_template("link_can.c.j2").render(
        lidar_parts=[p for p in wl.parts_can if p.kind == "lidar"],
        part_index=part_index,
        has_beacons="BEACONS" in part_index,
        has_vector="GOAL_VECTOR" in part_index,
        has_tilt="TILT" in part_index,
    )
    return {"fw_layout.h": layout_h, "link_can.c": link_can, "rover_can.dbc": render_dbc(wl)}


def _run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")


def mavlink_headers(build_root: Path = DEFAULT_BUILD_ROOT) -> Path:
    """Generate (once) the MAVLink 2 C headers from the common.xml that ships inside pymavlink."""
    import pymavlink

    xml = Path(pymavlink.__file__).parent / "dialects" / "v20" / "common.xml"
    key = hashlib.sha256(
        xml.read_bytes() + pymavlink.__version__.encode()
        if hasattr(pymavlink, "__version__")
        else xml.read_bytes()
    ).hexdigest()[:12]
    out = build_root / f"mavlink-c-{key}"
    if (out / "common" / "mavlink.h").exists():
        return out
    build_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=build_root, prefix="mavgen-"))
    _run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavgen",
            "--lang=C",
            "--wire-protocol=2.0",
            f"--output={tmp}",
            str(xml),
        ],
        tmp,
    )
    try:
        os.replace(tmp, out)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)  # another process won the race; its copy is identical
    return out


_TIMESTAMP = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[^ \n]*")


def _digest(parts: dict[str, str], extra: dict) -> str:
    """Cache key. Generation timestamps in banners are ignored: they change nothing that runs."""
    h = hashlib.sha256()
    for name in sorted(parts):
        h.update(name.encode() + b"\0" + _TIMESTAMP.sub("", parts[name]).encode() + b"\0")
    for name in STATIC_SOURCES + STATIC_HEADERS + ("link_mavlink.c",):
        if (TEMPLATES / name).exists():
            h.update((TEMPLATES / name).read_bytes())
    h.update(json.dumps(extra, sort_keys=True).encode())
    return h.hexdigest()[:16]


def build_firmware(
    controller_sources: dict[str, str],
    wl: WireLayout,
    bus: str = "can",
    scales: wire.MavScales | None = None,
    build_root: Path = DEFAULT_BUILD_ROOT,
    cc: str = "gcc",
    extra_cflags: tuple[str, ...] = (),
) -> Firmware:
    """Render, generate and compile the firmware for `bus` ("can" or "mavlink"); cached."""
    if bus not in ("can", "mavlink"):
        raise ValueError(f"unknown bus {bus!r}")
    scales = scales or wire.MavScales()
    rendered = render_layout_sources(wl, scales)
    sources = {**controller_sources, **rendered}
    key = _digest(sources, {"bus": bus, "cc": cc, "cflags": list(CFLAGS + extra_cflags)})
    out = build_root / f"fw-{bus}-{key}"
    exe = out / "rover_fw"
    dbc = out / "rover_can.dbc"
    if exe.exists():
        return Firmware(exe, out, bus, wl, dbc)
    build_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=build_root, prefix=f"fw-{bus}-tmp-"))
    for name, text in sources.items():
        (tmp / name).write_text(text)
    for name in STATIC_SOURCES + STATIC_HEADERS + (("link_mavlink.c",) if bus == "mavlink" else ()):
        shutil.copy2(TEMPLATES / name, tmp / name)
    cmd = [cc, *CFLAGS, *extra_cflags, "-I", "."]
    srcs = [*STATIC_SOURCES, "controller.c"]
    if bus == "can":
        _run([sys.executable, "-m", "cantools", "generate_c_source", "rover_can.dbc", "-o", "."], tmp)
        srcs += ["link_can.c", "rover_can.c"]
        cmd += ["-DFW_BUS_CAN"]
    else:
        mav = mavlink_headers(build_root)
        srcs += ["link_mavlink.c"]
        # mavgen's headers are not -Wextra clean (casts, unused parameters): quiet them as system headers.
        cmd += ["-DFW_BUS_MAVLINK", "-isystem", str(mav), "-Wno-address-of-packed-member"]
    _run([*cmd, *srcs, "-o", "rover_fw", "-lm"], tmp)
    try:
        os.replace(tmp, out)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return Firmware(out / "rover_fw", out, bus, wl, dbc)
