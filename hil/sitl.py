"""The lockstep SITL loop: the simulator owns the clock, the firmware is a separate process.

Per step: encode the observation as sensor frames, let the fault plan decide what is delivered,
send it and a SYNC that closes the exchange, wait (with a timeout, so nothing can deadlock) for
the firmware's command and status, check them against the Python model of the firmware driven by
the reference network (bit for bit), apply the command to the rover, step physics once.

A repeated frame never steps physics twice: the simulator steps exactly once per loop iteration
whatever arrives. When no reply comes (SYNC dropped, firmware dead), the rover side holds the last
command until the deadline and then stops, as a motor controller's own watchdog would.

The report (docs/sitl.md) judges each requested fault on its own (`fault_records`): what was
asked, what of it the run reached, what it did, and a verdict; a field that means nothing for a
run (a failsafe verdict without faults, a restart after a run that ended inside the kill window)
is absent rather than `true`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from codegen.errors import UserError
from hil import wire
from hil.build import DEFAULT_BUILD_ROOT, build_firmware
from hil.core_model import CoreModel
from hil.faults import Fault, FaultPlan, parse_faults
from hil.firmware import FirmwareError, FirmwareProcess
from sim.scenarios import Scenario, UnknownScenario, get_scenario

# Lockstep runs stamp their logs (CAN .log/.asc, MAVLink .tlog) with this fixed epoch plus the
# simulated time: absolute times, as candump writes them, that do not depend on when the run was
# made, so two runs of one seed write identical logs. 2025-01-01 00:00:00 UTC.
LOCKSTEP_LOG_EPOCH_S = 1735689600.0
DEFAULT_CONTROL_DT_S = 0.1
# The firmware's watchdog deadline: below 10 ms is noise, above 10 s is no watchdog (main_posix.c
# refuses anything else too, so a -1 can never wrap to 4294967295 ms and switch it off).
DEADLINE_MS_RANGE = (10, 10_000)

VERDICT_PASS, VERDICT_FAIL = "pass", "fail"
VERDICT_NOT_EXERCISED, VERDICT_INCOMPLETE = "not exercised", "incomplete"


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
    """What SITL runs: the generated C sources, the matching reference network and the layout.

    `max_time_s` and `control_dt` are the episode the controller was trained on (a bundle's
    command line), else the scenario's defaults; `episode_from` says which, for the report.
    """

    sources: dict[str, str]
    make_reference: Callable[[], Any]  # -> object with activate(list) -> list and reset()
    layout: dict[str, Any]
    scenario: str = "indoor"
    max_time_s: float = 300.0
    name: str = "controller"
    control_dt: float = DEFAULT_CONTROL_DT_S
    episode_from: dict[str, str] = field(default_factory=dict)  # {"max_time_s": "bundle", ...}
    source_kind: str = ""  # "bundle", "pickle" or "json" (controller_from_source)


def controller_from_genome(
    genome: Any,
    config: Any,
    feed_forward: bool,
    layout: dict[str, Any],
    scenario: str = "indoor",
    max_time_s: float = 300.0,
    control_dt: float = DEFAULT_CONTROL_DT_S,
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
        sources,
        lambda: ReferenceNet(genome, config, feed_forward),
        layout,
        scenario,
        max_time_s,
        control_dt=control_dt,
    )


def scenario_entry(scenario: str) -> Scenario:
    """The scenario's registry entry; an unknown scenario is a one-line user error."""
    try:
        return get_scenario(scenario)
    except UnknownScenario as exc:
        raise UserError(str(exc)) from None


def scenario_max_time(scenario: str) -> float:
    """The task's time limit (sim.scenarios)."""
    return scenario_entry(scenario).max_time_s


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
    control_dt: float | None = None  # None: the controller's (trained) control period
    max_time_s: float | None = None  # None: the controller's (trained) episode length
    episodes: int = 1  # > 1: back-to-back episodes against one firmware process (soak)
    v_max_mps: float = 1.0
    omega_max_rps: float = 1.0


