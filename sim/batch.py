"""The batched simulation engine: B rovers advanced per call, each exactly the reference env.

Why this design (issue 22): evolution, screening and RL pay for env steps, and a step of the
reference env (``gymnasium.make("Rover*-v0")``) is many small Python calls per rover. The engine
keeps every rover in *its own* reference env object -- its own world instance, its own pymunk
``Space`` -- so physics and bookkeeping are the reference's by construction, and batches only
the work that can be done for all rovers at once without changing a bit:

* **physics**: one native call a step for the batch (``sim/native/batch_kernel.c``,
  ``rb_physics``): the set-points (``FieldEnv._drive_action``, ``DriveLimits.scale``,
  ``Rover.command``), then every substep of every space: the obstacle schedules and their
  "wait for the rover" rule (``WorldPhysics.move_obstacles``), ``cpSpaceStep`` through pymunk's
  exported chipmunk with the rover's Python velocity callback replaced by the same double
  arithmetic in C, the clocks; all ported operation for operation. Obstacles of other kinds are
  moved by ``move_obstacles`` in Python between native substeps. Collision callbacks stay
  pymunk's (Python, rare: one per contact begin/separate).
* **LIDAR**: all rovers' scans in one native call of the very ``rl_scan`` that ``FastLidar``
  uses, one argument block per rover (same arguments, same function, same bits); each scan is
  handed to the env through ``SensorSuite.prescan``, which it uses only for that pose and mask.
* **observation** (indoor envs with a beacons layout, the default): every rover's observation
  (sector minima, encoding, compass, beacons with this step's visits, hazard level) in one
  native call (``rb_observe_batch``), handed over through ``SensorSuite.preobs``, which
  ``observe`` uses only for that very scan and the visited flags it assumed.
* the rest of a step (targets, cells, hazards, plumes, stagnation, fitness, the field envs'
  observations, ``info``) is the env's own ``_after_physics``, per rover.

**Lean mode** (``step_lean``, what evolution, evaluation and the vector env use): each rover's
episode state lives in a kernel block (``rb_lean``), and a step is two native calls for the whole
batch -- physics, then scan (``rb_scan_pruned``: ``rl_scan``'s bits with fewer operations),
observation and the env's bookkeeping ported (targets, cells, hazards, plumes, stagnation, the
fitness terms in ``TERMS`` order, goal-progress shaping, the goal vector, the on-board inputs'
dead reckoning, clock and targets left, ends) -- with CPython's ``math.hypot`` kept in Python (one
``map`` over every length a step needs: displacement, plume offsets, goal distances, goal and home
vectors). No per-step info: the envs are written back and each final info built by the env's own
``_info`` when an episode ends (``sync`` and ``lean_info`` on request).

Separate spaces and not one shared space: chipmunk solves a body's contacts in arbiter order,
and that order depends on what else is in the space, so rovers sharing a space would not give
the reference's bits (a rover in a corner touches two walls).

Episodes that ended (terminated or truncated) are masked: not stepped again until ``reset``.
Where the native kernel is not available (no C compiler, ``ROVER_NATIVE=0``, a pymunk without
its cffi ``lib``), the engine steps each env through its reference path: same bits, no gain.

Contract (tests/sim/test_sim_batch.py): for every rover, observation, reward, every ``info``
entry, terminated and truncated equal the reference env's stepped alone with the same seed and
actions, bit for bit, at any batch size and composition (scenarios and layouts may be mixed).
"""

from __future__ import annotations

import ctypes
import math
import operator
import struct
import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import sim  # noqa: F401  (registers the env ids)
from sim.envs.field import FieldEnv
from sim.envs.indoor import RoverIndoorEnv
from sim.envs.inspection import RoverInspectionEnv
from sim.envs.rescue import RoverRescueEnv
from sim.fitness import RESCUE_SURVIVORS_FOR_SUCCESS, TERMS, FitnessAccumulator, StagnationDetector
from sim.layout import HOME_VECTOR_SCALE_M
from sim.lidar import _ARGS_CONST, _ARGS_SCAN, _DENSE_MAX_RAYS, _MODE_DENSE, _MODE_MASKED, _check
from sim.native import build as _build
from sim.physics import OBSTACLE_STANDOFF_M, WorldPhysics, substep_plan
from sim.rover import SEVERE_IMPACT_SPEED, CollisionMonitor, DriveLimits, Rover, _cp
from sim.sensors import (
    BEACON_RADIUS_M,
    GOAL_VECTOR_SCALE_M,
    HEAT_FALLOFF_M,
    DeadReckoning,
    OnboardSensorSuite,
    SensorSuite,
)
from sim.worlds.features import (
    CROSS_SLOPE_LOSS,
    DOWNHILL_LOSS,
    MIN_TRACTION,
    TILT_FULL_SCALE_RAD,
    UPHILL_LOSS,
    Plume,
    ScheduledGate,
)
from sim.worlds.world import MovingObstacle

try:
    from pymunk._chipmunk import ffi as _ffi
except ImportError:  # pragma: no cover - a pymunk without cffi bindings: the reference path
    _ffi = None

_ARGS_SIZE = _ARGS_SCAN.size + _ARGS_CONST.size
# one pack per scan: the per-scan and per-caster fields of ``rl_args`` back to back (no padding)
_ARGS = struct.Struct(_ARGS_SCAN.format + _ARGS_CONST.format.lstrip("=@<>!"))
# rb_obs_args (batch_kernel.c): x, y, theta, raw, rays, sectors, order, bounds, range_m, proximity,
# targets, nt, visited, hazards, nh, pooled, out, after
# targets, nt, visited, hazards, nh, pooled, out, after, goal_width, field, tilt, hills, nhills, tilt_scale
# surfaces, nsurf, base_traction, uphill, downhill, cross, min_traction, traction
_OBS_ARGS = struct.Struct("=3dQqqQQdqQqQQqqQQqqqQqdQqdddddQ")
_LOCK = threading.RLock()  # the kernel's set-point statics are per process: one batch step at a time

_D, _Q, _I = ctypes.c_double, ctypes.c_uint64, ctypes.c_int64


class _RlArgs(ctypes.Structure):
    """ctypes mirror of ``rl_args`` (sim/native/lidar_kernel.c; the fields of ``_ARGS``)."""

    _fields_ = [("x", _D), ("y", _D), ("c", _D), ("s", _D), ("block", _Q), ("nblock", _I), ("dyn", _Q), ("ndyn", _I),
                ("boxes", _Q), ("nbox", _I), ("flags", _I), ("mask", _Q), ("idx", _Q), ("nidx", _I), ("cos_t", _Q),
                ("sin_t", _Q), ("rays", _I), ("out", _Q), ("range_m", _D), ("range_m2", _D), ("inv_step", _D)]


class _ObsArgs(ctypes.Structure):
    """ctypes mirror of ``rb_obs_args`` (sim/native/batch_kernel.c; the fields of ``_OBS_ARGS``)."""

    _fields_ = [("x", _D), ("y", _D), ("theta", _D), ("raw", _Q), ("rays", _I), ("sectors", _I), ("order", _Q),
                ("bounds", _Q), ("range_m", _D), ("proximity", _I), ("targets", _Q), ("nt", _I), ("visited", _Q),
                ("hazards", _Q), ("nh", _I), ("pooled", _I), ("out", _Q), ("after", _Q), ("goal_width", _I),
                ("field", _I), ("tilt", _I), ("hills", _Q), ("nhills", _I), ("tilt_scale", _D), ("surfaces", _Q),
                ("nsurf", _I), ("base_traction", _D), ("uphill", _D), ("downhill", _D), ("cross", _D),
                ("min_traction", _D), ("traction", _Q)]


class _Lean(ctypes.Structure):
    """ctypes mirror of ``rb_lean`` (sim/native/batch_kernel.c): one rover's episode state in lean
    mode. Every field is 8 bytes wide, so the layout has no padding; checked against the kernel."""

    _fields_ = [("space", _Q), ("shape", _Q), ("body", _Q), ("h", _D), ("substeps", _I), ("time", _D),
                ("nobst", _I), ("obst", _Q), ("bodies", _Q), ("clocks", _Q), ("boxes", _Q), ("drive", _D * 6),
                ("vw", _D * 2), ("pose", _D * 5),
                ("grid", _Q), ("gx0", _D), ("gy0", _D), ("gcell", _D), ("gnx", _I), ("gny", _I), ("every_block", _Q),
                ("every_cols", _I), ("scan_mode", _I), ("scan", _RlArgs), ("obs", _ObsArgs), ("hq", _Q), ("hr", _Q),
                ("field", _I), ("success_rule", _I), ("need_return", _I), ("success_count", _I),
                ("start_zone", _D * 4), ("visited", _Q), ("nt", _I), ("targets", _Q), ("hazards", _Q), ("nh", _I),
                ("in_hazard", _Q), ("nplumes", _I), ("plumes", _Q), ("in_plume", _Q), ("cells", _Q),
                ("reachable", _Q), ("rows", _I), ("cols", _I), ("cell_size", _D), ("explored", _I), ("steps", _I),
                ("control_dt", _D), ("max_time_s", _D), ("charge_early_end", _I), ("collisions", _I),
                ("success", _I), ("returned", _I), ("window", _I), ("min_disp", _D), ("hist", _Q),
                ("hist_len", _I), ("hist_head", _I), ("since_goal", _I), ("c", _D * 8), ("cap", _I),
                ("cells_rewarded", _I), ("totals", _D * 8), ("terms", _D * 8), ("impacts", _I), ("severe", _I),
                ("reward", _D), ("terminated", _I), ("truncated", _I), ("stuck", _I), ("after", _Q),
                ("trail", _Q), ("trail_cap", _I), ("trail_len", _I), ("nvisited", _I),
                ("gp_slot", _I), ("gp", _D), ("progress_d", _D), ("start_xy", _D * 2), ("gv_slot", _I),
                ("gv_scale", _D), ("ob_offset", _I), ("hv_slot", _I), ("hv_scale", _D), ("odo", _D * 7),
                ("ob_clock", _I), ("ob_left", _I), ("need_left", _I), ("indoor_tilt", _I)]


_LEAN_WORDS = ctypes.sizeof(_Lean) // 8
_TOUCHING, _EVENTS = operator.attrgetter("touching"), operator.attrgetter("events")
_SHARED_SCAN = True  # lean rovers cast into one shared buffer (False: one each; the same bits)
_CELL_MISSING = 1  # rb_lean_finish's status for a rover whose LIDAR grid cell is not built yet
# word offsets (float64 / int64 columns of the blocks seen as a (B, words) array)
_W_IMPACTS = _Lean.impacts.offset // 8
_W_SEVERE = _Lean.severe.offset // 8
_W_POSE = _Lean.pose.offset // 8
_W = {name: getattr(_Lean, name).offset // 8 for name in (
    "terms", "totals", "success", "collisions", "nvisited", "nt", "explored", "steps", "control_dt", "returned",
    "drive", "severe", "stuck")}


