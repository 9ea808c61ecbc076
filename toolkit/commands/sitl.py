"""Run the compiled firmware as its own process against the simulator, over CAN or MAVLink.

The same C controller `toolkit export` produces, inside the firmware main loop, drives the
simulated rover through a bus in lockstep (the simulator owns the clock), while the harness checks
every command bit for bit against the Python reference network and, without faults, the whole
episode against the in-process run that models the bus quantisation. Faults (`--fault`) exercise
the failsafe: drop:P, delay:MS, dup:P, corrupt:P (each optionally @A-B), stop@A-B, kill@A-B.

Exit status: 0 when bit-identical (with faults: every command matched and the firmware survived),
1 otherwise, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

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
        help="failsafe deadline in simulated time (default 200)",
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


def run(args: argparse.Namespace) -> int:
    from hil.build import BuildError
    from hil.faults import FaultSpecError, parse_faults
    from hil.firmware import FirmwareError
    from hil.sitl import SitlOptions, controller_from_source, run_sitl
    from hil.wire import WireError

    try:
        parse_faults(args.fault)
    except FaultSpecError as exc:
        raise ToolkitError(str(exc)) from None
    if args.channel and args.bus != "can":
        raise ToolkitError("--channel selects a SocketCAN interface and needs --bus can")
    if not args.source.exists():
        raise ToolkitError(f"{args.source}: no such file")
    ctrl = controller_from_source(args.source, args.config)
    if args.scenario:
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
    )
    try:
        report = run_sitl(ctrl, opts)
    except (BuildError, FirmwareError) as exc:
        raise ToolkitError(f"firmware: {exc}") from None
    except WireError as exc:  # run_sitl checks the wire first, before any firmware is built
        name = ctrl.layout.get("name", "?") if isinstance(ctrl.layout, dict) else "?"
        raise ToolkitError(f"{args.source}: layout {name!r} cannot go over the SITL wire: {exc}") from None
    report["source"] = str(args.source)
    text = json.dumps(report, indent=2, default=str)
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(text + "\n")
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
    print(json.dumps(summary, indent=2, default=str))
    if report.get("error"):
        raise ToolkitError(report["error"])
    ok = (
        report["bit_identical"]
        if not report["faults"]
        else (
            report["mismatched_steps"] == 0
            and not report["firmware_crashed"]
            and report["reply_timeouts"] == 0
        )
    )
    return 0 if ok else 1