def episode_settings(ctrl: Controller, opts: SitlOptions) -> dict[str, Any]:
    """The episode this run uses and where each setting came from (an option overrides)."""
    max_time = opts.max_time_s if opts.max_time_s is not None else ctrl.max_time_s
    dt = opts.control_dt if opts.control_dt is not None else ctrl.control_dt
    return {
        "max_time_s": float(max_time),
        "max_time_from": "--max-time"
        if opts.max_time_s is not None
        else ctrl.episode_from.get("max_time_s", "controller"),
        "control_dt_s": float(dt),
        "control_dt_from": "--control-dt"
        if opts.control_dt is not None
        else ctrl.episode_from.get("control_dt", "controller"),
    }


def make_env(ctrl: Controller, opts: SitlOptions) -> Any:
    """The reference env of the controller's scenario, with this run's episode settings."""
    import gymnasium

    import sim  # noqa: F401  (registers the env ids)

    ep = episode_settings(ctrl, opts)
    env_id = scenario_entry(ctrl.scenario).env_id
    return gymnasium.make(env_id, layout=ctrl.layout, max_time_s=ep["max_time_s"], control_dt=ep["control_dt_s"])


def log_epoch(opts: SitlOptions) -> float:
    """The absolute time of simulated time 0 in logs: the real start with --realtime, else fixed."""
    return time.time() if opts.realtime else LOCKSTEP_LOG_EPOCH_S


def make_link(wl: wire.WireLayout, opts: SitlOptions, epoch_s: float = LOCKSTEP_LOG_EPOCH_S) -> Any:
    if opts.bus == "can":
        from hil.can_link import CanSimLink

        return CanSimLink(wl, channel=opts.channel, log_path=opts.log, log_epoch_s=epoch_s)
    from hil.mavlink_link import MavlinkSimLink

    return MavlinkSimLink(
        wl,
        wire.MavScales(opts.v_max_mps, opts.omega_max_rps),
        sign=opts.sign,
        log_path=opts.log,
        realtime=opts.realtime,
        log_epoch_s=epoch_s,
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


@dataclass
class Trace:
    """What happened at each global step of a run (index = step), for the report and fault verdicts."""

    t_ms: list[int] = field(default_factory=list)  # simulated time at the step's exchange
    modes: list[int | None] = field(default_factory=list)  # firmware mode of the reply; None: no reply
    actions: list[list[float]] = field(default_factory=list)  # what the rover was driven with
    mismatch_steps: list[int] = field(default_factory=list)
    timeout_steps: list[int] = field(default_factory=list)
    watchdog_violations: list[int] = field(default_factory=list)
    failsafe_events: list[list[int | None]] = field(default_factory=list)  # [entered, left or None]
    failsafe_latency_ms: list[int] = field(default_factory=list)  # per event: data age at entry
    trajectory: list[list[float]] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)
    compared: int = 0
    rover_stops: int = 0
    first_mismatch: dict[str, Any] | None = None
    rss: list[int] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.actions)

    def stopped(self, i: int) -> bool:
        return self.actions[i] == [0.0, 0.0]


