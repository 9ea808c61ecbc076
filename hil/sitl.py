"""The lockstep SITL loop: the simulator owns the clock, the firmware is a separate process.

Per step: encode the observation as sensor frames, let the fault plan decide what is delivered,
send it and a SYNC that closes the exchange, wait (with a timeout, so nothing can deadlock) for
the firmware's command and status, check them against the Python model of the firmware driven by
the reference network (bit for bit), apply the command to the rover, step physics once.

A repeated frame never steps physics twice: the simulator steps exactly once per loop iteration
whatever arrives. When no reply comes (SYNC dropped, firmware dead), the rover side holds the last
command until the deadline and then stops, as a motor controller's own watchdog would.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil import wire
from hil.build import DEFAULT_BUILD_ROOT, build_firmware
from hil.core_model import CoreModel
from hil.faults import FaultPlan, parse_faults
from hil.firmware import FirmwareError, FirmwareProcess


class ReferenceNet:
    """The Python reference network (neat-python), with the interface the core model needs."""

    def __init__(self, genome: Any, config: Any, feed_forward: bool) -> None:
        import neat

        self.feed_forward = feed_forward
        cls = neat.nn.FeedForwardNetwork if feed_forward else neat.nn.RecurrentNetwork
        self.net = cls.create(genome, config)

    def activate(self, inputs: Sequence[float]) -> list[float]:
        return list(self.net.activate(list(inputs)))

    def reset(self) -> None:
        if not self.feed_forward:
            self.net.reset()


@dataclass
class Controller:
    """What SITL runs: the generated C sources, the matching reference network and the layout."""

    sources: dict[str, str]
    make_reference: Callable[[], Any]  # -> object with activate(list) -> list and reset()
    layout: dict[str, Any]
    scenario: str = "indoor"
    max_time_s: float = 300.0
    name: str = "controller"


def controller_from_genome(
    genome: Any,
    config: Any,
    feed_forward: bool,
    layout: dict[str, Any],
    scenario: str = "indoor",
    max_time_s: float = 300.0,
) -> Controller:
    """Compile a genome with the real genome compiler (codegen) into controller.h/.c."""
    from codegen.ir import compile_genome
    from codegen.render import render

    program = compile_genome(genome, config.genome_config, feed_forward)
    files = render(program, "c", "controller")
    sources = {k: v for k, v in files.items() if k in ("controller.h", "controller.c")}
    if set(sources) != {"controller.h", "controller.c"}:
        raise RuntimeError(f"codegen rendered {sorted(files)}, expected controller.h and controller.c")
    return Controller(
        sources, lambda: ReferenceNet(genome, config, feed_forward), layout, scenario, max_time_s
    )


def controller_from_source(path: str | Path, config_path: str | Path | None = None) -> Controller:
    """A champion bundle, pickled genome or network JSON, loaded by the toolkit's safe loader."""
    from toolkit.sources import load_source

    loaded = load_source(path, config_path)
    layout = loaded.layout
    if layout is None:
        from sim.layout import make_layout

        layout = make_layout().to_dict()
    meta = getattr(loaded, "meta", {}) or {}
    scenario = str(meta.get("scenario") or layout.get("scenario") or "indoor")
    return controller_from_genome(loaded.genome, loaded.config, loaded.feed_forward, layout, scenario)


@dataclass
class SitlOptions:
    bus: str = "can"
    seed: int = 0
    steps: int | None = None
    faults: list[str] = field(default_factory=list)
    log: str | None = None
    deadline_ms: int = 200
    realtime: bool = False
    fd: bool = False
    channel: str | None = None  # SocketCAN interface (CAN only); None: user-space udp_vcan
    reply_timeout_s: float = 2.0
    sign: bool = False
    compare_inprocess: bool = True
    gcs_port: int | None = None
    build_root: Path = DEFAULT_BUILD_ROOT
    control_dt: float = 0.1
    episodes: int = 1  # > 1: back-to-back episodes against one firmware process (soak)
    v_max_mps: float = 1.0
    omega_max_rps: float = 1.0


def make_env(ctrl: Controller, opts: SitlOptions) -> Any:
    from toolkit.evaluators import EnvSpec

    return EnvSpec(ctrl.scenario, ctrl.layout, ctrl.max_time_s, opts.control_dt).make()