class _Kernel:
    """The loaded batch kernel and the chipmunk addresses it calls."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        if int(lib.rb_args_size()) != _ARGS_SIZE or _ARGS.size != _ARGS_SIZE:
            raise RuntimeError("batch kernel argument block does not match sim/lidar.py")
        addr = self._address
        u64, i64, ptr = ctypes.c_uint64, ctypes.c_int64, ctypes.c_void_p
        lib.rb_init.argtypes = [u64, u64, u64, u64]
        lib.rb_init.restype = None
        lib.rb_init(addr("cpSpaceStep"), addr("cpBodySetVelocity"), addr("cpBodySetAngularVelocity"),
                    addr("cpBodyGetAngle"))
        lib.rb_velocity_address.restype = u64
        self.velocity_fn = int(lib.rb_velocity_address())
        # pymunk's trampoline to a Python velocity_func (what ``body.velocity_func = f`` installs)
        self.python_velocity_fn = int(_ffi.cast("uintptr_t", _cp.ext_cpBodyVelocityFunc))
        self.set_func = addr("cpBodySetVelocityUpdateFunc")
        lib.rb_init_obstacles.argtypes = [u64, u64, u64]
        lib.rb_init_obstacles.restype = None
        lib.rb_init_obstacles(addr("cpShapeGetBB"), addr("cpBodySetPosition"), addr("cpBodyGetPosition"))
        lib.rb_physics.argtypes = [i64, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ctypes.c_double,
                                   ptr, ptr, ptr, ptr]
        lib.rb_physics.restype = None
        self.physics = lib.rb_physics
        lib.rb_step_spaces.argtypes = [i64, ptr, ptr, ptr, i64]
        lib.rb_step_spaces.restype = None
        lib.rb_set_velocity_funcs.argtypes = [u64, i64, ptr, u64]
        lib.rb_set_velocity_funcs.restype = None
        lib.rb_scan_batch.argtypes = [ptr, i64, i64, ptr]
        lib.rb_scan_batch.restype = None
        lib.rb_observe_batch.argtypes = [ptr, i64, i64, ctypes.c_double, ctypes.c_double]
        lib.rb_observe_batch.restype = None
        if int(lib.rb_obs_args_size()) != _OBS_ARGS.size:
            raise RuntimeError("batch kernel observation block does not match sim/batch.py")
        self.observe_batch = lib.rb_observe_batch
        lib.rb_lean_size.restype = i64
        offsets = (ctypes.c_int64 * 5)()
        lib.rb_lean_offsets.argtypes = [ptr]
        lib.rb_lean_offsets.restype = None
        lib.rb_lean_offsets(ctypes.addressof(offsets))
        if int(lib.rb_lean_size()) != ctypes.sizeof(_Lean) or list(offsets) != [
                _Lean.scan.offset, _Lean.obs.offset, _Lean.hq.offset, _Lean.totals.offset, _Lean.after.offset]:
            raise RuntimeError("batch kernel lean block does not match sim/batch.py")
        lib.rb_init_lean.argtypes = [u64, u64]
        lib.rb_init_lean.restype = None
        lib.rb_init_lean(self.set_func, self.python_velocity_fn)
        lib.rb_lean_physics.argtypes = [ptr, ptr, i64, ptr, ptr, ctypes.c_double]
        lib.rb_lean_physics.restype = None
        lib.rb_lean_finish.argtypes = [ptr, ptr, i64, ptr, ctypes.c_double, ctypes.c_double, ptr, ptr, ptr]
        lib.rb_lean_finish.restype = None
        self.lean_physics = lib.rb_lean_physics
        self.lean = True  # lean mode reproduced the reference (the self-test may say otherwise)
        self.lean_finish = lib.rb_lean_finish
        self.step_spaces = lib.rb_step_spaces
        self.set_velocity_funcs = lib.rb_set_velocity_funcs
        self.scan_batch = lib.rb_scan_batch
        lib.rb_scan_batch_pruned.argtypes = [ptr, i64, i64, ptr]
        lib.rb_scan_batch_pruned.restype = None
        self.scan_batch_pruned = lib.rb_scan_batch_pruned
        lib.rb_lean_profile.argtypes = [i64, ptr]
        lib.rb_lean_profile.restype = None
        self.lean_profile = lib.rb_lean_profile
        lib.rb_set_scan_pruned.argtypes = [i64]
        lib.rb_set_scan_pruned.restype = None
        self.set_scan_pruned = lib.rb_set_scan_pruned

    @staticmethod
    def _address(name: str) -> int:
        return int(_ffi.cast("uintptr_t", _ffi.addressof(_cp, name)))

    @staticmethod
    def pointer(cdata: object) -> int:
        return int(_ffi.cast("uintptr_t", cdata))


_KERNEL: _Kernel | None | bool = False  # False: not tried yet


def kernel() -> _Kernel | None:
    """The batch kernel once it has reproduced the reference here, or None (no compiler,
    ``ROVER_NATIVE=0``, no cffi pymunk, or a self-test that differs: one warning)."""
    global _KERNEL
    with _LOCK:
        if _KERNEL is False:
            lib = None
            if _cp is not None and _ffi is not None:
                lib = _build.load_with_includes("batch_kernel", ("lidar_kernel",), python_api=True)
            found = _Kernel(lib) if lib is not None else None
            if found is not None and not _self_test(found):
                warnings.warn("rover-toolkit: the batch kernel does not reproduce the reference env's bits on "
                              "this platform; the batched engine steps each env itself", RuntimeWarning,
                              stacklevel=2)
                found = None
            _KERNEL = found
    return _KERNEL  # type: ignore[return-value]


def _self_test(found: _Kernel) -> bool:
    """Engine vs reference, bit for bit, on a small synthetic room (~20 ms, once per process).

    Why: like the LIDAR kernel's self-test, bit-identity rests on the platform doing plain IEEE
    double arithmetic and on libm being the one Python's ``math`` calls; a patrol box and a gate
    that wait for the rovers, a wall to hit, turning and straight driving exercise the ported
    velocity update and schedules, ``cpSpaceStep`` and the batched scans.
    """
    from sim.envs.rescue import RoverRescueEnv
    from sim.layout import make_layout
    from sim.worlds.features import Plume, Terrain
    from sim.worlds.world import Rect, Room, World

    def room(seed: int) -> World:
        walls = np.array([[0, 0, 12, 0], [12, 0, 12, 8], [12, 8, 0, 8], [0, 8, 0, 0], [6, 3, 8, 5]], dtype=np.float64)
        target = Rect(9.0, 1.0, 11.0, 3.0)
        world = World(seed=seed, width=12.0, height=8.0, walls=walls, debris=[], rooms=[Room("t", target, target, True)],
                      targets=[target], hazards=[Rect(2.0, 5.5, 4.0, 7.5)], start=(1.5, 2.0 + 0.5 * seed, 0.3 * seed),
                      start_zone=Rect(0.0, 0.0, 2.5, 8.0),
                      obstacles=[MovingObstacle(0.3, 0.3, (3.0, 1.0), (3.0, 7.0), 0.6, phase_m=1.0 + seed),
                                 ScheduledGate(0.2, 0.8, (5.0, 4.0), (5.0, 6.0), 0.6, 0.8, 1.0, phase_s=0.5 * seed)],
                      hallway=Rect(0.0, 0.0, 12.0, 8.0))
        world.reachable_cells = np.ones(world.grid_shape, dtype=bool)
        return world

    def field(seed: int) -> World:  # the same room as open ground: hills and craters, a plume
        world = room(seed)
        world.scenario = "rescue"
        world.terrain = Terrain(cx=[4.0, 9.0, 6.0], cy=[2.0, 5.0, 7.0], amp=[0.8, -0.5, 0.4], sigma=[2.0, 1.5, 3.0])
        world.plumes = [Plume((-3.0, 4.0), (1.0, 0.0), 0.3, 20.0, 1.0, phase_m=2.0 + seed)]
        world.hazards = []
        return world

    layout = make_layout("indoor", lidar_sectors=16, num_targets=1)  # (beacons: the observation kernel too)
    field_layout = make_layout("rescue", lidar_sectors=None, num_targets=1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            make = [RoverIndoorEnv(layout=layout, world_factory=room, max_time_s=6.0) for _ in range(2)]
            make.append(RoverRescueEnv(layout=field_layout, world_factory=field, max_time_s=6.0))
            make += [RoverIndoorEnv(layout=layout, world_factory=room, max_time_s=6.0) for _ in range(2)]
            make.append(RoverRescueEnv(layout=field_layout, world_factory=field, max_time_s=6.0))
            if not _self_test_run(found, make[:3], make[3:], lean=False):
                return False
            # lean mode, one observation width per engine: the indoor pair, then the field rover
            # (goal-progress shaping on one of each), then a goal-vector tilt layout with every on-board
            # input indoors and in the field (dead reckoning, clock, targets left; math.hypot's lengths)
            def fresh(k: int, layout: Any = None, **kw: Any) -> Any:
                env = make[k]
                return type(env)(layout=layout or env.layout, world_factory=env.world_factory, max_time_s=6.0, **kw)

            onboard = {"goal_mode": "vector", "home_vector": True, "mission_clock": True, "targets_left": True}
            vec = make_layout("indoor", lidar_sectors=16, num_targets=1, tilt=True, **onboard)  # (zero tilt inputs)
            field_vec = make_layout("rescue", lidar_sectors=16, num_targets=1, tilt=True, **onboard)
            try:
                found.lean = (_self_test_run(found, [fresh(0, goal_progress=10.0), fresh(1)],
                                             [fresh(0, goal_progress=10.0), fresh(1)], lean=True)
                              and _self_test_run(found, [fresh(2, goal_progress=10.0)], [fresh(2, goal_progress=10.0)],
                                                 lean=True)
                              and _self_test_run(found, [fresh(0, vec, goal_progress=10.0), fresh(2, field_vec)],
                                                 [fresh(0, vec, goal_progress=10.0), fresh(2, field_vec)], lean=True))
            except Exception:  # noqa: BLE001 - a failure of lean mode only turns lean mode off
                found.lean = False
        if not found.lean:
            warnings.warn("rover-toolkit: the batch kernel's lean mode does not reproduce the reference env's "
                          "bits on this platform; step_lean steps through step", RuntimeWarning, stacklevel=2)
        return True
    except Exception:  # noqa: BLE001 - any failure of the kernel path means: do not use it
        return False


def _self_test_run(found: _Kernel, envs: list, refs: list, lean: bool) -> bool:
    """One engine over ``envs`` against ``refs`` stepped alone, 70 steps (past the 6 s episodes'
    end): every observation, reward and end, and the pose and fitness of every info (lean mode:
    of the final ones), compared."""
    n = len(envs)
    engine = BatchEngine(envs, native=False)
    engine._kernel = found
    for b in range(n):
        engine.reset(b, seed=b)
        refs[b].reset(seed=b)
    for k in range(70):
        actions = [np.array([1.0 - 0.3 * b, math.sin(0.15 * k + b)]) for b in range(n)]
        out = engine.step_lean(actions) if lean else engine.step(actions)
        if lean and k == 0 and not all(keep is not None and keep["ok"] for keep in engine._lean_keep):
            return False  # (not run by the lean kernel)
        for b in range(n):
            if not out.stepped[b]:
                continue
            o, r, term, trunc, info = refs[b].step(actions[b])
            mine = out.infos.get(b) if lean else out.infos[b]
            if (o.tobytes() != out.obs[b].tobytes() or float(r).hex() != float(out.rewards[b]).hex()
                    or term != out.terminated[b] or trunc != out.truncated[b]):
                return False
            if (not lean or term or trunc) and (mine is None or mine["pose"] != info["pose"]
                                                or float(mine["fitness"]).hex() != float(info["fitness"]).hex()):
                return False
    return True


def _ray_selection(lidar: Any, rays_needed: Any) -> tuple[int, int, int, int]:
    """(kernel ray mode, mask address, index address, index count) for casting `rays_needed` of `lidar`
    (all rays when None): the one place the scan and the observation jobs choose dense or masked."""
    if rays_needed is None:
        return 0, 0, 0, 0
    needed = lidar._rays(rays_needed)
    mode = _MODE_DENSE if needed[0].size <= _DENSE_MAX_RAYS else _MODE_MASKED
    idx64, mask = lidar._needed_native
    return mode, mask.ctypes.data, idx64.ctypes.data, idx64.size


@dataclass
class BatchStep:
    """One engine step for the whole batch. Rows of rovers not stepped (``stepped`` False:
    finished or never reset) hold their last observation, reward 0, False, False, info None."""

    obs: list[np.ndarray]
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list[dict[str, Any] | None]
    stepped: np.ndarray


@dataclass
class LeanStep:
    """One lean engine step (``BatchEngine.step_lean``). ``obs`` is the engine's (B, width)
    buffer, overwritten by the next step: row b holds rover b's observation of this step where
    ``stepped[b]`` (copy what you keep). ``infos`` maps each rover whose episode ended this step
    to the info ``step`` would have returned; there are no per-step infos."""

    obs: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    stepped: np.ndarray
    infos: dict[int, dict[str, Any]]


def _obstacle_record(obstacle: object) -> list[float] | None:
    """The 16 doubles of ``obstacle_state`` in batch_kernel.c, or None when the obstacle is not
    exactly a ``MovingObstacle`` / ``ScheduledGate`` of Python floats (then Python moves it)."""
    kind = type(obstacle)
    if kind is MovingObstacle:
        values = [0.0, obstacle.half_w, obstacle.half_h, *obstacle.a, *obstacle.b, obstacle.speed, obstacle.length,
                  *obstacle.unit, obstacle.phase_m, 0.0, 0.0, 0.0, 0.0]
    elif kind is ScheduledGate:
        values = [1.0, obstacle.half_w, obstacle.half_h, *obstacle.a, *obstacle.b, obstacle.speed, obstacle.length,
                  *obstacle.unit, obstacle.phase_s, obstacle.closed_s, obstacle.open_s, obstacle.period, 0.0]
    else:
        return None
    if len(values) != 16 or any(type(v) is not float for v in values):
        return None  # (ints or numpy scalars would round differently in Python's arithmetic)
    return values


class _Slot:
    """What the kernel needs of one episode's physics, computed once (a reset builds a new
    ``WorldPhysics``, and with it a new slot): chipmunk addresses and the obstacle schedules."""

    __slots__ = ("space", "body", "shape", "sched", "cbodies", "count", "dt", "substeps", "h", "drive")

    def __init__(self, physics: WorldPhysics) -> None:
        addr = _Kernel.pointer
        self.space = addr(physics.space._space)
        self.body = addr(physics.rover._cbody)
        self.shape = addr(physics.rover.shape._shape)
        records = [_obstacle_record(o) for o in physics.world.obstacles]
        self.count = len(records)
        self.sched: np.ndarray | None = None  # None: an obstacle the kernel cannot move
        self.cbodies = np.zeros(0, dtype=np.uint64)
        if all(r is not None for r in records) and physics._cbodies is not None:
            self.sched = np.array(records, dtype=np.float64).reshape(-1, 16)
            self.cbodies = np.array([addr(b) for b in physics._cbodies], dtype=np.uint64)
        self.dt: float | None = None
        self.substeps, self.h = 0, 0.0
        self.drive: tuple[float, ...] | None = None

    def drive_mode(self, env: Any) -> tuple[float, ...]:
        """(mode, lo, v_max, omega_max rad/s) of ``set_point`` in batch_kernel.c: mode 1 for
        ``RoverIndoorEnv._drive_action``, 2 for ``FieldEnv._drive_action``, with the very
        ``Rover.command`` and ``DriveLimits``; 0 (Python sets the point) for anything else."""
        if self.drive is None:
            rover = env.physics.rover
            limits = rover.limits
            kind = type(env)._drive_action
            mode = 1.0 if kind is RoverIndoorEnv._drive_action else 2.0 if kind is FieldEnv._drive_action else 0.0
            numbers = (limits.v_max, limits.omega_max_deg)
            if (type(rover) is not Rover or type(limits) is not DriveLimits
                    or any(type(v) not in (float, int) for v in numbers)):
                mode = 0.0
            lo = -1.0 if limits.allow_reverse else 0.0
            self.drive = (mode, lo, float(limits.v_max), math.radians(limits.omega_max_deg)) if mode else (0.0,)
        return self.drive

    def plan(self, control_dt: float) -> tuple[int, float]:
        if self.dt != control_dt:
            self.substeps, self.h = substep_plan(control_dt)
            self.dt = control_dt
        return self.substeps, self.h


def make_envs(env_id: str, num: int, **kwargs: Any) -> list[gym.Env]:
    """``num`` unwrapped reference envs of ``env_id`` (the engine's rovers)."""
    return [gym.make(env_id, **kwargs).unwrapped for _ in range(num)]


class BatchEngine:
    """B reference envs (``RoverIndoorEnv`` / ``RoverRescueEnv`` / ``RoverInspectionEnv``
    instances, any mix) stepped together; see the module docstring for what is batched."""

    def __init__(self, envs: Sequence[gym.Env], native: bool | None = None) -> None:
        """``native``: None uses the batch kernel when it loads; False forces the per-env
        reference path (same bits); True raises if the kernel is not available."""
        self.envs = [env.unwrapped for env in envs]
        self.num = len(self.envs)
        self._kernel = kernel() if native is None or native else None
        if native and self._kernel is None:
            raise RuntimeError("batch kernel requested but it could not be built or loaded")
        self.active = np.zeros(self.num, dtype=bool)
        self.last_obs: list[np.ndarray | None] = [None] * self.num
        self._args = np.zeros(max(1, self.num) * _ARGS_SIZE, dtype=np.uint8)
        self._args_addr = self._args.ctypes.data
        self._status = np.zeros(max(1, self.num), dtype=np.int32)
        self._status_addr = self._status.ctypes.data
        self._consts: dict[int, tuple] = {}  # id(FastLidar) -> (lidar, constants for its blocks)
        self._slots: list[tuple[WorldPhysics, _Slot] | None] = [None] * self.num
        self._rects: dict[int, tuple] = {}  # id(World) -> (world, its zone arrays, their addresses)
        self._sector_tables: dict[int, tuple] = {}
        self._static: list[tuple | None] = [None] * self.num  # per rover: see _statics
        self._obs_args = np.zeros(max(1, self.num) * _OBS_ARGS.size, dtype=np.uint8)  # (jobs <= rovers)
        self._obs_args_addr = self._obs_args.ctypes.data
        # lean mode (step_lean): one rb_lean block per rover, seen by numpy as (B, words) columns
        self._lean_arr = (_Lean * max(1, self.num))()
        self._lean_addr = ctypes.addressof(self._lean_arr)
        self._lean_f = np.frombuffer(self._lean_arr, dtype=np.float64).reshape(max(1, self.num), _LEAN_WORDS)
        self._lean_i = np.frombuffer(self._lean_arr, dtype=np.int64).reshape(max(1, self.num), _LEAN_WORDS)
        self._lean_keep: list[dict[str, Any] | None] = [None] * self.num  # what each block points at
        # the block is written for the env's current episode and state (cleared by reset and step)
        self._lean_ready_mask = np.zeros(self.num, dtype=bool)
        self._lean_all = np.arange(self.num, dtype=np.int64)
        self._lean_all_list = list(range(self.num))
        self.lean_ran = False  # whether the last step_lean ran in the lean kernel (False: it fell back to step)
        self._lean_hits: list[int] = []  # rovers whose block holds collision events of the last step
        self._lean_live = np.zeros(self.num, dtype=bool)  # the block is newer than the env object
        self._lean_act = np.zeros((self.num, 2))
        self._lean_monitors: list[Any] = [None] * self.num
        self._lean_hq = np.zeros((self.num, 1, 2))  # hypot requests: displacement, plume offsets
        self._lean_hr = np.zeros((self.num, 1))
        self._lean_obs: np.ndarray | None = None  # (B, width), allocated by the first lean rover
        self._grid_tables: dict[int, tuple] = {}
        self._scratch: dict[int, np.ndarray] = {}  # rays -> the lean scans' shared buffer
        self._lean_reach = np.zeros(self.num, dtype=np.int64)  # env.reachable of each lean episode
        self._lean_seed = np.zeros(self.num, dtype=np.int64)  # and its world's seed

    def _slot(self, b: int) -> _Slot:
        """Rover b's slot for its current episode. Kept here, keyed by the very physics object
        (a reset builds a new one), not on the physics: a copied or unpickled physics must never
        inherit another space's addresses."""
        physics = self.envs[b].physics
        entry = self._slots[b]
        if entry is None or entry[0] is not physics:
            entry = self._slots[b] = (physics, _Slot(physics))
        return entry[1]

    @classmethod
    def make(cls, env_id: str, num: int, native: bool | None = None, **kwargs: Any) -> BatchEngine:
        """``num`` rovers of ``env_id`` built with ``kwargs`` (as ``gymnasium.make`` takes them)."""
        return cls(make_envs(env_id, num, **kwargs), native=native)

    @property
    def native(self) -> bool:
        """Whether physics and LIDAR run in the batch kernel (same bits either way)."""
        return self._kernel is not None

    # ---- episodes -------------------------------------------------------------------------
    def reset(self, index: int, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset rover ``index`` (``env.reset(seed=..., options=...)``) and mark it active."""
        obs, info = self.envs[index].reset(seed=seed, options=options)
        self._lean_live[index] = False  # (the env starts afresh: a lean block is rewritten at its next step)
        self._lean_keep[index] = None
        self._lean_ready_mask[index] = False
        self.active[index] = True
        self.last_obs[index] = obs
        return obs, info

    def reset_all(self, seeds: Sequence[int | None], options: Sequence[dict | None] | None = None
                  ) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
        """Reset every rover, rover b with ``seeds[b]`` (and ``options[b]``)."""
        if len(seeds) != self.num:
            raise ValueError(f"{len(seeds)} seeds for {self.num} rovers")
        out = [self.reset(b, seeds[b], None if options is None else options[b]) for b in range(self.num)]
        return [o for o, _ in out], [i for _, i in out]

    # ---- stepping -------------------------------------------------------------------------
    def step(self, actions: np.ndarray | Sequence[np.ndarray]) -> BatchStep:
        """Advance every active rover one control step under ``actions[b]``; finished rovers are
        masked (not stepped) until reset."""
        if len(actions) != self.num:
            raise ValueError(f"{len(actions)} actions for {self.num} rovers")
        index = np.flatnonzero(self.active).tolist()
        rewards = np.zeros(self.num)
        terminated = np.zeros(self.num, dtype=bool)
        truncated = np.zeros(self.num, dtype=bool)
        infos: list[dict[str, Any] | None] = [None] * self.num
        stepped = np.zeros(self.num, dtype=bool)
        envs = self.envs
        if self._lean_live.any():  # rovers last stepped by step_lean: their envs first
            for b in np.flatnonzero(self._lean_live).tolist():
                self.sync(b)
        for b in index:  # (their lean blocks, if any, fall behind the envs now)
            self._lean_keep[b] = None
        self._lean_ready_mask[index] = False
        if index:
            with _LOCK:
                travelled = None
                if self._kernel is not None and all(envs[b].physics._cbodies is not None for b in index):
                    slots = [self._slot(b) for b in index]
                    if all(slot.sched is not None for slot in slots):
                        travelled = self._native_step(index, slots, actions)
                    else:  # an obstacle the kernel cannot move: Python moves it between substeps
                        travelled = self._physics(index, actions)
                        self._lidar(index)
                if travelled is None:  # the reference path, rover by rover
                    travelled = [envs[b].physics.step(envs[b]._drive_action(actions[b]), envs[b].control_dt)
                                 for b in index]
            for b, dist in zip(index, travelled, strict=True):
                env = envs[b]
                obs, reward, term, trunc, info = env._after_physics(dist)
                sensors = env.sensors
                if sensors.prescan is not None or sensors.preobs is not None:
                    sensors.prescan = sensors.preobs = None  # (unused: never carried to a later step)
                if env.__dict__.get("_pretraction") is not None:
                    env._pretraction = None
                self.last_obs[b] = obs
                rewards[b], terminated[b], truncated[b], infos[b] = reward, term, trunc, info
                stepped[b] = True
                if term or trunc:
                    self.active[b] = False
        obs_out = [o if o is not None else np.zeros(0) for o in self.last_obs]
        return BatchStep(obs_out, rewards, terminated, truncated, infos, stepped)

    def _physics(self, index: list[int], actions: Any) -> list[float]:
        """``WorldPhysics.step`` for every rover of ``index``: the set-points and obstacle moves
        in Python (the reference's own methods), every ``cpSpaceStep`` in the kernel."""
        kern = self._kernel
        envs = self.envs
        cp = _cp
        n = len(index)
        spaces = np.empty(n, dtype=np.uint64)
        bodies = np.empty(n, dtype=np.uint64)
        vw = np.empty(2 * n)
        hs = np.empty(n)
        plans = []
        starts = []
        any_obstacles = False
        for i, b in enumerate(index):
            env = envs[b]
            physics = env.physics
            substeps, h = substep_plan(env.control_dt)
            rover = physics.rover
            rover.command(env._drive_action(actions[b]), h)
            slot = self._slot(b)
            spaces[i], bodies[i] = slot.space, slot.body
            vw[2 * i] = rover.v
            vw[2 * i + 1] = rover.omega
            hs[i] = h
            plans.append((substeps, h, physics))
            any_obstacles = any_obstacles or bool(physics._obstacle_pairs)
            p = cp.cpBodyGetPosition(rover._cbody)
            starts.append((p.x, p.y))
        counts = {substeps for substeps, _, _ in plans}
        kern.set_velocity_funcs(kern.set_func, n, bodies.ctypes.data, kern.velocity_fn)
        try:
            if not any_obstacles and len(counts) == 1:
                # no Python between substeps: every substep of every space in one call
                substeps = counts.pop()
                kern.step_spaces(n, spaces.ctypes.data, vw.ctypes.data, hs.ctypes.data, substeps)
                for substeps, h, physics in plans:
                    for _ in range(substeps):
                        physics.time += h
            else:
                for k in range(max(counts)):
                    sel = [i for i, (substeps, _, _) in enumerate(plans) if substeps > k]
                    for i in sel:
                        _, h, physics = plans[i]
                        if physics._obstacle_pairs:
                            physics.move_obstacles(h)
                    if len(sel) == n:
                        kern.step_spaces(n, spaces.ctypes.data, vw.ctypes.data, hs.ctypes.data, 1)
                    else:
                        sub = np.array(sel, dtype=np.intp)
                        s_sp = np.ascontiguousarray(spaces[sub])
                        s_vw = np.ascontiguousarray(vw.reshape(n, 2)[sub])
                        s_h = np.ascontiguousarray(hs[sub])
                        kern.step_spaces(len(sel), s_sp.ctypes.data, s_vw.ctypes.data, s_h.ctypes.data, 1)
                    for i in sel:
                        _, h, physics = plans[i]
                        physics.time += h
        finally:  # the rovers' own Python velocity update again: env.step works as before
            kern.set_velocity_funcs(kern.set_func, n, bodies.ctypes.data, kern.python_velocity_fn)
        travelled = []
        for (x0, y0), (_, _, physics) in zip(starts, plans, strict=True):
            end = cp.cpBodyGetPosition(physics.rover._cbody)
            physics._boxes = None
            travelled.append(math.hypot(end.x - x0, end.y - y0))
        return travelled

    def _native_step(self, index: list[int], slots: list[_Slot], actions: Any) -> list[float]:
        """Physics and LIDAR of every rover of ``index`` in two kernel calls.

        Python keeps what the kernel cannot do exactly: the distance travelled (``math.hypot``:
        CPython's own algorithm, not libm's ``hypot``), the grid cell of each scan (built lazily
        in Python), and the set-points of envs or rovers of other kinds. The kernel runs
        ``rb_physics`` (set-points, every substep: obstacle moves, ``cpSpaceStep``, the clocks)
        and returns poses and obstacle boxes, which feed ``rb_scan_batch``.
        """
        kern = self._kernel
        envs = self.envs
        n = len(index)
        spaces, shapes, rovers, vw, hs, subs, times, first, clocks = [], [], [], [], [], [], [], [0], []
        scheds, cbodies, drive = [], [], []
        act = None
        try:  # the raw actions as DriveLimits.scale reads them (float64); other shapes: per rover
            act = np.asarray([actions[b] for b in index], dtype=np.float64)
        except (ValueError, TypeError):
            pass
        if act is None or act.shape != (n, 2):
            act = np.array([np.asarray(actions[b], dtype=np.float64).reshape(2) for b in index])
        act = np.ascontiguousarray(act)
        for b, slot in zip(index, slots, strict=True):
            env = envs[b]
            physics = env.physics
            substeps, h = slot.plan(env.control_dt)
            rover = physics.rover
            mode = slot.drive_mode(env)
            if mode[0]:  # the kernel takes the set-point (set_point in batch_kernel.c)
                drive.extend(mode)
                drive.append(env.traction if mode[0] == 2.0 else 1.0)
                drive.append(float(rover.monitor.touching))
                vw.append(0.0)
                vw.append(0.0)
            else:  # an env or rover of its own kind: its own Python, as the reference
                rover.command(env._drive_action(actions[b]), h)
                drive.extend((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                vw.append(rover.v)
                vw.append(rover.omega)
            spaces.append(slot.space)
            shapes.append(slot.shape)
            rovers.append(slot.body)
            hs.append(h)
            subs.append(substeps)
            times.append(physics.time)
            if slot.count:
                clocks.extend(physics.obstacle_clocks)
                scheds.append(slot.sched)
                cbodies.append(slot.cbodies)
            first.append(first[-1] + slot.count)
        total = first[-1]
        u64 = np.uint64
        a_spaces, a_shapes, a_rovers = np.array(spaces, dtype=u64), np.array(shapes, dtype=u64), np.array(rovers, dtype=u64)
        a_vw, a_h, a_times = np.array(vw, dtype=np.float64), np.array(hs, dtype=np.float64), np.array(times, dtype=np.float64)
        a_subs, a_first = np.array(subs, dtype=np.int64), np.array(first, dtype=np.int64)
        a_drive = np.array(drive, dtype=np.float64)
        if total:
            a_sched, a_cb = np.concatenate(scheds), np.concatenate(cbodies)
            a_clocks = np.array(clocks, dtype=np.float64)
        else:
            a_sched, a_cb, a_clocks = np.zeros((1, 16)), np.zeros(1, dtype=u64), np.zeros(1)
        pose = np.empty(5 * n)
        boxes = np.empty(4 * max(1, total))
        kern.set_velocity_funcs(kern.set_func, n, a_rovers.ctypes.data, kern.velocity_fn)
        try:
            kern.physics(n, a_spaces.ctypes.data, a_shapes.ctypes.data, a_rovers.ctypes.data, a_vw.ctypes.data,
                         a_h.ctypes.data, a_subs.ctypes.data, a_times.ctypes.data, a_first.ctypes.data,
                         a_sched.ctypes.data, a_cb.ctypes.data, a_clocks.ctypes.data, OBSTACLE_STANDOFF_M,
                         pose.ctypes.data, boxes.ctypes.data, act.ctypes.data, a_drive.ctypes.data)
        finally:  # the rovers' own Python velocity update again: env.step works as before
            kern.set_velocity_funcs(kern.set_func, n, a_rovers.ctypes.data, kern.python_velocity_fn)
        p = pose.tolist()
        back = a_times.tolist()
        set_points = a_vw.tolist()
        modes = drive[::6]
        clock_list = a_clocks.tolist() if total else []
        travelled = []
        hypot = math.hypot
        for i, b in enumerate(index):
            physics = envs[b].physics
            physics.time = back[i]
            if modes[i]:  # (Rover.command's state: the set-point the kernel computed)
                rover = physics.rover
                rover.v, rover.omega = set_points[2 * i], set_points[2 * i + 1]
            lo, hi = first[i], first[i + 1]
            if hi > lo:
                physics.obstacle_clocks[:] = clock_list[lo:hi]
                for memo in physics._last_state:  # (a pure cache of the schedules: recomputed)
                    memo[0] = memo[1] = None
            physics._boxes = None
            travelled.append(hypot(p[5 * i + 2] - p[5 * i], p[5 * i + 3] - p[5 * i + 1]))
        self._scan_all(index, p, first, boxes)
        return travelled

    def _statics(self, b: int) -> tuple:
        """Rover b's per-episode arguments of the LIDAR and observation kernels, computed once and
        kept while its physics, sensor suite and caster are the same objects."""
        env = self.envs[b]
        sensors = env.sensors
        lidar = sensors.lidar
        entry = self._static[b]
        if entry is None or entry[0] is not env.physics or entry[1] is not sensors or entry[2] is not lidar:
            lidar_static = obs_static = None
            if lidar._kernel is not None:
                _, cos_a, sin_a, rays, range_m, range_m2, inv_step, _ = self._constants(lidar)
                lidar_static = (cos_a, sin_a, rays, range_m, range_m2, inv_step)
                if self._observes(env, lean=True):
                    obs_static = self._obs_static(env, rays)
            # [6]: whether ``step`` hands the kernel's observation over (beacons layouts only: the
            # goal vector needs math.hypot, which only lean mode's hand-over provides)
            entry = self._static[b] = (env.physics, sensors, lidar, lidar_static, obs_static,
                                       isinstance(env, RoverIndoorEnv), self._observes(env))
        return entry

    def _obs_static(self, env: Any, rays: int) -> tuple | None:
        try:
            t_addr, n_t, h_addr, n_h, hills_addr, n_hills, s_addr, n_s = self._world_rects(env.world)
        except TypeError:
            return None
        layout = env.layout
        field = type(env) is not RoverIndoorEnv
        vector = layout.goal_mode == "vector"  # (lean mode only: two goal inputs, written after observe_one)
        goal = 2 if layout.pooled_beacons or vector else 2 * (layout.num_targets if field else n_t)
        tilt = bool(field and env._tilt)
        sectors = layout.lidar_sectors or 0
        order_addr = bounds_addr = 0
        if sectors:  # (the field envs pool with their own tables: the same values)
            order_addr, bounds_addr = self._tables(env if field else env.sensors)
        width = layout.lidar_width + 3 + goal + (2 if tilt else 0)
        s1 = (rays, sectors, order_addr, bounds_addr, layout.lidar_range_m, int(layout.proximity), t_addr, n_t)
        s2 = (h_addr, n_h, int(layout.pooled_beacons))
        s3 = (goal, int(field), int(tilt), hills_addr, n_hills, TILT_FULL_SCALE_RAD, s_addr, n_s,
              env.world.base_traction, UPHILL_LOSS, DOWNHILL_LOSS, CROSS_SLOPE_LOSS, MIN_TRACTION)
        return s1, s2, s3, width, n_t, field

    def _scan_all(self, index: list[int], p: list[float], first: list[int], boxes: np.ndarray) -> None:
        """``rb_scan_batch`` at the poses ``p`` (x0, y0, x, y, theta per rover) with the obstacle
        boxes ``boxes`` (rows from ``first[i]`` for rover i), left in ``sensors.prescan``; then
        ``rb_observe_batch`` for the rovers whose observation the kernel assembles."""
        envs = self.envs
        statics = [self._statics(b) for b in index]
        total_rays = sum(st[3][2] for st in statics if st[3] is not None)
        out = np.empty(max(1, total_rays))
        out_addr = out.ctypes.data
        boxes_addr = boxes.ctypes.data
        args = self._args
        pack = _ARGS.pack_into
        jobs = []
        ro = j = 0
        cos, sin = math.cos, math.sin
        for i, b in enumerate(index):
            st = statics[i]
            lidar_static = st[3]
            if lidar_static is None:
                continue  # a numpy caster: the env scans itself (same bits)
            env = envs[b]
            lidar = st[2]
            x, y, theta = p[5 * i + 2], p[5 * i + 3], p[5 * i + 4]
            addr, ncols, off_grid = lidar._grid.native_block(x, y)
            cos_a, sin_a, rays, range_m, range_m2, inv_step = lidar_static
            # the rays the env's observation will ask for: the suite's mask indoors, all rays in the
            # field envs (a wrong guess only means the env casts its own scan: same bits)
            rays_needed = st[1].rays_needed if st[5] else None
            mode, mask_addr, idx_addr, nidx = _ray_selection(lidar, rays_needed)
            flags = (1 if off_grid or theta != theta else 0) | (mode << 1)
            pack(args, j * _ARGS_SIZE, x, y, cos(theta), sin(theta), addr, ncols, 0, 0,
                 boxes_addr + 32 * first[i], first[i + 1] - first[i], flags,
                 mask_addr, idx_addr, nidx, cos_a, sin_a, rays, out_addr + 8 * ro, range_m, range_m2, inv_step)
            jobs.append((env, st, x, y, theta, rays_needed, ro, rays))
            ro += rays
            j += 1
        if not jobs:
            return
        self._kernel.scan_batch(self._args_addr, j, _ARGS_SIZE, self._status_addr)
        status = self._status[:j]
        if status.any():
            _check(int(status[np.flatnonzero(status)[0]]))
        observe = []
        for env, st, x, y, theta, rays_needed, ro, rays in jobs:
            ranges = out[ro:ro + rays].copy()  # (its own array, as FastLidar.scan returns)
            env.sensors.prescan = (x, y, theta, rays_needed, ranges)
            if st[4] is not None and st[6]:
                observe.append((env, st[4], x, y, theta, ranges, out_addr + 8 * ro))
        if observe:
            self._observe_all(observe)

    def _observes(self, env: Any, lean: bool = False) -> bool:
        """Whether the kernel assembles this env's observation: a beacons layout (``lean``: or a
        goal-vector one), the env's and the suite's own observation code (indoor:
        ``SensorSuite.observe``, which ``OnboardSensorSuite`` inherits: its on-board inputs are
        appended by the env after it; field: ``FieldEnv._observe``)."""
        layout = env.layout
        modes = ("beacons", "vector") if lean else ("beacons",)
        if (type(env.sensors) not in (SensorSuite, OnboardSensorSuite) or layout.goal_mode not in modes
                or layout.lidar_encoding not in ("range", "proximity")):
            return False
        if type(env) is RoverIndoorEnv:
            return True
        return isinstance(env, FieldEnv) and type(env)._observe is FieldEnv._observe

    def _world_rects(self, world: Any) -> tuple:
        entry = self._rects.get(id(world))
        if entry is None or entry[0] is not world:
            def rects(zones: list) -> np.ndarray:
                values = [[z.x0, z.y0, z.x1, z.y1] for z in zones]
                if any(type(v) is not float for row in values for v in row):
                    raise TypeError("zone corners must be Python floats")
                return np.array(values, dtype=np.float64).reshape(-1, 4)

            terrain = world.terrain
            hills = None
            if terrain is not None:
                hills = np.array(terrain._hills, dtype=np.float64).reshape(-1, 4)
                if any(type(v) is not float for row in terrain._hills for v in row):
                    raise TypeError("terrain hills must be Python floats")
            surfaces = [[*(s.rect.x0, s.rect.y0, s.rect.x1, s.rect.y1), s.traction] for s in world.surfaces]
            if any(type(v) is not float for row in surfaces for v in row) or type(world.base_traction) is not float:
                raise TypeError("surfaces and traction must be Python floats")
            arrays = (rects(world.targets), rects(world.hazards), hills,
                      np.array(surfaces, dtype=np.float64).reshape(-1, 5))
            targets, hazards, _, surf = arrays
            # addresses taken once: ``ndarray.ctypes`` costs ~1.5 us a call (the arrays live here)
            info = (targets.ctypes.data, len(targets), hazards.ctypes.data, len(hazards),
                    hills.ctypes.data if hills is not None else 0, len(hills) if hills is not None else -1,
                    surf.ctypes.data, len(surf))
            entry = self._rects[id(world)] = (world, arrays, info)
            if len(self._rects) > 4 * max(1, self.num):
                self._rects = {id(world): entry}
        return entry[2]

    def _tables(self, holder: Any) -> tuple[int, int]:
        """Addresses of a holder's sector tables (``_order``, ``_bounds``), taken once."""
        entry = self._sector_tables.get(id(holder))
        if entry is None or entry[0] is not holder or entry[1] is not holder._order:
            entry = self._sector_tables[id(holder)] = (holder, holder._order, holder._bounds,
                                                       holder._order.ctypes.data, holder._bounds.ctypes.data)
            if len(self._sector_tables) > 8 * max(1, self.num):
                self._sector_tables = {id(holder): entry}
        return entry[3], entry[4]

    def _observe_all(self, jobs: list) -> None:
        """``rb_observe_batch``: the observation of every job's rover from its scan, left in
        ``sensors.preobs`` with the visited flags it assumed (``SensorSuite.observe`` and
        ``FieldEnv._observe`` check them), and the field envs' traction in ``_pretraction``."""
        visited = np.concatenate([env.visited for env, *_ in jobs]).astype(np.uint8)
        after = np.zeros(max(1, visited.size), dtype=np.uint8)
        obs = np.empty(max(1, sum(job[1][3] for job in jobs)))
        traction = np.zeros(len(jobs))
        obs_addr, vis_addr, after_addr = obs.ctypes.data, visited.ctypes.data, after.ctypes.data
        traction_addr = traction.ctypes.data
        args = self._obs_args
        pack = _OBS_ARGS.pack_into
        size = _OBS_ARGS.size
        keep = []
        o = v = 0
        for j, (env, (s1, s2, s3, width, nt, field), x, y, theta, ranges, raw_addr) in enumerate(jobs):
            pack(args, j * size, x, y, theta, raw_addr, *s1, vis_addr + v, *s2, obs_addr + 8 * o, after_addr + v,
                 *s3, traction_addr + 8 * j)
            keep.append((env if field else None, x, y, theta, env.sensors, ranges, o, width, v, nt))
            o += width
            v += nt
        self._kernel.observe_batch(self._obs_args_addr, len(jobs), size, BEACON_RADIUS_M, HEAT_FALLOFF_M)
        flags = after.astype(bool).tolist()
        grip = traction.tolist()
        for j, (field_env, x, y, theta, sensors, ranges, o, width, v, nt) in enumerate(keep):
            sensors.preobs = (ranges, flags[v:v + nt], obs[o:o + width].copy())
            if field_env is not None:
                field_env._pretraction = (x, y, theta, grip[j])

    def _constants(self, lidar: Any) -> tuple:
        entry = self._consts.get(id(lidar))
        if entry is None or entry[0] is not lidar:
            kern = lidar._kernel
            entry = (lidar, kern._cos.ctypes.data, kern._sin.ctypes.data, lidar.rays, lidar.range_m,
                     lidar.range_m2, lidar.inv_step, kern)
            if len(self._consts) > 4 * max(1, self.num):
                self._consts.clear()
            self._consts[id(lidar)] = entry
        return entry

    def _lidar(self, index: list[int]) -> None:
        """Every rover's scan at its new pose in one kernel call, left in ``sensors.prescan``."""
        envs = self.envs
        jobs = []
        total_rays = total_box = 0
        for b in index:
            env = envs[b]
            sensors = env.sensors
            lidar = sensors.lidar
            if lidar._kernel is None:
                continue  # a numpy caster: the env scans itself (same bits)
            physics = env.physics
            boxes = physics.obstacle_boxes() if physics.obstacle_bodies else None
            # the rays the env's observation will ask for: the suite's mask indoors, all rays in the
            # field envs (a wrong guess only means the env casts its own scan: same bits)
            rays_needed = sensors.rays_needed if isinstance(env, RoverIndoorEnv) else None
            jobs.append((b, env, lidar, boxes, rays_needed))
            total_rays += lidar.rays
            if boxes is not None:
                total_box += boxes.size
        if not jobs:
            return
        out = np.empty(total_rays)
        out_addr = out.ctypes.data
        extra = np.empty(max(1, total_box))
        extra_addr = extra.ctypes.data
        args = self._args
        scan_pack, const_pack, scan_size = _ARGS_SCAN.pack_into, _ARGS_CONST.pack_into, _ARGS_SCAN.size
        ro = bo = 0
        slots = []
        for j, (_b, env, lidar, boxes, rays_needed) in enumerate(jobs):
            x, y, theta = env.physics.rover.pose
            addr, ncols, off_grid = lidar._grid.native_block(x, y)
            _, cos_a, sin_a, rays, range_m, range_m2, inv_step, kern = self._constants(lidar)
            mode, mask_addr, idx_addr, nidx = _ray_selection(lidar, rays_needed)
            flags = (1 if off_grid or theta != theta else 0) | (mode << 1)
            nb = 0
            box_addr = extra_addr + 8 * bo
            if boxes is not None and boxes.size:
                extra[bo:bo + boxes.size] = boxes.ravel()
                nb = boxes.size // 4
                bo += boxes.size
            off = j * _ARGS_SIZE
            scan_pack(args, off, x, y, math.cos(theta), math.sin(theta), addr, ncols, 0, 0, box_addr, nb, flags)
            const_pack(args, off + scan_size, mask_addr, idx_addr, nidx, cos_a, sin_a, rays,
                       out_addr + 8 * ro, range_m, range_m2, inv_step)
            slots.append((env, x, y, theta, rays_needed, ro, rays))
            ro += rays
        self._kernel.scan_batch(self._args_addr, len(jobs), _ARGS_SIZE, self._status_addr)
        status = self._status[:len(jobs)]
        if status.any():
            _check(int(status[np.flatnonzero(status)[0]]))
        for env, x, y, theta, rays_needed, ro, rays in slots:
            env.sensors.prescan = (x, y, theta, rays_needed, out[ro:ro + rays])

    # ---- lean mode ------------------------------------------------------------------------
    def step_lean(self, actions: np.ndarray | Sequence[np.ndarray]) -> LeanStep:
        """``step`` without the per-step ``info`` dicts: the same observations, rewards,
        terminations and truncations bit for bit, and the info of each rover whose episode ended
        this step (``LeanStep.infos``, the very dict ``step`` would have returned).

        Why: evolution and evaluation read only the observations and each episode's outcome, and
        the per-rover Python of a step (the env's bookkeeping, info dicts, the kernels' argument
        packing) was most of the engine's time. Here each rover's episode state lives in a kernel
        block (``rb_lean``), written once per episode; a step is two kernel calls and a few
        batch-wide numpy operations (see batch_kernel.c). The env objects are written back at an
        episode's end (or by ``sync``); between, read the engine, not the envs, and reset or step
        rovers only through the engine (``reset``, ``step``, ``step_lean``). A batch with a
        rover the lean kernel cannot run (another env class, obstacles or zones that are not
        plain floats, mixed observation widths, no native kernel) is stepped by
        ``step`` and the result converted: the same values, no gain.
        """
        if len(actions) != self.num:
            raise ValueError(f"{len(actions)} actions for {self.num} rovers")
        active = self.active
        everyone = bool(active.all())
        index = self._lean_all_list if everyone else np.flatnonzero(active).tolist()
        rewards = np.zeros(self.num)
        terminated = np.zeros(self.num, dtype=bool)
        truncated = np.zeros(self.num, dtype=bool)
        infos: dict[int, dict[str, Any]] = {}
        if not index:
            return LeanStep(self._lean_obs_buffer(), rewards, terminated, truncated, active.copy(), infos)
        with _LOCK:
            ready = self._lean_ready_mask
            if not (ready.all() if everyone else ready[index].all()) and not all([self._lean_ready(b) for b in index]):
                self.lean_ran = False
                return self._lean_fallback(actions, index)
            self.lean_ran = True
            stepped = active.copy()
            kern = self._kernel
            act = self._lean_act
            try:
                act[:] = actions
            except (ValueError, TypeError):
                act[:] = [np.asarray(actions[b] if active[b] else (0.0, 0.0), dtype=np.float64).reshape(2)
                          for b in range(self.num)]
            if everyone:  # (slices, not gathers, for the whole batch)
                idx, monitors, sel = self._lean_all, self._lean_monitors, slice(None)
            else:
                idx = np.array(index, dtype=np.int64)
                monitors = [self._lean_monitors[b] for b in index]
                sel = idx
            touching = np.fromiter(map(_TOUCHING, monitors), dtype=np.int64, count=len(index))
            kern.lean_physics(self._lean_addr, idx.ctypes.data, len(index), act.ctypes.data, touching.ctypes.data,
                              OBSTACLE_STANDOFF_M)
            # the lengths CPython's math.hypot gives (its own algorithm, not libm's hypot)
            q = self._lean_hq[sel]
            self._lean_hr[sel] = np.fromiter(map(math.hypot, q[..., 0].ravel().tolist(), q[..., 1].ravel().tolist()),
                                             dtype=np.float64, count=q.shape[0] * q.shape[1]).reshape(q.shape[:2])
            words = self._lean_i
            if self._lean_hits:  # (last step's collision events: cleared)
                words[self._lean_hits, _W_IMPACTS] = 0
                words[self._lean_hits, _W_SEVERE] = 0
            hits = [i for i, events in enumerate(map(_EVENTS, monitors)) if events]  # (rare: a contact began)
            self._lean_hits = [index[i] for i in hits]
            for i in hits:
                b, impacts = index[i], monitors[i].drain()
                words[b, _W_IMPACTS] = len(impacts)
                words[b, _W_SEVERE] = int(any(speed >= SEVERE_IMPACT_SPEED for speed in impacts))
            self._lean_finish(idx, rewards, terminated, truncated)
            self._lean_live[sel] = True
            ends = terminated | truncated
            if ends.any():
                for b in np.flatnonzero(ends).tolist():
                    infos[b] = self._lean_end(b)
        return LeanStep(self._lean_obs, rewards, terminated, truncated, stepped, infos)

    def _lean_finish(self, idx: np.ndarray, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray
                     ) -> None:
        """``rb_lean_finish`` for the rovers ``idx`` (their outputs into the three arrays, by rover);
        grid cells not built yet are built (Python, ``LidarGrid.native_block``) and those rovers
        finished in a second call."""
        status = self._status[:idx.size]
        self._kernel.lean_finish(self._lean_addr, idx.ctypes.data, idx.size, status.ctypes.data, BEACON_RADIUS_M,
                                 HEAT_FALLOFF_M, rewards.ctypes.data, terminated.ctypes.data, truncated.ctypes.data)
        if not status.any():
            return
        bad = status[status < 0]  # (the scan's errors: as FastLidar.scan raises them)
        if bad.size:
            _check(int(bad[0]))
        again = idx[status == _CELL_MISSING]
        poses = self._lean_f[again, _W_POSE + 2:_W_POSE + 4].tolist()
        for b, (x, y) in zip(again.tolist(), poses, strict=True):
            keep = self._lean_keep[b]
            grid, table = keep["grid"], keep["table"]
            addr, ncols, every = grid.native_block(x, y)
            k = int((y - grid.y0) / grid.cell_m) * grid.nx + int((x - grid.x0) / grid.cell_m)
            table[k] = (addr, ncols, int(every))
        again = np.ascontiguousarray(again)
        self._lean_finish(again, rewards, terminated, truncated)

    def _lean_obs_buffer(self) -> np.ndarray:
        return self._lean_obs if self._lean_obs is not None else np.zeros((self.num, 0))

    def _lean_fallback(self, actions: Any, index: list[int]) -> LeanStep:
        """``step`` for a batch the lean kernel cannot run, in ``LeanStep`` form."""
        for b in index:
            if self._lean_live[b]:
                self.sync(b)
        out = self.step(actions)
        rows = [out.obs[b] for b in range(self.num)]
        widths = {o.size for b, o in enumerate(rows) if out.stepped[b]}
        if len(widths) > 1:
            raise ValueError("step_lean needs one observation width for the whole batch")
        width = widths.pop() if widths else 0
        obs = np.zeros((self.num, width))
        for b in np.flatnonzero(out.stepped).tolist():
            obs[b] = rows[b]
        infos = {b: out.infos[b] for b in np.flatnonzero(out.terminated | out.truncated).tolist()}
        return LeanStep(obs, out.rewards, out.terminated, out.truncated, out.stepped, infos)

    def _lean_end(self, b: int) -> dict[str, Any]:
        """Rover b's episode ended in lean mode: its env written back, its final info built by
        the env's own ``_info`` (as ``_finish_step`` does), its observation kept."""
        self.sync(b)
        block = self._lean_arr[b]
        env = self.envs[b]
        info = env._info(dict(zip(TERMS, block.terms, strict=True)))
        info["severe_collision"] = bool(block.severe)
        info["stuck"] = bool(block.stuck)
        self.active[b] = False
        self.last_obs[b] = self._lean_obs[b].copy()
        return info

    def lean_info(self, b: int) -> dict[str, Any]:
        """The info ``step`` would have returned for rover b's last lean step (not ended: an
        ended rover's is in ``LeanStep.infos``): the env's own ``_info`` after writing back the
        state it reads (the scalars, the fitness totals; ``visited``, the pose and the world are
        live), plus ``severe_collision`` and ``stuck``. Why: the vector envs' contract is a
        per-step info, and this costs a few microseconds where a full ``sync`` costs tens."""
        block = self._lean_arr[b]
        env = self.envs[b]
        env.steps = int(block.steps)
        env.explored = int(block.explored)
        env.collisions = int(block.collisions)
        env.success = bool(block.success)
        if block.field:
            env.returned = bool(block.returned)
            env.traction = float(block.drive[4])
        totals = env.fitness.totals
        for key, value in zip(TERMS, block.totals, strict=True):
            totals[key] = value
        info = env._info(dict(zip(TERMS, block.terms, strict=True)))
        info["severe_collision"] = bool(block.severe)
        info["stuck"] = bool(block.stuck)
        return info

    def lean_info_columns(self, index: list[int]) -> dict[str, Any]:
        """The per-step infos of the lean rovers ``index`` (all stepped, not ended, envs of one
        class) as columns: key -> array over ``index`` (a dict of arrays for the two term dicts),
        keys in ``_info``'s order, each column what ``lean_info``'s dicts hold, batch-wide. Why:
        a vector env batches the infos into exactly such columns; building them from the blocks
        skips a dict per env. The caller checks the key order against a real info of the env."""
        idx = np.asarray(index, dtype=np.int64)
        f, i = self._lean_f[idx], self._lean_i[idx]
        terms, totals = f[:, _W["terms"]:_W["terms"] + 8], f[:, _W["totals"]:_W["totals"] + 8]
        fitness = 0.0 + totals[:, 0]  # float(sum(totals.values())): 0, then the terms in order
        for k in range(1, 8):
            fitness = fitness + totals[:, k]
        visited = i[:, _W["nvisited"]].copy()
        reach, explored = self._lean_reach[idx], i[:, _W["explored"]]
        area = np.zeros(idx.size)
        np.divide(explored, reach, out=area, where=reach != 0)  # (int / int: correctly rounded, as Python's)
        poses = np.full(idx.size, None, dtype=object)
        for r, pose in enumerate(f[:, _W_POSE + 2:_W_POSE + 5].tolist()):
            poses[r] = tuple(pose)
        out: dict[str, Any] = {
            "reward_terms": {key: terms[:, k].copy() for k, key in enumerate(TERMS)},
            "fitness_terms": {key: totals[:, k].copy() for k, key in enumerate(TERMS)},
            "fitness": fitness, "success": i[:, _W["success"]] != 0, "collisions": i[:, _W["collisions"]].copy(),
            "targets_visited": visited, "num_targets": i[:, _W["nt"]].copy(), "area_explored": area,
            "sim_time": i[:, _W["steps"]].astype(np.float64) * f[:, _W["control_dt"]],
            "pose": poses, "world_seed": self._lean_seed[idx].copy(),
        }
        env = self.envs[index[0]]
        if isinstance(env, FieldEnv):
            out["returned"] = i[:, _W["returned"]] != 0
            out["traction"] = f[:, _W["drive"] + 4].copy()
            if type(env) is RoverRescueEnv:
                out["survivors_found"] = visited.copy()
            elif type(env) is RoverInspectionEnv:
                out["checkpoints_visited"] = visited.copy()
        out["severe_collision"] = i[:, _W["severe"]] != 0
        out["stuck"] = i[:, _W["stuck"]] != 0
        return out

    def sync(self, b: int) -> None:
        """Write rover b's lean-mode state back into its env (and physics, rover, sensors), so the
        env object is what stepping it alone would have left; a no-op if nothing is pending."""
        if not self._lean_live[b]:
            return
        self._lean_live[b] = False
        keep = self._lean_keep[b]
        block = self._lean_arr[b]
        env = self.envs[b]
        if block.trail_len > block.trail_cap:
            raise RuntimeError("lean mode: trail buffer overflow (this is a bug)")
        trail = keep["trail"][:block.trail_len].tolist()
        env.trail.extend(map(tuple, trail))
        block.trail_len = 0
        env.steps = int(block.steps)
        env.explored = int(block.explored)
        env.collisions = int(block.collisions)
        env.success = bool(block.success)
        env.in_hazard = [bool(v) for v in keep["in_hazard"].tolist()]
        if block.field:
            env.returned = bool(block.returned)
            env.traction = float(block.drive[4])
            env.in_plume = [bool(v) for v in keep["in_plume"].tolist()]
        totals = env.fitness.totals
        for key, value in zip(TERMS, block.totals, strict=True):
            totals[key] = value
        env.fitness.cells_rewarded = int(block.cells_rewarded)
        stagnation = env.stagnation
        hist = keep["hist"]
        cap = block.window + 1
        order = [(block.hist_head + k) % cap for k in range(block.hist_len)]
        stagnation.history.clear()
        stagnation.history.extend((float(hist[k, 0]), float(hist[k, 1])) for k in order)
        stagnation.steps_since_goal = int(block.since_goal)
        physics = env.physics
        physics.time = float(block.time)
        if block.nobst:
            physics.obstacle_clocks[:] = keep["clocks"].tolist()
            for memo in physics._last_state:  # (a pure cache of the schedules: recomputed)
                memo[0] = memo[1] = None
        physics._boxes = None
        rover = physics.rover
        rover.v, rover.omega = float(block.vw[0]), float(block.vw[1])
        if block.gp_slot >= 0:  # (goal progress: the step's goal is the visited flags' now)
            env._progress_d = float(block.progress_d)
            env._progress_visited = env.visited.copy()
        if block.hv_slot >= 0:
            od = env.sensors.odometry
            od.px, od.py, od.bias = float(block.odo[2]), float(block.odo[3]), float(block.odo[4])
            od._x, od._y = float(block.odo[5]), float(block.odo[6])
        if block.steps > keep["steps0"]:  # (the last scan, as the env's observation leaves it)
            env.sensors.last_ranges = self._last_scan(b, keep)

    def _lean_ready(self, b: int) -> bool:
        """Whether rover b runs in the lean kernel; its block is (re)written for a new episode."""
        keep = self._lean_keep[b]
        env = self.envs[b]
        if keep is not None and keep["physics"] is env.physics:
            return keep["ok"]
        self._lean_live[b] = self._lean_ready_mask[b] = False
        ok = False
        try:
            ok = self._lean_setup(b)
        except TypeError:  # (numbers of other types: the reference path)
            ok = False
        if not ok:
            self._lean_keep[b] = {"physics": env.physics, "ok": False}
        return ok

    def _lean_setup(self, b: int) -> bool:
        """Write rover b's block from its env's current state (after a reset, or mid-episode);
        False if the lean kernel cannot run it exactly."""
        env = self.envs[b]
        kern = self._kernel
        cls = type(env)
        if kern is None or not getattr(kern, "lean", False) or cls not in (RoverIndoorEnv, RoverRescueEnv, RoverInspectionEnv) or env.physics is None:
            return False
        physics = env.physics
        sensors = env.sensors
        onboard = bool(env.__dict__.get("_onboard", False))
        if physics._cbodies is None or type(sensors) is not (OnboardSensorSuite if onboard else SensorSuite):
            return False
        slot = self._slot(b)
        mode = slot.drive_mode(env)
        rover = physics.rover
        if slot.sched is None or not mode[0] or type(rover.monitor) is not CollisionMonitor:
            return False
        st = self._statics(b)
        lidar_static, obs_static = st[3], st[4]
        if lidar_static is None or obs_static is None:
            return False
        s1, s2, s3, base_width, n_t, field = obs_static
        layout = env.layout
        indoor_tilt = bool(cls is RoverIndoorEnv and env._tilt)  # (zeros inserted before hazard)
        base_width += 2 * indoor_tilt
        width = base_width + (layout.onboard_width if onboard else 0)
        if self._lean_obs is None:
            self._lean_obs = np.zeros((self.num, width))  # (kept: blocks point into it)
        if self._lean_obs.shape[1] != width:
            return False  # one observation width per batch
        world = env.world
        fitness, stagnation = env.fitness, env.stagnation
        if type(fitness) is not FitnessAccumulator or type(stagnation) is not StagnationDetector:
            return False
        c = fitness.constants
        numbers = [c.goal, c.return_bonus, c.exploration_per_cell, c.time_per_s, c.distance_per_m, c.collision,
                   c.hazard_entry, c.stagnation]
        totals = [fitness.totals[k] for k in TERMS]
        if list(fitness.totals) != list(TERMS) or any(type(v) is not float for v in (*numbers, *totals)):
            return False
        zone = world.start_zone
        floats = [zone.x0, zone.y0, zone.x1, zone.y1, world.cell_size, env.control_dt, env.max_time_s,
                  stagnation.min_displacement, physics.time, *physics.obstacle_clocks]
        ints = [c.exploration_cap_cells, fitness.cells_rewarded, env.steps, env.explored, env.collisions,
                stagnation.window, stagnation.steps_since_goal]
        if any(type(v) is not float for v in floats) or any(type(v) is not int for v in ints):
            return False
        rows, cols = world.grid_shape
        cells, reach = env.cells, world.reachable_cells
        for arr in (cells, reach):
            if arr.dtype != np.bool_ or arr.shape != (rows, cols) or not arr.flags.c_contiguous:
                return False
        visited = env.visited
        if visited.dtype != np.bool_ or visited.shape != (n_t,) or not visited.flags.c_contiguous:
            return False
        plumes = list(world.plumes) if field else []
        rec = []
        for plume in plumes:
            if type(plume) is not Plume:
                return False
            rec.append([*plume.origin, *plume.direction, plume.speed, plume.length, plume.radius, plume.phase_m])
        if any(type(v) is not float for row in rec for v in row):
            return False
        lidar = st[2]
        grid = lidar._grid
        table = self._grid_table(grid)
        cos_a, sin_a, rays, range_m, range_m2, inv_step = lidar_static
        rays_needed = st[1].rays_needed if st[5] else None
        ray_mode, mask_addr, idx_addr, nidx = _ray_selection(lidar, rays_needed)
        t_addr, n_targets, h_addr, n_h = s1[6], s1[7], s2[0], s2[1]

        block = self._lean_arr[b]
        ctypes.memset(ctypes.addressof(block), 0, ctypes.sizeof(_Lean))
        substeps, h = slot.plan(env.control_dt)
        nobst = slot.count
        steps_left = int(math.ceil((env.max_time_s - env.sim_time) / env.control_dt)) + 16
        keep: dict[str, Any] = {
            "physics": physics, "ok": True, "grid": grid, "table": table, "sched": slot.sched,
            "cbodies": slot.cbodies, "clocks": np.array(physics.obstacle_clocks, dtype=np.float64),
            "boxes": np.zeros((max(1, nobst), 4)), "ranges": self._scan_scratch(rays) if _SHARED_SCAN else np.zeros(rays),
            "in_hazard": np.array(env.in_hazard, dtype=np.uint8).reshape(-1),
            "in_plume": np.array(env.in_plume if field else [], dtype=np.uint8).reshape(-1),
            "plumes": np.array(rec, dtype=np.float64).reshape(-1, 8),
            "hist": np.zeros((stagnation.window + 1, 2)), "after": np.zeros(max(1, n_t), dtype=np.uint8),
            "trail": np.zeros((max(1, steps_left), 2)), "steps0": env.steps, "visited": visited, "cells": cells,
            "reach": reach, "world": world, "rects": self._rects.get(id(world)),
        }
        if len(env.in_hazard) != n_h or (field and len(env.in_plume) != len(plumes)):
            return False
        extra = self._lean_extras(env, onboard, visited)
        if extra is None:
            return False
        slots = 1 + len(plumes)  # hypot requests: displacement, plumes, then gp (2), gv, hv
        gp_slot = gv_slot = hv_slot = -1
        if extra["gp"]:
            gp_slot, slots = slots, slots + 2
        if layout.goal_mode == "vector":
            gv_slot, slots = slots, slots + 1
        if extra["odometry"] is not None:
            hv_slot, slots = slots, slots + 1
        self._lean_plume_room(slots)
        hq, hr = self._lean_hq, self._lean_hr
        block.space, block.shape, block.body = slot.space, slot.shape, slot.body
        block.h, block.substeps, block.time = h, substeps, physics.time
        block.nobst, block.obst, block.bodies = nobst, slot.sched.ctypes.data, slot.cbodies.ctypes.data
        block.clocks, block.boxes = keep["clocks"].ctypes.data, keep["boxes"].ctypes.data
        traction = env.traction if field else 1.0
        if type(traction) is not float:
            return False
        block.drive[:] = [*mode, traction, 0.0]
        block.grid, block.gx0, block.gy0, block.gcell = table.ctypes.data, grid.x0, grid.y0, grid.cell_m
        block.gnx, block.gny = grid.nx, grid.ny
        every = grid._everything_ref
        block.every_block, block.every_cols = every[0], every[1]
        block.scan_mode = ray_mode << 1
        scan = block.scan
        scan.mask, scan.idx, scan.nidx, scan.cos_t, scan.sin_t, scan.rays = mask_addr, idx_addr, nidx, cos_a, sin_a, rays
        scan.out, scan.range_m, scan.range_m2, scan.inv_step = keep["ranges"].ctypes.data, range_m, range_m2, inv_step
        obs = block.obs
        (obs.rays, obs.sectors, obs.order, obs.bounds, obs.range_m, obs.proximity, obs.targets, obs.nt) = s1
        obs.visited = visited.ctypes.data
        obs.hazards, obs.nh, obs.pooled = s2
        (obs.goal_width, obs.field, obs.tilt, obs.hills, obs.nhills, obs.tilt_scale, obs.surfaces, obs.nsurf,
         obs.base_traction, obs.uphill, obs.downhill, obs.cross, obs.min_traction) = s3
        obs.out = self._lean_obs[b].ctypes.data
        if gv_slot >= 0:
            obs.nt = 0  # (observe_one lights no beacons; the finish kernel writes the goal vector)
        block.gp_slot, block.gp, block.progress_d = gp_slot, extra["gp"], extra["progress_d"]
        block.start_xy[:] = extra["start"]
        block.gv_slot, block.gv_scale = gv_slot, GOAL_VECTOR_SCALE_M
        block.ob_offset = base_width if onboard else -1
        block.hv_slot, block.hv_scale = hv_slot, HOME_VECTOR_SCALE_M
        if extra["odometry"] is not None:
            block.odo[:] = extra["odometry"]
        block.ob_clock = int(onboard and layout.mission_clock)
        block.ob_left = int(onboard and layout.targets_left)
        block.need_left = env.targets_for_return()
        block.indoor_tilt = int(indoor_tilt)
        block.hq, block.hr = hq[b].ctypes.data, hr[b].ctypes.data
        block.field = int(field)
        if cls is RoverRescueEnv:
            block.success_rule, block.success_count = 2, min(RESCUE_SURVIVORS_FOR_SUCCESS, len(world.targets))
        else:
            block.success_rule = 1 if field else 0
        block.need_return = env.targets_for_return() if field else n_t
        block.start_zone[:] = [zone.x0, zone.y0, zone.x1, zone.y1]
        block.visited, block.nt, block.targets = visited.ctypes.data, n_targets, t_addr
        block.hazards, block.nh, block.in_hazard = h_addr, n_h, keep["in_hazard"].ctypes.data
        block.nplumes, block.plumes, block.in_plume = len(plumes), keep["plumes"].ctypes.data, keep["in_plume"].ctypes.data
        block.cells, block.reachable, block.rows, block.cols = cells.ctypes.data, reach.ctypes.data, rows, cols
        block.cell_size, block.explored, block.steps = world.cell_size, env.explored, env.steps
        block.control_dt, block.max_time_s, block.charge_early_end = env.control_dt, env.max_time_s, int(env.charge_early_end)
        block.collisions, block.success = env.collisions, int(bool(env.success))
        block.returned = int(bool(env.returned)) if field else 0
        block.window, block.min_disp, block.hist = stagnation.window, stagnation.min_displacement, keep["hist"].ctypes.data
        history = list(stagnation.history)
        for k, (hx, hy) in enumerate(history):
            keep["hist"][k] = (hx, hy)
        block.hist_len, block.hist_head, block.since_goal = len(history), 0, stagnation.steps_since_goal
        block.c[:] = numbers
        block.cap, block.cells_rewarded = c.exploration_cap_cells, fitness.cells_rewarded
        block.totals[:] = totals
        block.after = keep["after"].ctypes.data
        block.trail, block.trail_cap, block.trail_len = keep["trail"].ctypes.data, keep["trail"].shape[0], 0
        block.nvisited = int(np.count_nonzero(visited))
        self._lean_reach[b], self._lean_seed[b] = env.reachable, env.world.seed
        self._lean_keep[b] = keep
        self._lean_monitors[b] = rover.monitor
        self._lean_ready_mask[b] = True
        return True

    @staticmethod
    def _lean_extras(env: Any, onboard: bool, visited: np.ndarray) -> dict[str, Any] | None:
        """Goal-progress, goal-vector and odometry state of rover b's env for its block, or None
        where the kernel could not reproduce it (numbers that are not Python floats, a goal
        progress whose visited flags are not the env's)."""
        world = env.world
        start = [world.start[0], world.start[1]]
        gp = env.goal_progress
        progress_d = 0.0
        if type(gp) is not float or any(type(v) is not float for v in start):
            return None
        if gp:
            progress_d = env._progress_d
            # (the step's goal is next_goal of _progress_visited: the env keeps it equal to visited)
            pv = env._progress_visited
            if type(progress_d) is not float or pv.shape != visited.shape or not np.array_equal(pv, visited):
                return None
        odometry = None
        if onboard and env.layout.home_vector:
            od = env.sensors.odometry
            if type(od) is not DeadReckoning:
                return None
            odometry = [od.gain, od.drift, od.px, od.py, od.bias, od._x, od._y]
            if any(type(v) is not float for v in odometry):
                return None
        if type(env.targets_for_return()) is not int:
            return None
        return {"gp": gp, "progress_d": progress_d, "start": start, "odometry": odometry}

    def _scan_scratch(self, rays: int) -> np.ndarray:
        """The one buffer every lean rover's scan of ``rays`` rays is cast into: the observation
        reads it at once, so it need not outlive the rover's step, and one buffer for the batch
        stays in cache where B buffers would not (``_last_scan`` recasts a kept scan)."""
        buf = self._scratch.get(rays)
        if buf is None:
            buf = self._scratch[rays] = np.zeros(rays)
        return buf

    def _last_scan(self, b: int, keep: dict[str, Any]) -> np.ndarray:
        """Rover b's last scan as its own array: cast again by the same function with the block's
        arguments of that step (pose, cell, boxes, rays) where the batch shares one buffer."""
        if not _SHARED_SCAN:
            return keep["ranges"].copy()
        block = self._lean_arr[b]
        out = np.zeros(keep["ranges"].size)
        args = _RlArgs.from_buffer_copy(block.scan)
        args.out = out.ctypes.data
        status = np.zeros(1, dtype=np.int32)
        self._kernel.scan_batch_pruned(ctypes.addressof(args), 1, ctypes.sizeof(_RlArgs), status.ctypes.data)
        _check(int(status[0]))
        return out

    def _lean_plume_room(self, slots: int) -> None:
        """The hypot hand-over arrays hold ``slots`` requests per rover (the displacement, the
        plumes, the goal distances and vectors; grown, and every block re-pointed, when a rover
        needs more; a rover's unused slots are computed too, and never read)."""
        if self._lean_hr.shape[1] >= slots:
            return
        hq = np.zeros((self.num, slots, 2))
        hr = np.zeros((self.num, slots))
        self._lean_hq, self._lean_hr = hq, hr
        for b in range(self.num):
            self._lean_arr[b].hq, self._lean_arr[b].hr = hq[b].ctypes.data, hr[b].ctypes.data

    def _grid_table(self, grid: Any) -> np.ndarray:
        """(nx * ny, 3) int64 table of a LIDAR grid's cells (block address, columns, everything),
        0 where a cell is not built yet (the kernel then asks, see ``_lean_finish``)."""
        entry = self._grid_tables.get(id(grid))
        if entry is None or entry[0] is not grid:
            table = np.zeros((grid.nx * grid.ny, 3), dtype=np.int64)
            for k, ref in enumerate(grid._refs):
                if ref is not None:
                    table[k] = (ref[0], ref[1], int(ref[2]))
            entry = self._grid_tables[id(grid)] = (grid, table)
        return entry[1]
