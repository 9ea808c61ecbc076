"""Run the compiled firmware as its own process against the simulator, over CAN or MAVLink.

The same C controller `toolkit export` produces, inside the firmware main loop, drives the
simulated rover through a bus in lockstep (the simulator owns the clock), while the harness checks
every command bit for bit against the Python reference network and, without faults, the whole
episode against the in-process run that models the bus quantisation. Faults (`--fault`) exercise
the failsafe: drop:P, delay:MS, dup:P, corrupt:P (each optionally @A-B), stop@A-B, kill@A-B.

Exit status: 0 when bit-identical (with faults: every command matched, the firmware survived and
no fault's verdict is "fail"; with --require-faults also every fault fully exercised), 1 otherwise,
2 on a usage error. Usage errors are found before anything is built or run: numbers out of range,
fault specs, the scenario, a SocketCAN interface that is not there, output paths that cannot be
written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import tempfile
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "source",
        type=Path,
        metavar="PATH",
        help="champion bundle, pickled genome (with --config) or network JSON",
    )
    p.add_argument(
        "--config", type=Path, default=None, metavar="FILE", help="neat-python INI for a plain pickled genome"
    )
    p.add_argument(
        "--bus", choices=("can", "mavlink"), default="can", help="the wire between simulator and firmware"
    )
    p.add_argument("--scenario", default=None, help="scenario (default: the champion's)")
    p.add_argument(
        "--seed", type=int, default=0, metavar="S", help="episode seed (also seeds the fault plan)"
    )
    p.add_argument(
        "--steps", type=int, default=None, metavar="N", help="stop after N steps (default: the whole episode)"
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="inject a fault, repeatable: drop:P, delay:MS, dup:P, corrupt:P [@A-B], stop@A-B, kill@A-B",
    )
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        metavar="FILE",
        help="record every frame: CAN via can.Logger (.log candump, .asc, .blf...), MAVLink raw stream",
    )
    p.add_argument("--report", type=Path, default=None, metavar="FILE", help="write the JSON report here")
    p.add_argument(
        "--deadline-ms",
        type=int,
        default=200,
        metavar="MS",
        help="failsafe deadline in simulated time, 10..10000 (default 200)",
    )
    p.add_argument(
        "--max-time",
        type=float,
        default=None,
        metavar="SECONDS",
        dest="max_time_s",
        help="episode length (default: the one the champion was trained with, else the task limit)",
    )
    p.add_argument(
        "--control-dt",
        type=float,
        default=None,
        metavar="SECONDS",
        dest="control_dt",
        help="control period (default: the champion's trained one, else 0.1)",
    )
    p.add_argument(
        "--require-faults",
        action="store_true",
        help="exit 1 unless every --fault was fully exercised (not cut short by the end of the run)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace steps at wall-clock speed (firmware watchdog on wall time too)",
    )
    p.add_argument("--fd", action="store_true", help="CAN FD: 64-byte LIDAR frames (31 ranges each)")
    p.add_argument(
        "--channel",
        default=None,
        metavar="IFACE",
        help="SocketCAN interface (e.g. vcan0) instead of the user-space udp_vcan bus",
    )
    p.add_argument("--sign", action="store_true", help="MAVLink2 signing with the fixed SITL key")
    p.add_argument(
        "--gcs-port",
        type=int,
        default=None,
        metavar="PORT",
        help="also send MAVLink telemetry to a ground station on 127.0.0.1:PORT",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=2.0,
        metavar="SECONDS",
        help="wall-clock wait for each firmware reply before the step goes on without it",
    )


def _socketcan_missing(channel: str) -> str | None:
    """Why SocketCAN interface `channel` cannot be opened here, or None when it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no SocketCAN (AF_CAN)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"this kernel has no SocketCAN ({exc.strerror or exc})"
    try:
        s.bind((channel,))
    except OSError as exc:
        return f"no SocketCAN interface {channel!r} ({exc.strerror or exc})"
    finally:
        s.close()
    return None


def check_output_path(path: Path, flag: str) -> None:
    """Refuse, before the run, an output path that cannot be written: toolkit.paths' checks (a
    directory, a path under a file, permission bits), then a probe that creates (and removes) a
    scratch file beside it, which also catches what permission bits do not say (root, a
    read-only file system)."""
    from toolkit.paths import writable_file

    writable_file(path, flag)
    parent = path.parent
    while not parent.exists():  # the run creates missing directories: the first existing one decides
        parent = parent.parent
    try:
        if path.exists():
            with open(path, "ab"):
                pass
        else:
            with tempfile.NamedTemporaryFile(dir=parent, prefix=".sitl-probe-"):
                pass
    except OSError as exc:
        raise ToolkitError(f"{flag} {path}: cannot be written ({exc.strerror or exc})") from None