def make_link(wl: wire.WireLayout, opts: SitlOptions) -> Any:
    if opts.bus == "can":
        from hil.can_link import CanSimLink

        return CanSimLink(wl, channel=opts.channel, log_path=opts.log)
    from hil.mavlink_link import MavlinkSimLink

    return MavlinkSimLink(
        wl, wire.MavScales(opts.v_max_mps, opts.omega_max_rps), sign=opts.sign, log_path=opts.log
    )


class QuantisedPolicy:
    """In-process policy that models the bus exactly: quantised inputs in, quantised command out."""

    def __init__(self, net: Any, wl: wire.WireLayout, bus: str, scales: wire.MavScales) -> None:
        self.net, self.wl, self.bus, self.scales = net, wl, bus, scales

    def reset(self) -> None:
        self.net.reset()

    def __call__(self, obs: Any) -> np.ndarray:
        if self.bus == "can":
            from hil.can_db import quantise_observation_can

            inputs = quantise_observation_can(obs, self.wl)
            out = self.net.activate(inputs)
            v, w = wire.quantise_command(out)
            return np.array([wire.raw_to_unit(v), wire.raw_to_unit(w)], dtype=np.float64)
        from hil.mavlink_link import quantise_observation_mavlink

        out = self.net.activate(quantise_observation_mavlink(obs, self.wl))
        vx, yaw = wire.mav_command(out, self.scales)
        return np.array(wire.mav_action(vx, yaw, self.scales), dtype=np.float64)


def run_inprocess(ctrl: Controller, opts: SitlOptions, steps: int | None = None) -> Any:
    """The in-process episode that models the same bus quantisation (sim.episode.run_episode)."""
    from sim.episode import run_episode

    wl = wire.wire_layout(ctrl.layout, fd=opts.fd)
    env = make_env(ctrl, opts)
    try:
        policy = QuantisedPolicy(
            ctrl.make_reference(), wl, opts.bus, wire.MavScales(opts.v_max_mps, opts.omega_max_rps)
        )
        return run_episode(env, policy, opts.seed, max_steps=steps)
    finally:
        env.close()


def _t_ms(info: dict[str, Any]) -> int:
    return int(round(float(info.get("sim_time", 0.0)) * 1000.0))