class _Lockstep:
    """One SITL run's moving parts: firmware process, link, env, model; `run` fills a Trace."""

    def __init__(self, ctrl: Controller, opts: SitlOptions, wl: wire.WireLayout, exe: Path) -> None:
        self.ctrl, self.opts, self.wl = ctrl, opts, wl
        self.plan = FaultPlan(parse_faults(opts.faults), seed=opts.seed)
        self.link = make_link(wl, opts, log_epoch(opts))
        self.proc = FirmwareProcess(exe, self.firmware_args())
        self.env = make_env(ctrl, opts)
        self.ref = ctrl.make_reference()
        self.control_dt = episode_settings(ctrl, opts)["control_dt_s"]
        self.trace = Trace()

    def firmware_args(self) -> list[str]:
        """Arguments for each (re)start: the link's may change (MAVLink's signing clock)."""
        opts = self.opts
        args = [*self.link.firmware_args(), "--deadline-ms", str(opts.deadline_ms)]
        args += ["--wall-deadline-ms", str(opts.deadline_ms if opts.realtime else 0)]
        if opts.gcs_port:
            args += ["--gcs-port", str(opts.gcs_port)]
        if opts.sign:
            args += ["--sign"]
        return args

    def start_firmware(self) -> None:
        self.proc.args = self.firmware_args()
        self.link.attach(self.proc.start())

    def new_model(self) -> CoreModel:
        parts = self.wl.parts_can if self.opts.bus == "can" else self.wl.parts_mavlink
        return CoreModel(self.wl.width, len(parts), self.opts.deadline_ms, self.ref.activate, self.ref.reset)

    def _episode_record(self, step: int, ep_start: int, complete: bool = True) -> dict[str, Any]:
        info = self.trace.info
        rec = {
            "seed": self.opts.seed + len(self.trace.episodes),
            "steps": step - ep_start,
            "fitness": float(info.get("fitness", 0.0)),
            "success": bool(info.get("success", False)),
        }
        if not complete:
            rec["complete"] = False
        return rec

    def run(self) -> None:
        """The lockstep loop. Raises FirmwareError when the firmware cannot be (re)started."""
        opts, env, tr = self.opts, self.env, self.trace
        obs = self._begin()
        max_steps = opts.steps if opts.steps is not None else math.inf
        step = ep_start = 0  # global step (fault windows); frame = step within the episode + 1
        t_wall0 = time.monotonic()
        while step < max_steps:
            t_ms = _t_ms(tr.info)
            self._process_faults(step)
            reply, expected = self._exchange(step, step - ep_start + 1, t_ms, obs)
            tr.t_ms.append(t_ms)
            if reply is not None:
                action = self._judge(step, t_ms, reply, expected)
            else:
                action = self._rover_side(t_ms)
            tr.actions.append([float(action[0]), float(action[1])])
            obs, _r, terminated, truncated, tr.info = env.step(np.asarray(action, dtype=np.float64))
            tr.trajectory.append(list(map(float, tr.info["pose"])))
            step += 1
            self._between_steps(step, t_wall0)
            if terminated or truncated:
                tr.episodes.append(self._episode_record(step, ep_start))
                if len(tr.episodes) >= opts.episodes:
                    break
                obs = self._next_episode()
                ep_start = step
        if step > ep_start and sum(e["steps"] for e in tr.episodes) < step:
            tr.episodes.append(self._episode_record(step, ep_start, complete=False))

    def _begin(self) -> Any:
        """Firmware up, first episode reset, model and rover side at boot; the first observation."""
        tr = self.trace
        self.start_firmware()
        obs, tr.info = self.env.reset(seed=self.opts.seed)
        self.ref.reset()
        self.model = self.new_model()
        tr.trajectory.append(list(map(float, tr.info["pose"])))
        self.last_fresh_ms: int | None = None  # sim time of the last FRESH reply of this firmware
        self.in_failsafe = False
        self.last_action, self.last_cmd_ms = (0.0, 0.0), 0  # the rover side's held command
        return obs

    def _process_faults(self, step: int) -> None:
        """The fault plan's kills and restarts of the firmware process at this step."""
        if self.plan.kill_at(step):
            self.proc.kill()
        if self.plan.restart_at(step):
            self.start_firmware()
            self.model = self.new_model()  # a fresh firmware knows nothing, and neither does its model
            self.last_fresh_ms = None

    def _between_steps(self, step: int, t_wall0: float) -> None:
        """After ``step`` steps: sample the firmware's memory now and then; keep to wall time if realtime."""
        if self.proc.alive() and step % 500 == 0:
            r = self.proc.rss_kib()
            if r is not None:
                self.trace.rss.append(r)
        if self.opts.realtime:
            ahead = (t_wall0 + step * self.control_dt) - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)

    def _next_episode(self) -> Any:
        """Next episode, same firmware: its frame counter goes back to 1, which the firmware must
        read as "the simulator restarted" (reset, boot state). The first observation."""
        tr = self.trace
        obs, tr.info = self.env.reset(seed=self.opts.seed + len(tr.episodes))
        self.in_failsafe = False
        self.last_fresh_ms = None
        return obs

    def _exchange(self, step: int, frame: int, t_ms: int, obs: Any) -> tuple[Any, Any]:
        """Send what the fault plan delivers of this step's frames; (reply or None, expected reply).

        The model sees exactly the delivered frames; a reply is awaited only when it says one is
        due (a dropped SYNC or a dead firmware owes none), so the wait never stalls the loop.
        """
        link, plan, proc = self.link, self.plan, self.proc
        link.sim_time_s = t_ms / 1000.0
        sensors = link.sensor_payloads(obs, frame, t_ms)
        sync = link.sync_payload(frame, t_ms)
        delivered = plan.deliver(step, t_ms, sensors, sync, lambda p, how: link.corrupt(p, how, plan.rng))
        alive = proc.alive()
        expected = None
        for o in delivered:
            link.send(o.payload)
            if alive and link.model_rx(self.model, o.payload):
                expected = link.expected(self.model)  # the firmware answers at this very SYNC
        reply = None
        if alive and expected is not None:
            reply = link.await_reply(frame, t_ms, self.opts.reply_timeout_s)
            if reply is None:
                self.trace.timeout_steps.append(step)
        proc.check()
        return reply, expected

    def _judge(self, step: int, t_ms: int, reply: Any, expected: Any) -> tuple[float, float]:
        """Check a reply bit for bit and the watchdog in simulated time; the command it gives."""
        tr, model = self.trace, self.model
        tr.compared += 1
        got = self.link.observed(reply)
        if expected != got:
            tr.mismatch_steps.append(step)
            if tr.first_mismatch is None:
                tr.first_mismatch = {
                    "step": step,
                    "expected": repr(expected),
                    "firmware": repr(got),
                    "inputs": model.last_inputs,
                    "outputs": model.last_outputs,
                }
        self.last_action, self.last_cmd_ms = reply.action, t_ms
        tr.modes.append(reply.mode)
        if self.last_fresh_ms is None:
            self.last_fresh_ms = t_ms  # first SYNC this firmware process saw: its boot time
        age = t_ms - self.last_fresh_ms
        # FAILSAFE exactly when no complete set for >= deadline, at every SYNC the firmware received
        if reply.mode != wire.MODE_FRESH and (reply.mode == wire.MODE_FAILSAFE) != (
            age >= self.opts.deadline_ms
        ):
            tr.watchdog_violations.append(step)
        if reply.mode == wire.MODE_FRESH:
            self.last_fresh_ms = t_ms
        if reply.mode == wire.MODE_FAILSAFE and not self.in_failsafe:
            self.in_failsafe = True
            tr.failsafe_events.append([step, None])
            tr.failsafe_latency_ms.append(age)
        elif reply.mode == wire.MODE_FRESH and self.in_failsafe:
            self.in_failsafe = False
            tr.failsafe_events[-1][1] = step
        return reply.action

    def _rover_side(self, t_ms: int) -> tuple[float, float]:
        """No reply: the rover side holds the last command until the deadline, then stops."""
        self.trace.modes.append(None)
        if t_ms - self.last_cmd_ms >= self.opts.deadline_ms:
            if self.last_action != (0.0, 0.0):
                self.trace.rover_stops += 1
            self.last_action = (0.0, 0.0)
        return self.last_action

    def close(self) -> tuple[list[int], int | None]:
        """Stop everything; returns (crash statuses, last exit status)."""
        self.proc.check()
        crashed = list(self.proc.crashes)
        rc = self.proc.stop()
        self.link.close()
        self.env.close()
        return crashed, rc