def check_args(args: argparse.Namespace) -> None:
    """Every bound on the options, as one-line usage errors, before any work starts."""
    from hil.faults import FaultSpecError, parse_faults
    from hil.sitl import DEADLINE_MS_RANGE

    lo, hi = DEADLINE_MS_RANGE
    if not lo <= args.deadline_ms <= hi:
        raise ToolkitError(f"--deadline-ms must be in [{lo}, {hi}] ms, got {args.deadline_ms}")
    if args.gcs_port is not None and not 1 <= args.gcs_port <= 65535:
        raise ToolkitError(f"--gcs-port must be a port in 1..65535, got {args.gcs_port}")
    if args.steps is not None and args.steps < 1:
        raise ToolkitError(f"--steps must be at least 1, got {args.steps}")
    if args.seed < 0:
        raise ToolkitError(f"--seed must be non-negative, got {args.seed}")
    for flag, value in (
        ("--timeout", args.timeout),
        ("--max-time", args.max_time_s),
        ("--control-dt", args.control_dt),
    ):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ToolkitError(f"{flag} must be a positive number of seconds, got {value:g}")
    if args.control_dt is not None and args.control_dt > 10.0:
        raise ToolkitError(f"--control-dt must be at most 10 s, got {args.control_dt:g}")
    try:
        parse_faults(args.fault)
    except FaultSpecError as exc:
        raise ToolkitError(str(exc)) from None
    if args.channel and args.bus != "can":
        raise ToolkitError("--channel selects a SocketCAN interface and needs --bus can")
    if args.sign and args.bus != "mavlink":
        raise ToolkitError("--sign is MAVLink2 signing and needs --bus mavlink")
    if args.gcs_port is not None and args.bus != "mavlink":
        raise ToolkitError("--gcs-port sends MAVLink telemetry and needs --bus mavlink")
    if args.channel:
        why = _socketcan_missing(args.channel)
        if why:
            raise ToolkitError(
                f"--channel {args.channel}: {why}; leave --channel out to use the user-space udp_vcan bus"
            )
    for flag, path in (("--report", args.report), ("--log", args.log)):
        if path is not None:
            check_output_path(path, flag)
    if args.log is not None and args.bus == "can":
        from can.io.logger import MESSAGE_WRITERS

        suffixes = [x.lower() for x in args.log.suffixes]
        if suffixes[-1:] == [".gz"]:  # python-can compresses any of its formats
            suffixes.pop()
        if suffixes[-1:] == [] or suffixes[-1] not in MESSAGE_WRITERS:
            raise ToolkitError(
                f"--log {args.log}: python-can writes no such log format (use .log for candump, or "
                f"{', '.join(sorted(MESSAGE_WRITERS))})"
            )
    if not args.source.exists():
        raise ToolkitError(f"{args.source}: no such file")


def _print_then_write(report: dict[str, Any], summary: dict[str, Any], path: Path | None) -> None:
    """The result goes to stdout first, so a report that fails to write loses nothing printed."""
    print(json.dumps(summary, indent=2, default=str), flush=True)
    if path is None:
        return
    text = json.dumps(report, indent=2, default=str) + "\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and not path.is_file():  # a device or pipe: write in place, never replace it
            with open(path, "w") as fh:
                fh.write(text)
        else:  # whole or not at all: a failed write leaves no half report
            tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
            try:
                tmp.write_text(text)
                os.replace(tmp, path)
            finally:
                tmp.unlink(missing_ok=True)
    except OSError as exc:
        raise ToolkitError(
            f"--report {path}: cannot be written ({exc.strerror or exc}); the result is above"
        ) from None


def run(args: argparse.Namespace) -> int:
    from hil.build import BuildError
    from hil.firmware import FirmwareError
    from hil.sitl import (
        VERDICT_FAIL,
        VERDICT_PASS,
        SitlOptions,
        run_sitl,
        scenario_max_time,
    )
    from hil.wire import WireError
    from toolkit.controllers import controller_from_source

    check_args(args)
    ctrl = controller_from_source(args.source, args.config)
    if args.scenario and args.scenario != ctrl.scenario:
        if ctrl.source_kind == "bundle":  # as eval and verify: a champion runs on its own task
            raise ToolkitError(
                f"{args.source}: champion was evolved for scenario {ctrl.scenario!r}, not {args.scenario!r}"
            )
        ctrl.max_time_s = scenario_max_time(args.scenario)  # an unknown scenario: one line, now
        ctrl.scenario = args.scenario
    opts = SitlOptions(
        bus=args.bus,
        seed=args.seed,
        steps=args.steps,
        faults=list(args.fault),
        log=str(args.log) if args.log else None,
        deadline_ms=args.deadline_ms,
        realtime=args.realtime,
        fd=args.fd,
        channel=args.channel,
        reply_timeout_s=args.timeout,
        sign=args.sign,
        gcs_port=args.gcs_port,
        max_time_s=args.max_time_s,
        control_dt=args.control_dt,
    )
    if args.log is not None:
        args.log.parent.mkdir(parents=True, exist_ok=True)  # checked above; the link opens the file
    try:
        report = run_sitl(ctrl, opts)
    except (BuildError, FirmwareError) as exc:
        raise ToolkitError(f"firmware: {exc}") from None
    except WireError as exc:  # run_sitl checks the wire first, before any firmware is built
        name = ctrl.layout.get("name", "?") if isinstance(ctrl.layout, dict) else "?"
        raise ToolkitError(f"{args.source}: layout {name!r} cannot go over the SITL wire: {exc}") from None
    report["source"] = str(args.source)
    summary = {
        k: report.get(k)
        for k in (
            "bus",
            "steps",
            "bit_identical",
            "frames_sent",
            "frames_dropped",
            "failsafe_events",
            "fitness",
            "success",
            "steps_per_s",
            "firmware_crashed",
            "error",
        )
    }
    summary["episode"] = report["episode"]
    if report["faults"]:
        summary["faults"] = {r["requested"]: r["verdict"] for r in report["faults"]}
    _print_then_write(report, summary, args.report)
    if report.get("error"):
        raise ToolkitError(report["error"])
    if not report["faults"]:
        return 0 if report["bit_identical"] else 1
    verdicts = [r["verdict"] for r in report["faults"]]
    ok = (
        report["mismatched_steps"] == 0
        and not report["firmware_crashed"]
        and report["reply_timeouts"] == 0
        and VERDICT_FAIL not in verdicts
    )
    if args.require_faults and any(v != VERDICT_PASS for v in verdicts):
        ok = False
    return 0 if ok else 1
