"""Sensor layouts: the ordered, named description of a controller's inputs.

A layout travels inside every champion bundle, so the code generator, the firmware and the
simulator all agree on what input ``i`` means without importing each other. It therefore
serialises to plain JSON types only (``to_dict``) and rebuilds itself from them (``from_dict``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.scenarios import OUTDOOR_RANGE_M, SCENARIOS

LIDAR_RAYS = 720
# A layout names its scenario, but a layout for a scenario outside the registry (a user's own
# world) still gets defaults: five beacon targets, the outdoor LIDAR scale, no tilt.
FALLBACK_TARGETS = 5
GOAL_MODES = ("beacons", "vector")
TILT_FULL_SCALE_DEG = 30.0  # a tilt input of +-1 means a slope of 30 degrees or more
TILT_NAMES = ("tilt_pitch", "tilt_roll")
# How a LIDAR distance d becomes an input: "range" d/R (1 = nothing within R), or "proximity"
# 1 - d/R (0 = nothing within R), the Braitenberg convention in which a weight acts only near things.
LIDAR_ENCODINGS = ("range", "proximity")
# On-board inputs (opt-in, after ``hazard``): what the rover's own computer knows without any
# external sensor -- its dead-reckoned way home, the mission clock and the mission's progress.
# The heuristics have them (their own odometry and memory); a layout option gives them to a network.
HOME_NAMES = ("home_dx", "home_dy")
CLOCK_NAME = "mission_clock"
LEFT_NAME = "targets_left"
HOME_VECTOR_SCALE_M = 10.0  # the home vector saturates (keeps its direction) beyond this distance, as the goal vector
# The dead reckoning's error model (sim.sensors.DeadReckoning), here because the home inputs'
# descriptions state it: per episode, an odometer scale error and a heading drift rate, each
# normal with this standard deviation and clipped at three of them.
ODOMETRY_SCALE_SD = 0.02  # 2 % of the distance travelled (wheel radius, slip calibration)
ODOMETRY_DRIFT_SD_DEG_S = 0.01  # heading bias growing at 0.01 deg/s (36 deg/h: an uncalibrated MEMS gyro)


@dataclass(frozen=True)
class InputSpec:
    """One controller input: its name, value range and physical meaning."""

    name: str
    low: float
    high: float
    unit: str
    description: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "low": float(self.low),
            "high": float(self.high),
            "unit": self.unit,
            "description": self.description,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> InputSpec:
        return cls(
            name=str(data["name"]),
            low=float(data["low"]),
            high=float(data["high"]),
            unit=str(data["unit"]),
            description=str(data["description"]),
        )


@dataclass(frozen=True)
class SensorLayout:
    """What a controller sees, in order: lidar, compass, goal inputs, [tilt], hazard, [on-board inputs]."""

    name: str
    scenario: str
    lidar_rays: int
    lidar_range_m: float
    lidar_sectors: int | None
    goal_mode: str
    num_targets: int
    inputs: tuple[InputSpec, ...] = field(default_factory=tuple)
    lidar_encoding: str = "range"
    # one left/right beacon pair lit by any unvisited target, instead of a pair per target
    # (then ``num_targets`` is 1: the pairs on the inputs, which is what the wire carries)
    pooled_beacons: bool = False

    @property
    def proximity(self) -> bool:
        """Whether the LIDAR inputs read 1 - d/R (near = high) rather than d/R."""
        return self.lidar_encoding == "proximity"

    def encode_lidar(self, ranges_m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Distances in metres (already within [0, R]) -> the LIDAR inputs, into `out` if given.

        The one place both environments turn metres into inputs, so the encoding cannot differ
        between the indoor and the field scenarios.
        """
        out = np.divide(ranges_m, self.lidar_range_m, out=out)
        if self.proximity:
            np.subtract(1.0, out, out=out)
        return out

    def decode_lidar(self, values: np.ndarray) -> np.ndarray:
        """The LIDAR inputs -> distances in metres (the reactive baselines read metres)."""
        fraction = 1.0 - values if self.proximity else values
        return fraction * self.lidar_range_m

    @property
    def width(self) -> int:
        """Number of inputs, i.e. the observation length and the genome's input count."""
        return len(self.inputs)

    @property
    def lidar_width(self) -> int:
        """How many of the leading inputs are lidar values."""
        return self.lidar_rays if self.lidar_sectors is None else self.lidar_sectors

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(spec.name for spec in self.inputs)

    @property
    def tilt(self) -> bool:
        """Whether the layout has the tilt inputs (derived from the inputs, so old dicts still load)."""
        return TILT_NAMES[0] in self.names

    # The on-board options are derived from the input names too (as ``tilt``): no new dict keys, so
    # every layout dict, bundle and champion saved before them reads and writes exactly as it did.
    @property
    def home_vector(self) -> bool:
        """Whether the layout has the dead-reckoned home vector inputs ``home_dx``, ``home_dy``."""
        return HOME_NAMES[0] in self.names

    @property
    def mission_clock(self) -> bool:
        """Whether the layout has the ``mission_clock`` input (sim time / time limit)."""
        return CLOCK_NAME in self.names

    @property
    def targets_left(self) -> bool:
        """Whether the layout has the ``targets_left`` input (targets still needed / needed)."""
        return LEFT_NAME in self.names

    @property
    def onboard_width(self) -> int:
        """How many of the trailing inputs (after ``hazard``) are on-board inputs."""
        return 2 * self.home_vector + int(self.mission_clock) + int(self.targets_left)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (str, int, float, None, list, dict only) for bundles.

        `lidar_encoding` is written only when it is not the original "range", and `pooled_beacons`
        only when set, so every layout and bundle made before those options reads, and writes,
        exactly as it did.
        """
        data = {
            "name": self.name,
            "scenario": self.scenario,
            "lidar_rays": int(self.lidar_rays),
            "lidar_range_m": float(self.lidar_range_m),
            "lidar_sectors": None if self.lidar_sectors is None else int(self.lidar_sectors),
            "goal_mode": self.goal_mode,
            "num_targets": int(self.num_targets),
            "inputs": [spec.to_dict() for spec in self.inputs],
        }
        if self.lidar_encoding != "range":
            data["lidar_encoding"] = self.lidar_encoding
        if self.pooled_beacons:
            data["pooled_beacons"] = True
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SensorLayout:
        sectors = data.get("lidar_sectors")
        return cls(
            name=str(data["name"]),
            scenario=str(data["scenario"]),
            lidar_rays=int(data["lidar_rays"]),
            lidar_range_m=float(data["lidar_range_m"]),
            lidar_sectors=None if sectors is None else int(sectors),
            goal_mode=str(data["goal_mode"]),
            num_targets=int(data["num_targets"]),
            inputs=tuple(InputSpec.from_dict(item) for item in data["inputs"]),
            lidar_encoding=_checked_encoding(data.get("lidar_encoding", "range")),
            pooled_beacons=data.get("pooled_beacons", False) is True,
        )


def lidar_meaning_differences(a: dict[str, Any], b: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """``{key: (a's, b's)}`` for the LIDAR settings two layout dicts disagree on (range, encoding).

    Two layouts with the same input names can still mean different things by ``sector_00``: a
    fraction of another full scale, or nearness against range. Transfer and the SAC policies both
    ask this one question (and then decide differently what to do about it), so it is asked here.
    A key a dict lacks reads as its default: no range recorded (None), the "range" encoding.
    """
    out: dict[str, tuple[Any, Any]] = {}
    for key, default in (("lidar_range_m", None), ("lidar_encoding", "range")):
        mine, theirs = a.get(key, default), b.get(key, default)
        if mine != theirs:
            out[key] = (mine, theirs)
    return out


def _checked_encoding(encoding: Any) -> str:
    if encoding not in LIDAR_ENCODINGS:
        raise ValueError(f"lidar_encoding must be one of {LIDAR_ENCODINGS}, got {encoding!r}")
    return str(encoding)


def _lidar_inputs(rays: int, sectors: int | None, range_m: float, proximity: bool = False) -> list[InputSpec]:
    unit = f"1 - fraction of {range_m:g} m" if proximity else f"fraction of {range_m:g} m"
    what = "nearness (1 - range / full scale)" if proximity else "range"
    pooled = "nearness of the nearest return (1 - minimum range / full scale)" if proximity else "minimum range"
    if sectors is None:
        step = 360.0 / rays
        return [
            InputSpec(
                f"lidar_{i:03d}",
                0.0,
                1.0,
                unit,
                f"{what} along the ray at {i * step:g} deg counter-clockwise from the heading",
            )
            for i in range(rays)
        ]
    width = 360.0 / sectors
    return [
        InputSpec(
            f"sector_{k:02d}",
            0.0,
            1.0,
            unit,
            f"{pooled} over the sector centred {k * width:g} deg counter-clockwise from the "
            f"heading ({width:g} deg wide)",
        )
        for k in range(sectors)
    ]


def _goal_inputs(goal_mode: str, num_targets: int, pooled: bool = False) -> list[InputSpec]:
    if pooled:
        return [
            InputSpec("beacon_left", 0.0, 1.0, "binary", "1 when any unvisited target is within 5 m and to the left"),
            InputSpec("beacon_right", 0.0, 1.0, "binary", "1 when any unvisited target is within 5 m and to the right"),
        ]
    if goal_mode == "beacons":
        specs = []
        for i in range(num_targets):
            specs.append(
                InputSpec(f"target{i}_left", 0.0, 1.0, "binary",
                          f"1 when unvisited target {i} is within 5 m and to the left")
            )
            specs.append(
                InputSpec(f"target{i}_right", 0.0, 1.0, "binary",
                          f"1 when unvisited target {i} is within 5 m and to the right")
            )
        return specs
    return [
        InputSpec("goal_dx", -1.0, 1.0, "fraction of 10 m",
                  "forward component of the vector to the next goal (saturates at 10 m)"),
        InputSpec("goal_dy", -1.0, 1.0, "fraction of 10 m",
                  "leftward component of the vector to the next goal (saturates at 10 m)"),
    ]


def _tilt_inputs() -> list[InputSpec]:
    full = f"fraction of {TILT_FULL_SCALE_DEG:g} deg"
    return [
        InputSpec(TILT_NAMES[0], -1.0, 1.0, full,
                  "slope along the heading (positive: nose up, climbing), saturates at +-1"),
        InputSpec(TILT_NAMES[1], -1.0, 1.0, full,
                  "slope across the heading (positive: left side up), saturates at +-1"),
    ]


def _onboard_inputs(home_vector: bool, mission_clock: bool, targets_left: bool) -> list[InputSpec]:
    """The on-board inputs, in their fixed order after ``hazard``; the descriptions document the
    model (docs/contracts.md, "On-board inputs", gives the same in more words)."""
    specs: list[InputSpec] = []
    full = f"fraction of {HOME_VECTOR_SCALE_M:g} m"
    drift = ("dead reckoning from the measured motion each control step, with a per-episode odometer "
             f"scale error (sd {100 * ODOMETRY_SCALE_SD:g} %) and heading drift (sd {ODOMETRY_DRIFT_SD_DEG_S:g} "
             "deg/s) drawn from the episode seed")
    if home_vector:
        specs.append(InputSpec(HOME_NAMES[0], -1.0, 1.0, full,
                               f"forward component of the vector to the start (saturates at "
                               f"{HOME_VECTOR_SCALE_M:g} m; {drift})"))
        specs.append(InputSpec(HOME_NAMES[1], -1.0, 1.0, full,
                               f"leftward component of the vector to the start (saturates at "
                               f"{HOME_VECTOR_SCALE_M:g} m; {drift})"))
    if mission_clock:
        specs.append(InputSpec(CLOCK_NAME, 0.0, 1.0, "fraction of the time limit",
                               "mission clock: simulated time since the start over the episode's time limit"))
    if targets_left:
        specs.append(InputSpec(LEFT_NAME, 0.0, 1.0, "fraction of the targets needed",
                               "targets still to visit before the return pays, over that number "
                               "(all targets; rescue: 3 of 4 survivors); 0 = go home"))
    return specs


def default_lidar_range_m(scenario: str) -> float:
    """The LIDAR's full scale when a layout names none: the indoor rooms are smaller than its 20 m reach."""
    entry = SCENARIOS.get(scenario)
    return entry.lidar_range_m if entry is not None else OUTDOOR_RANGE_M