_DONE = {"drop": "dropped", "dup": "duplicated", "corrupt": "corrupted", "delay": "delayed"}


def _grace_steps(deadline_ms: int, dt_ms: float) -> int:
    """Steps after the last good exchange until the deadline has passed (rover or firmware side)."""
    return max(1, math.ceil(deadline_ms / dt_ms - 1e-9))


def _first(steps: range, pred: Callable[[int], bool]) -> int | None:
    return next((i for i in steps if pred(i)), None)


def fault_record(
    f: Fault, index: int, plan: FaultPlan, tr: Trace, deadline_ms: int, dt_ms: float
) -> dict[str, Any]:
    """One requested fault, judged on its own window: requested, exercised, effect, verdict.

    Verdicts: "pass"; "fail" (with `why`); "not exercised" (it never fired: the run ended before
    its window, or a probability drew no frame); "incomplete" (it fired, but the run ended
    before what follows it could be seen: a kill's restart, a stop's failsafe or resumption).
    Effect fields are present only when the run reached the point that gives them meaning.
    """
    return _FaultJudge(f, index, plan, tr, deadline_ms, dt_ms).record()


class _FaultJudge:
    """``fault_record``'s work, one method per kind of fault, on the state they all share.

    The window [a, b) as far as this run of ``n`` steps goes; what the fault did (``exercised``)
    and what followed (``effect``); the reasons for a fail (``why``) or an incomplete verdict.
    """

    def __init__(self, f: Fault, index: int, plan: FaultPlan, tr: Trace, deadline_ms: int, dt_ms: float
                 ) -> None:
        self.f, self.index, self.plan, self.tr = f, index, plan, tr
        self.n = n = tr.steps
        self.a = a = f.start
        self.b = b = f.end if f.end is not None else n  # the window as far as this run goes
        self.seen = range(a, min(b, n))
        self.rec: dict[str, Any] = {"requested": f.describe(), "kind": f.kind, "window": [f.start, f.end]}
        self.exercised: dict[str, Any] = {"steps": plan.steps_active[index]}
        self.effect: dict[str, Any] = {}
        self.why: list[str] = []
        self.incomplete: list[str] = []
        self.g = _grace_steps(deadline_ms, dt_ms)
        self.events_in = [(i, e) for i, e in enumerate(tr.failsafe_events) if e[0] is not None and a <= e[0] < b]

    def record(self) -> dict[str, Any]:
        if self.events_in:
            self.effect["failsafe_events"] = [e for _, e in self.events_in]
            self.effect["failsafe_latency_ms"] = [self.tr.failsafe_latency_ms[i] for i, _ in self.events_in]
        judge = {"kill": self._kill, "stop": self._stop}.get(self.f.kind, self._frames)
        early = judge()
        if early is not None:
            return early
        self._window_checks()
        return self._verdict()

    # -- the kinds ------------------------------------------------------------------------------
    def _kill(self) -> dict[str, Any] | None:
        """The rover stopped while the firmware was down, and the restarted firmware drove it again."""
        tr, a, b, n, g, effect = self.tr, self.a, self.b, self.n, self.g, self.effect
        self.exercised["killed"] = n > a
        if n <= a:
            return self._not_exercised()
        down = range(a + g, min(b, n))  # each window with its own grace after its own kill
        if len(down):
            effect["stopped_while_firmware_down"] = self._zero_in(down)
            if not effect["stopped_while_firmware_down"]:
                self.why.append(f"the rover moved in steps {a + g}..{min(b, n) - 1} with the firmware down")
        stop_at = _first(range(a, min(b, n)), tr.stopped)
        if stop_at is not None and a > 0:
            effect["rover_stopped_after_ms"] = tr.t_ms[stop_at] - tr.t_ms[a - 1]
        self.exercised["restarted"] = n > b
        if n > b:
            self._check_resumed(f"the restarted firmware never drove the rover (steps {b}..{n - 1})")
        else:
            self.incomplete.append(
                f"the run ended at step {n}, inside the window: restart and resumed control not seen"
            )
        return None

    def _stop(self) -> dict[str, Any] | None:
        """The failsafe came when due and held the rover still; control resumed after the window."""
        tr, a, b, n, g, effect = self.tr, self.a, self.b, self.n, self.g, self.effect
        self.exercised["frames"] = self.plan.touched[self.index]
        if n <= a:
            return self._not_exercised()
        # a failsafe is due `g` steps after the last complete set, when the stream was healthy
        expect_at = a - 1 + g
        if a >= 1 and tr.modes[a - 1] == wire.MODE_FRESH and expect_at < b:
            effect["failsafe_expected_at_step"] = expect_at
            if n <= expect_at:
                self.incomplete.append(
                    f"the run ended at step {n}, before the failsafe was due at step {expect_at}"
                )
            elif not any(tr.modes[i] is not None for i in range(expect_at, min(b, n))):
                # the firmware answered no SYNC from then on (other faults): nothing to see
                self.incomplete.append(f"no reply from step {expect_at} on in the window to show the failsafe")
            else:
                fs = next((e for _, e in self.events_in), None)
                effect["failsafe_entered"] = fs is not None
                if fs is None:
                    self.why.append(f"no failsafe in the window, due at step {expect_at}")
                else:
                    assert fs[0] is not None
                    effect["stopped_in_failsafe"] = self._zero_in(range(fs[0], min(b, n)))
                    if not effect["stopped_in_failsafe"]:
                        self.why.append("the rover moved during the failsafe")
        if n > b:
            self._check_resumed(f"control did not resume after the stream came back at step {b}")
        else:
            self.incomplete.append(f"the run ended at step {n}, inside the window: resumed control not seen")
        return None

    def _frames(self) -> dict[str, Any] | None:
        """drop, dup, corrupt, delay: frames drawn by probability (delay: every sensor frame)."""
        f, plan, a, b, n = self.f, self.plan, self.a, self.b, self.n
        self.exercised["frames"] = plan.touched[self.index]
        if plan.touched[self.index] == 0:
            reason = (
                f"the run ended at step {n}, before step {a}"
                if n <= a
                else f"no frame was {_DONE[f.kind]} in {len(self.seen)} steps at {f.value:g}"
            )
            self.rec.update(exercised=self.exercised, verdict=VERDICT_NOT_EXERCISED, why=[reason])
            return self.rec
        events_in = self.events_in
        if events_in:
            # every failsafe that began in the window was left again; only the last can still be
            # running, and when the run ended inside the window that one has no outcome yet
            ongoing = events_in[-1][1][1] is None
            if ongoing and (f.end is None or n <= f.end):
                events_in = events_in[:-1]
                ongoing = False
            if events_in and not (ongoing and self._others_active(range(b, n))):
                self.effect["control_resumed"] = not ongoing
            if ongoing:
                self._no_resume(f"the failsafe entered at step {events_in[-1][1][0]} was never left")
        return None

    # -- the checks every fault shares, over the steps of its window this run reached ----------
    def _window_checks(self) -> None:
        tr, a, b, why = self.tr, self.a, self.b, self.why
        in_window = [i for i in tr.mismatch_steps if a <= i < b]
        if in_window:
            why.append(
                f"{len(in_window)} replies in the window differ from the model (first at step {in_window[0]})"
            )
        late = [i for i in tr.watchdog_violations if a <= i < b]
        if late:
            why.append(f"failsafe not at the deadline at steps {late[:5]}")
        moving = [i for i in self.seen if tr.modes[i] == wire.MODE_FAILSAFE and not tr.stopped(i)]
        if moving:
            why.append(f"non-zero command in FAILSAFE at steps {moving[:5]}")
        lost = [i for i in tr.timeout_steps if a <= i < b]
        if lost:
            why.append(f"{len(lost)} due replies never came (first at step {lost[0]})")

    def _verdict(self) -> dict[str, Any]:
        rec = self.rec
        rec["exercised"] = self.exercised
        rec["effect"] = self.effect
        if self.why:
            rec["verdict"], rec["why"] = VERDICT_FAIL, self.why
        elif self.incomplete:
            rec["verdict"], rec["why"] = VERDICT_INCOMPLETE, self.incomplete
        else:
            rec["verdict"] = VERDICT_PASS
        return rec

    # -- helpers -------------------------------------------------------------------------------
    def _zero_in(self, steps: range) -> bool:
        return all(self.tr.stopped(i) for i in steps)

    def _others_active(self, steps: range) -> bool:
        """Another fault acting in `steps`: it, not this one, may be what holds control back."""
        return any(other.active(i) for j, other in enumerate(self.plan.faults) if j != self.index for i in steps)

    def _no_resume(self, what: str) -> None:
        if self._others_active(range(self.b, self.n)):
            self.incomplete.append(f"{what}, with other faults acting after the window")
        else:
            self.why.append(what)

    def _not_exercised(self) -> dict[str, Any]:
        """The record of a kill or stop the run never reached (it ended first)."""
        self.rec.update(exercised=self.exercised, verdict=VERDICT_NOT_EXERCISED,
                        why=[f"the run ended at step {self.n}, before the {self.f.kind} at step {self.a}"])
        return self.rec

    def _check_resumed(self, failure: str) -> None:
        """After the window (the run went past step b): did fresh control come back, and when."""
        tr, b, n = self.tr, self.b, self.n
        fresh = _first(range(b, n), lambda i: tr.modes[i] == wire.MODE_FRESH)
        if fresh is not None:
            self.effect["control_resumed"] = True
            self.effect["resumed_at_step"] = fresh
            self.effect["resume_latency_ms"] = tr.t_ms[fresh] - tr.t_ms[b]
        else:
            if not self._others_active(range(b, n)):
                self.effect["control_resumed"] = False
            self._no_resume(failure)