def run_sitl(ctrl: Controller, opts: SitlOptions) -> dict[str, Any]:
    """One SITL episode; returns the report (see docs/sitl.md). Never hangs, never raises on faults."""
    wl = wire.wire_layout(ctrl.layout, fd=opts.fd)
    wire.require_bus(wl, opts.bus)  # before a firmware is built for a wire that cannot carry it
    scales = wire.MavScales(opts.v_max_mps, opts.omega_max_rps)
    fw = build_firmware(ctrl.sources, wl, opts.bus, scales, build_root=opts.build_root)
    plan = FaultPlan(parse_faults(opts.faults), seed=opts.seed)
    link = make_link(wl, opts)
    fw_args = [*link.firmware_args(), "--deadline-ms", str(opts.deadline_ms)]
    fw_args += ["--wall-deadline-ms", str(opts.deadline_ms if opts.realtime else 0)]
    if opts.gcs_port:
        fw_args += ["--gcs-port", str(opts.gcs_port)]
    if opts.sign:
        fw_args += ["--sign"]
    proc = FirmwareProcess(fw.exe, fw_args)
    env = make_env(ctrl, opts)
    ref = ctrl.make_reference()

    def new_model() -> CoreModel:
        return CoreModel(
            wl.width,
            len(wl.parts_can if opts.bus == "can" else wl.parts_mavlink),
            opts.deadline_ms,
            ref.activate,
            ref.reset,
        )

    report: dict[str, Any] = {
        "bus": opts.bus,
        "transport": ("socketcan:" + opts.channel)
        if opts.channel
        else ("udp_vcan" if opts.bus == "can" else "udp"),
        "fd": opts.fd,
        "seed": opts.seed,
        "scenario": ctrl.scenario,
        "faults": [f.describe() for f in plan.faults],
        "deadline_ms": opts.deadline_ms,
        "realtime": opts.realtime,
        "firmware": str(fw.exe),
        "layout": wl.to_dict(),
    }
    model = new_model()
    steps_done = 0
    compared = mismatches = timeouts = 0
    first_mismatch: dict[str, Any] | None = None
    failsafe_events: list[list[int | None]] = []
    modes: list[int | None] = []
    actions: list[list[float]] = []
    trajectory: list[list[float]] = []
    last_action = (0.0, 0.0)
    last_cmd_ms = 0
    rover_stops = 0
    down_steps: list[int] = []
    in_failsafe = False
    last_fresh_ms: int | None = None
    failsafe_latency_ms: list[int] = []
    watchdog_violations: list[int] = []
    episodes: list[dict[str, Any]] = []
    ep_start = 0
    info: dict[str, Any] = {}
    rss: list[int] = []
    t_wall0 = time.monotonic()
    error: str | None = None
    try:
        link.attach(proc.start())
        obs, info = env.reset(seed=opts.seed)
        ref.reset()
        model = new_model()
        trajectory.append(list(map(float, info["pose"])))
        max_steps = opts.steps if opts.steps is not None else math.inf
        step = 0  # global step (fault windows), frame = step within the episode + 1
        last_fresh_ms = None
        while step < max_steps:
            t_ms = _t_ms(info)
            frame = step - ep_start + 1
            link.sim_time_s = t_ms / 1000.0
            if plan.kill_at(step):
                proc.kill()
            if plan.restart_at(step):
                link.attach(proc.start())
                model = new_model()  # a fresh firmware knows nothing, and neither does its model
                last_fresh_ms = None
            sensors = link.sensor_payloads(obs, frame, t_ms)
            sync = link.sync_payload(frame, t_ms)
            delivered = plan.deliver(step, t_ms, sensors, sync, lambda p, how: link.corrupt(p, how, plan.rng))
            alive = proc.alive()
            expect_reply = False
            expected = None
            for o in delivered:
                link.send(o.payload)
                if alive and link.model_rx(model, o.payload):
                    expect_reply = True
                    expected = link.expected(model)  # the firmware answers at this very SYNC
            reply = link.await_reply(frame, t_ms, opts.reply_timeout_s) if (alive and expect_reply) else None
            if alive and expect_reply and reply is None:
                timeouts += 1
            proc.check()
            if reply is not None:
                compared += 1
                exp, got = expected, link.observed(reply)
                if exp != got:
                    mismatches += 1
                    if first_mismatch is None:
                        first_mismatch = {
                            "step": step,
                            "expected": repr(exp),
                            "firmware": repr(got),
                            "inputs": model.last_inputs,
                            "outputs": model.last_outputs,
                        }
                action = reply.action
                last_action, last_cmd_ms = action, t_ms
                modes.append(reply.mode)
                if last_fresh_ms is None:
                    last_fresh_ms = t_ms  # first SYNC this firmware process saw: its boot time
                age = t_ms - last_fresh_ms
                # the watchdog, judged in simulated time at every SYNC the firmware received:
                # FAILSAFE exactly when no complete set for >= deadline
                if reply.mode != wire.MODE_FRESH and (reply.mode == wire.MODE_FAILSAFE) != (
                    age >= opts.deadline_ms
                ):
                    watchdog_violations.append(step)
                if reply.mode == wire.MODE_FRESH:
                    last_fresh_ms = t_ms
                if reply.mode == wire.MODE_FAILSAFE and not in_failsafe:
                    in_failsafe = True
                    failsafe_events.append([step, None])
                    failsafe_latency_ms.append(age)
                elif reply.mode == wire.MODE_FRESH and in_failsafe:
                    in_failsafe = False
                    failsafe_events[-1][1] = step
            else:
                modes.append(None)
                if step in plan.firmware_down_steps:
                    down_steps.append(step)
                # rover-side watchdog: hold the last command until the deadline, then stop
                if t_ms - last_cmd_ms >= opts.deadline_ms:
                    if last_action != (0.0, 0.0):
                        rover_stops += 1
                    last_action = (0.0, 0.0)
                action = last_action
            actions.append([float(action[0]), float(action[1])])
            obs, _r, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float64))
            trajectory.append(list(map(float, info["pose"])))
            steps_done += 1
            step += 1
            if proc.alive() and step % 500 == 0:
                r = proc.rss_kib()
                if r is not None:
                    rss.append(r)
            if opts.realtime:
                ahead = (t_wall0 + step * opts.control_dt) - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
            if terminated or truncated:
                episodes.append(
                    {
                        "seed": opts.seed + len(episodes),
                        "steps": step - ep_start,
                        "fitness": float(info.get("fitness", 0.0)),
                        "success": bool(info.get("success", False)),
                    }
                )
                if len(episodes) >= opts.episodes:
                    break
                # next episode, same firmware: its frame counter goes back to 1, which the
                # firmware must read as "the simulator restarted" (reset, boot state)
                obs, info = env.reset(seed=opts.seed + len(episodes))
                ep_start = step
                in_failsafe = False
                last_fresh_ms = None
        if steps_done > ep_start and (not episodes or sum(e["steps"] for e in episodes) < steps_done):
            episodes.append(
                {
                    "seed": opts.seed + len(episodes),
                    "steps": steps_done - ep_start,
                    "fitness": float(info.get("fitness", 0.0)),
                    "success": bool(info.get("success", False)),
                    "complete": False,
                }
            )
    except FirmwareError as exc:
        error = str(exc)
    finally:
        proc.check()
        crashed = list(proc.crashes)
        rc = proc.stop()
        link.close()
        env.close()
    wall = time.monotonic() - t_wall0
    report.update(
        {
            "steps": steps_done,
            "compared_steps": compared,
            "mismatched_steps": mismatches,
            "first_mismatch": first_mismatch,
            "reply_timeouts": timeouts,
            "frames_sent": link.frames_sent,
            "frames_received": link.frames_received,
            "frames_dropped": plan.dropped,
            "fault_counts": plan.summary(),
            "failsafe_events": failsafe_events,
            "failsafe_latency_ms": failsafe_latency_ms,
            "failsafe_within_deadline": not watchdog_violations,
            "watchdog_violations": watchdog_violations[:20],
            "stopped_in_failsafe": all(
                actions[i] == [0.0, 0.0] for i, m in enumerate(modes) if m == wire.MODE_FAILSAFE
            ),
            "rover_side_stops": rover_stops,
            # every failsafe left again, unless the run ended inside a fault window
            "control_resumed": all(e[1] is not None for e in failsafe_events[:-1])
            and (
                not failsafe_events or failsafe_events[-1][1] is not None or plan.any_active(steps_done - 1)
            ),
            "stopped_while_firmware_down": all(
                actions[i] == [0.0, 0.0]
                for i in down_steps
                if i - down_steps[0] >= opts.deadline_ms / (opts.control_dt * 1000)
            )
            if down_steps
            else True,
            "firmware_counters": model.counters(),
            "firmware_starts": proc.starts,
            "firmware_kills": proc.kills,
            "firmware_crashed": bool(crashed),
            "firmware_crash_status": crashed,
            "firmware_exit_status": rc,
            "firmware_rss_kib": rss,
            "episodes": episodes,
            "fitness": float(info.get("fitness", 0.0)),
            "success": bool(info.get("success", False)),
            "wall_s": round(wall, 3),
            "steps_per_s": round(steps_done / wall, 1) if wall > 0 else None,
            "error": error,
            "signed_messages_received": getattr(link, "signed_seen", None),
            "modes": {wire.MODE_NAMES[m]: modes.count(m) for m in wire.MODE_NAMES},
        }
    )
    bit_identical = error is None and not crashed and mismatches == 0 and timeouts == 0 and compared > 0
    if opts.compare_inprocess and not plan.faults and error is None and opts.episodes == 1:
        ep = run_inprocess(ctrl, opts, steps=steps_done)
        traj = np.asarray(trajectory, dtype=np.float64)
        same_traj = ep.trajectory.shape == traj.shape and bool(
            np.array_equal(ep.trajectory.view(np.uint64), traj.view(np.uint64))
        )
        same_actions = bool(
            np.array_equal(np.asarray(actions, dtype=np.float64).view(np.uint64), ep.actions.view(np.uint64))
        )
        same_fit = float(ep.fitness).hex() == float(report["fitness"]).hex()
        report["inprocess"] = {
            "fitness": float(ep.fitness),
            "success": bool(ep.success),
            "steps": int(ep.steps),
            "trajectory_identical": same_traj,
            "actions_identical": same_actions,
            "fitness_identical": same_fit,
        }
        bit_identical = bit_identical and same_traj and same_actions and same_fit
    report["bit_identical"] = bool(bit_identical)
    report["trajectory_end"] = trajectory[-1] if trajectory else None
    return report