def make_layout(
    scenario: str = "indoor",
    lidar_sectors: int | None = 16,
    goal_mode: str = "beacons",
    lidar_rays: int = LIDAR_RAYS,
    num_targets: int | None = None,
    tilt: bool | None = None,
    lidar_range_m: float | None = None,
    lidar_encoding: str = "range",
    pooled_beacons: bool = False,
    home_vector: bool = False,
    mission_clock: bool = False,
    targets_left: bool = False,
) -> SensorLayout:
    """Build the layout for a scenario; ``lidar_sectors=None`` keeps all rays.

    ``num_targets`` defaults to the scenario's beacon count (5 indoor, 4 rescue survivors,
    5 inspection checkpoints); ``tilt`` defaults to on for rescue and inspection, off indoors,
    and adds ``tilt_pitch``, ``tilt_roll`` just before ``hazard`` (the last sensor input: only the
    opt-in on-board inputs below follow it). A
    controller transfers between scenarios only when the layouts match input for input: use
    ``goal_mode="vector"`` (two inputs whatever the target count) and the same ``tilt`` and
    ``lidar_sectors`` everywhere (indoor with ``tilt=True`` reads zeros there).

    ``lidar_range_m`` (default: the scenario's, 10 m indoors, 20 m outside) is where the ranges are
    clipped and what they are a fraction of. A shorter range spends the input's [0, 1] on the metres
    that matter for avoidance (at 20 m an obstacle 1.2 m ahead reads 0.06); the layout's name says
    so, and a controller only runs with the range it was evolved for.

    ``lidar_encoding="proximity"`` feeds 1 - d/R instead of d/R. Why: with d/R every sector reads
    1 in the open, so a weight from a sector is also a constant bias there, and evolution must
    change it together with the output's bias; with proximity a weight does nothing until an
    obstacle comes within R, so "turn away when something is near" is one weight on its own.

    ``pooled_beacons=True`` (beacons only) gives one pair, ``beacon_left``/``beacon_right``, lit by
    any unvisited target. Why: to a controller without memory every unvisited target is alike, so
    a pair per target only multiplies the weights to find; with one pair "steer to a lit beacon"
    is two weights, and every target found rewards the same two. ``num_targets`` is then 1 (the
    pairs on the inputs and on the wire), whatever the world holds.

    The on-board options add inputs after ``hazard`` (in this order), each what the rover's own
    computer knows on a real board. Why: the heuristics read their own odometry and memory beside
    the observation; without these a network cannot know where the start is once the targets are
    done, nor how much time or how many targets are left.

    * ``home_vector``: ``home_dx``, ``home_dy``, the start in the rover's frame from dead reckoning
      (``sim.sensors.DeadReckoning``: the measured motion integrated each control step, with a
      per-episode scale error and heading drift drawn from the episode seed), scaled and saturated
      as the goal vector (10 m);
    * ``mission_clock``: simulated time over the episode's time limit, in [0, 1];
    * ``targets_left``: the targets still needed before the return pays over that number (all of
      them; in rescue 3 of the 4 survivors), in [0, 1]; 0 means "go home".
    """
    if num_targets is None:
        num_targets = SCENARIOS[scenario].targets if scenario in SCENARIOS else FALLBACK_TARGETS
    if tilt is None:
        tilt = scenario in SCENARIOS and SCENARIOS[scenario].tilt
    if goal_mode not in GOAL_MODES:
        raise ValueError(f"goal_mode must be one of {GOAL_MODES}, got {goal_mode!r}")
    if pooled_beacons:
        if goal_mode != "beacons":
            raise ValueError(f"pooled_beacons pools beacon pairs: it needs goal_mode 'beacons', not {goal_mode!r}")
        num_targets = 1
    if lidar_sectors is not None and not 1 <= lidar_sectors <= lidar_rays:
        raise ValueError(f"lidar_sectors must be in [1, {lidar_rays}] or None, got {lidar_sectors}")
    default_range = default_lidar_range_m(scenario)
    range_m = default_range if lidar_range_m is None else float(lidar_range_m)
    if not (math.isfinite(range_m) and range_m > 0.0):
        raise ValueError(f"lidar_range_m must be a positive number of metres, got {lidar_range_m!r}")
    lidar_encoding = _checked_encoding(lidar_encoding)
    inputs: list[InputSpec] = _lidar_inputs(lidar_rays, lidar_sectors, range_m, lidar_encoding == "proximity")
    inputs.append(InputSpec("heading_sin", -1.0, 1.0, "", "sine of the heading (compass)"))
    inputs.append(InputSpec("heading_cos", -1.0, 1.0, "", "cosine of the heading (compass)"))
    inputs.extend(_goal_inputs(goal_mode, num_targets, pooled_beacons))
    if tilt:
        inputs.extend(_tilt_inputs())
    inputs.append(InputSpec("hazard", 0.0, 1.0, "level", "heat/gas level at the rover's position"))
    inputs.extend(_onboard_inputs(home_vector, mission_clock, targets_left))
    onboard_tag = ("-home" if home_vector else "") + ("-clock" if mission_clock else "") + ("-left" if targets_left else "")
    lidar_tag = f"r{lidar_rays}" if lidar_sectors is None else f"s{lidar_sectors}"
    if range_m != default_range:
        lidar_tag += f"-{range_m:g}m"
    if lidar_encoding == "proximity":
        lidar_tag += "-prox"
    return SensorLayout(
        name=f"{scenario}-{lidar_tag}-{goal_mode}" + ("-pooled" if pooled_beacons else "") + ("-tilt" if tilt else "")
        + onboard_tag,
        scenario=scenario,
        lidar_rays=lidar_rays,
        lidar_range_m=range_m,
        lidar_sectors=lidar_sectors,
        goal_mode=goal_mode,
        num_targets=num_targets,
        inputs=tuple(inputs),
        lidar_encoding=lidar_encoding,
        pooled_beacons=bool(pooled_beacons),
    )


def per_target_twin(layout: SensorLayout) -> SensorLayout:
    """The same layout with a beacon pair per target: what the heuristics read beside a pooled champion.

    Why: the reactive heuristics track each target by its own pair (lit, lost, inferred visited),
    which a pooled pair cannot tell apart; given the per-target pairs they see strictly more than
    the pooled network does, so the comparison errs in the heuristic's favour. A layout without
    pooling is its own twin.
    """
    if not layout.pooled_beacons:
        return layout
    return make_layout(layout.scenario, lidar_sectors=layout.lidar_sectors, goal_mode=layout.goal_mode,
                       lidar_rays=layout.lidar_rays, tilt=layout.tilt, lidar_range_m=layout.lidar_range_m,
                       lidar_encoding=layout.lidar_encoding, home_vector=layout.home_vector,
                       mission_clock=layout.mission_clock, targets_left=layout.targets_left)


def coerce_layout(layout: SensorLayout | dict[str, Any] | None, scenario: str = "indoor") -> SensorLayout:
    """Accept the three forms the env constructor takes: layout, its dict, or None (default)."""
    if layout is None:
        return make_layout(scenario)
    if isinstance(layout, SensorLayout):
        return layout
    return SensorLayout.from_dict(layout)