def overall_fault_verdict(records: list[dict[str, Any]]) -> str | None:
    """fail > not exercised > incomplete > pass; None without faults."""
    if not records:
        return None
    verdicts = {r["verdict"] for r in records}
    for v in (VERDICT_FAIL, VERDICT_NOT_EXERCISED, VERDICT_INCOMPLETE):
        if v in verdicts:
            return v
    return VERDICT_PASS


def _fault_summary(records: list[dict[str, Any]], tr: Trace) -> dict[str, Any]:
    """Run-level failsafe verdicts, each only where some fault gives it a meaning."""
    out: dict[str, Any] = {}
    if not records:
        return out
    out["fault_verdict"] = overall_fault_verdict(records)
    out["failsafe_within_deadline"] = not tr.watchdog_violations
    if any(m == wire.MODE_FAILSAFE for m in tr.modes):
        out["stopped_in_failsafe"] = all(
            tr.stopped(i) for i, m in enumerate(tr.modes) if m == wire.MODE_FAILSAFE
        )
    for key in ("control_resumed", "stopped_while_firmware_down"):
        vals = [r["effect"][key] for r in records if key in r.get("effect", {})]
        if vals:
            out[key] = all(vals)
    return out


def run_sitl(ctrl: Controller, opts: SitlOptions) -> dict[str, Any]:
    """One SITL run; returns the report (see docs/sitl.md). Never hangs, never raises on faults.

    Four stages, each its own function: what can be refused before a build is refused
    (``check_options``), the firmware is built, the lockstep loop runs to its end
    (``_Lockstep``, ``_run_to_end``), and the report is written from what it left (``_report``,
    with the faults judged by ``fault_record`` and the in-process rerun by ``_inprocess``).
    """
    wl = check_options(ctrl, opts)
    scales = wire.MavScales(opts.v_max_mps, opts.omega_max_rps)
    fw = build_firmware(ctrl.sources, wl, opts.bus, scales, build_root=opts.build_root)
    run = _Lockstep(ctrl, opts, wl, fw.exe)
    episode = episode_settings(ctrl, opts)
    outcome = _run_to_end(run)
    report = _report(ctrl, opts, run, fw.exe, episode, outcome)
    tr = run.trace
    bit_identical = (
        outcome.error is None and not outcome.crashed and not tr.mismatch_steps and not tr.timeout_steps
        and tr.compared > 0
    )
    if opts.compare_inprocess and not run.plan.faults and outcome.error is None and opts.episodes == 1:
        report["inprocess"] = _inprocess(ctrl, opts, tr, report["fitness"])
        bit_identical = bit_identical and all(
            report["inprocess"][k] for k in ("trajectory_identical", "actions_identical", "fitness_identical")
        )
    report["bit_identical"] = bool(bit_identical)
    report["trajectory_end"] = tr.trajectory[-1] if tr.trajectory else None
    return report


def check_options(ctrl: Controller, opts: SitlOptions) -> wire.WireLayout:
    """Refuse, before a firmware is built, what no build could run: the wire layout to build for.

    A deadline out of range, a layout the bus cannot carry, a fault spec that does not parse.
    """
    lo, hi = DEADLINE_MS_RANGE
    if not lo <= opts.deadline_ms <= hi:
        raise ValueError(f"deadline_ms must be in [{lo}, {hi}], got {opts.deadline_ms}")
    wl = wire.wire_layout(ctrl.layout, fd=opts.fd)
    wire.require_bus(wl, opts.bus)  # before a firmware is built for a wire that cannot carry it
    parse_faults(opts.faults)  # a bad spec fails here, before the build
    return wl


@dataclass(frozen=True)
class _Outcome:
    """How the loop ended: a firmware error (or None), crash statuses, the last exit status, wall time."""

    error: str | None
    crashed: list[int]
    rc: int | None
    wall_s: float


def _run_to_end(run: _Lockstep) -> _Outcome:
    """Run the loop and always close it: a firmware that cannot be (re)started is an error in the
    report, not an exception."""
    t_wall0 = time.monotonic()
    error: str | None = None
    try:
        run.run()
    except FirmwareError as exc:
        error = str(exc)
    finally:
        crashed, rc = run.close()
    return _Outcome(error, crashed, rc, time.monotonic() - t_wall0)


def _report(ctrl: Controller, opts: SitlOptions, run: _Lockstep, exe: Path, episode: dict[str, Any],
            outcome: _Outcome) -> dict[str, Any]:
    """The report of a finished run, without the in-process comparison and the overall verdict."""
    tr, plan, link, proc = run.trace, run.plan, run.link, run.proc
    wall, crashed = outcome.wall_s, outcome.crashed
    dt_ms = episode["control_dt_s"] * 1000.0
    records = [fault_record(f, i, plan, tr, opts.deadline_ms, dt_ms) for i, f in enumerate(plan.faults)]
    steps_done = tr.steps
    info = tr.info
    model_counters = run.model.counters() if hasattr(run, "model") else {}
    report: dict[str, Any] = {
        "bus": opts.bus,
        "transport": ("socketcan:" + opts.channel)
        if opts.channel
        else ("udp_vcan" if opts.bus == "can" else "udp"),
        "fd": opts.fd,
        "seed": opts.seed,
        "scenario": ctrl.scenario,
        "episode": episode,
        "faults": records,
        "deadline_ms": opts.deadline_ms,
        "realtime": opts.realtime,
        "firmware": str(exe),
        "layout": run.wl.to_dict(),
        "steps": steps_done,
        "compared_steps": tr.compared,
        "mismatched_steps": len(tr.mismatch_steps),
        "first_mismatch": tr.first_mismatch,
        "reply_timeouts": len(tr.timeout_steps),
        "frames_sent": link.frames_sent,
        "frames_received": link.frames_received,
        "frames_dropped": plan.dropped,
        "fault_counts": plan.summary(),
        "failsafe_events": tr.failsafe_events,
        "failsafe_latency_ms": tr.failsafe_latency_ms,
        **_fault_summary(records, tr),
        "watchdog_violations": tr.watchdog_violations[:20],
        "rover_side_stops": tr.rover_stops,
        "firmware_counters": model_counters,
        "firmware_starts": proc.starts,
        "firmware_kills": proc.kills,
        "firmware_crashed": bool(crashed),
        "firmware_crash_status": crashed,
        "firmware_exit_status": outcome.rc,
        "firmware_rss_kib": tr.rss,
        "episodes": tr.episodes,
        "fitness": float(info.get("fitness", 0.0)),
        "success": bool(info.get("success", False)),
        "wall_s": round(wall, 3),
        "steps_per_s": round(steps_done / wall, 1) if wall > 0 else None,
        "error": outcome.error,
        "signed_messages_received": getattr(link, "signed_seen", None),
        "modes": {wire.MODE_NAMES[m]: tr.modes.count(m) for m in wire.MODE_NAMES},
    }
    if opts.bus == "mavlink" and opts.sign:
        report["signing"] = {
            "timestamp_units": "10 us since 2015-01-01 00:00:00 UTC",
            "clock": "wall" if opts.realtime else "wall, or start + simulated time where later",
        }
    return report


def _inprocess(ctrl: Controller, opts: SitlOptions, tr: Trace, fitness: float) -> dict[str, Any]:
    """The same episode in-process (bus quantisation modelled), compared bit for bit with the run."""
    ep = run_inprocess(ctrl, opts, steps=tr.steps)
    traj = np.asarray(tr.trajectory, dtype=np.float64)
    same_traj = ep.trajectory.shape == traj.shape and bool(
        np.array_equal(ep.trajectory.view(np.uint64), traj.view(np.uint64))
    )
    same_actions = bool(
        np.array_equal(
            np.asarray(tr.actions, dtype=np.float64).view(np.uint64), ep.actions.view(np.uint64)
        )
    )
    same_fit = float(ep.fitness).hex() == float(fitness).hex()
    return {
        "fitness": float(ep.fitness),
        "success": bool(ep.success),
        "steps": int(ep.steps),
        "trajectory_identical": same_traj,
        "actions_identical": same_actions,
        "fitness_identical": same_fit,
    }
