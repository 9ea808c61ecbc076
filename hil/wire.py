"""What travels on the wire, derived once from the sensor layout, and its exact quantisation.

Both buses, the firmware (through the rendered `fw_layout.h`) and the in-process reference take
their numbers from here, so a SITL episode and the in-process episode that models the bus can be
compared bit for bit. Every conversion is written so that C and Python compute the same IEEE
doubles: products with powers of two, `floor(x + 0.5)` rounding, and one correctly rounded
division by an exactly representable constant (IEEE guarantees the same result in both languages).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.layout import CLOCK_NAME, HOME_NAMES, LEFT_NAME, LIDAR_ENCODINGS, TILT_FULL_SCALE_DEG, TILT_NAMES

# Fixed-point scales of the CAN wire: powers of two so that raw * scale is exact.
UNIT_SCALE = 16384  # heading sin/cos, goal and home vectors, command (v, omega): int16, 2**-14 per LSB
HAZARD_SCALE = 32768  # hazard, mission clock, targets left in [0, 1]: uint16, 2**-15 per LSB
# MAVLink ATTITUDE.pitch/roll are radians: a tilt input is the angle over this double (30 deg),
# rendered into fw_layout.h as a hex float so the firmware divides by the very same value.
TILT_FULL_SCALE_RAD = math.radians(TILT_FULL_SCALE_DEG)

# Lockstep frame modes reported by the firmware with each command (fw_core.h, FW_MODE_*).
MODE_FRESH, MODE_HOLD, MODE_FAILSAFE, MODE_BOOT = 0, 1, 2, 3
MODE_NAMES = {MODE_FRESH: "FRESH", MODE_HOLD: "HOLD", MODE_FAILSAFE: "FAILSAFE", MODE_BOOT: "BOOT"}
# Firmware states reported in the status/heartbeat.
STATE_BOOT, STATE_OK, STATE_FAILSAFE = 0, 1, 2

MAVLINK_LIDAR_SLOTS = 72  # OBSTACLE_DISTANCE.distances[72]
MAX_BEACON_TARGETS_MAVLINK = 15  # NAMED_VALUE_INT "BEACONS": left bits 0..14, right bits 16..30
MAX_BEACON_TARGETS_CAN = 24  # BEACONS frame: two 24-bit fields


class WireError(ValueError):
    """A layout the SITL wire cannot carry (the CLI reports it as a usage error, not a traceback)."""


@dataclass(frozen=True)
class Part:
    """One sensor message of a complete set: which inputs it carries."""

    name: str
    # "lidar" | "compass" | "beacons" | "goal_vector" | "tilt" | "hazard" | "home_vector" | "mission_clock"
    # | "targets_left" (mavlink: "goal_dx"/"goal_dy" and "home_dx"/"home_dy" instead of the vectors)
    kind: str
    first: int  # index of the first input it fills
    count: int  # number of inputs it fills
    chunk: int = 0  # lidar chunk index
    # A second input range filled by the same message. MAVLink's ATTITUDE carries the heading and
    # the tilt, which are not contiguous in the layout; one message stays one part so that a
    # duplicated or stale ATTITUDE counts once, as every other message does.
    first2: int = 0
    count2: int = 0


@dataclass(frozen=True)
class WireLayout:
    """The sensor layout seen as wire messages. Built from `SensorLayout.to_dict()`."""

    name: str
    n_lidar: int
    lidar_range_m: float
    goal_mode: str
    num_targets: int
    width: int
    input_names: tuple[str, ...]
    fd: bool = False
    parts_can: tuple[Part, ...] = field(default=())
    parts_mavlink: tuple[Part, ...] = field(default=())
    # the layout's lidar_encoding is "proximity": inputs are 1 - d/R. The wire still carries the
    # distance, a physical quantity the LIDAR reports; only the firmware's last step differs.
    lidar_proximity: bool = False
    # the layout has tilt_pitch, tilt_roll just before hazard (the field scenarios' default)
    tilt: bool = False
    # the on-board inputs after hazard (sim.layout.make_layout's home_vector, mission_clock,
    # targets_left): computed on the rover side, carried as sensor messages of their own
    home_vector: bool = False
    mission_clock: bool = False
    targets_left: bool = False

    @property
    def lidar_range_mm(self) -> int:
        return int(round(self.lidar_range_m * 1000.0))

    @property
    def lidar_range_cm(self) -> int:
        return int(round(self.lidar_range_m * 100.0))

    @property
    def lidar_per_can_frame(self) -> int:
        """Ranges per LIDAR frame: a sequence byte and a CRC byte frame the uint16 ranges."""
        return 31 if self.fd else 3

    @property
    def compass_index(self) -> int:
        return self.n_lidar

    @property
    def goal_index(self) -> int:
        return self.n_lidar + 2

    @property
    def onboard_width(self) -> int:
        """How many inputs follow hazard (the on-board inputs)."""
        return 2 * self.home_vector + int(self.mission_clock) + int(self.targets_left)

    @property
    def tilt_index(self) -> int:
        """First of the two tilt inputs (meaningful only when `tilt`): just before hazard."""
        return self.hazard_index - 2

    @property
    def hazard_index(self) -> int:
        return self.width - 1 - self.onboard_width

    @property
    def home_index(self) -> int:
        """First of home_dx, home_dy (meaningful only when `home_vector`): just after hazard."""
        return self.hazard_index + 1

    @property
    def clock_index(self) -> int:
        """The mission_clock input (meaningful only when `mission_clock`)."""
        return self.hazard_index + 1 + 2 * self.home_vector

    @property
    def left_index(self) -> int:
        """The targets_left input (meaningful only when `targets_left`): the last one."""
        return self.clock_index + int(self.mission_clock)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "n_lidar": self.n_lidar,
            "lidar_range_m": self.lidar_range_m,
            "lidar_range_mm": self.lidar_range_mm,
            "goal_mode": self.goal_mode,
            "num_targets": self.num_targets,
            "width": self.width,
            "fd": self.fd,
            "can_parts": len(self.parts_can),
            "mavlink_parts": len(self.parts_mavlink),
            **({"lidar_encoding": "proximity"} if self.lidar_proximity else {}),
            **({"tilt": True} if self.tilt else {}),
            **({"home_vector": True} if self.home_vector else {}),
            **({"mission_clock": True} if self.mission_clock else {}),
            **({"targets_left": True} if self.targets_left else {}),
        }


def wire_layout(layout: dict, fd: bool = False) -> WireLayout:
    """Derive the wire description from a layout dict; checks it against the contract's input order."""
    rays = int(layout.get("lidar_rays", 720))
    sectors = layout.get("lidar_sectors")
    n_lidar = int(sectors) if sectors else rays
    goal_mode = str(layout.get("goal_mode", "beacons"))
    num_targets = int(layout.get("num_targets", 0))
    names = tuple(str(i["name"] if isinstance(i, dict) else i[0]) for i in layout.get("inputs", ()))
    # derived from the names, as SensorLayout.tilt is, so every layout dict ever saved reads the same
    tilt = TILT_NAMES[0] in names
    home, clock, left = HOME_NAMES[0] in names, CLOCK_NAME in names, LEFT_NAME in names
    onboard = (HOME_NAMES if home else ()) + ((CLOCK_NAME,) if clock else ()) + ((LEFT_NAME,) if left else ())
    goal_width = 2 * num_targets if goal_mode == "beacons" else 2
    base = n_lidar + 2 + goal_width + (2 if tilt else 0) + 1  # up to hazard
    width = base + len(onboard)
    if names and len(names) != width:
        raise WireError(
            f"layout has {len(names)} inputs, the wire expects {width} "
            f"(lidar+compass+goal{'+tilt' if tilt else ''}+hazard{'+on-board' if onboard else ''})"
        )
    if names and (names[n_lidar] != "heading_sin" or names[base - 1] != "hazard"):
        raise WireError(f"layout input order differs from the contract: {names[n_lidar]!r} .. {names[base - 1]!r}")
    if tilt and names[base - 3 : base - 1] != TILT_NAMES:
        raise WireError(
            f"layout input order differs from the contract: tilt inputs must come just before hazard, "
            f"found {names[base - 3 : base - 1]!r}"
        )
    if names and names[base:] != onboard:
        raise WireError(
            f"layout input order differs from the contract: after hazard come {', '.join(onboard) or 'no inputs'}, "
            f"found {', '.join(names[base:])}"
        )
    if goal_mode == "beacons" and num_targets > MAX_BEACON_TARGETS_CAN:
        raise WireError(f"the CAN BEACONS frame carries at most {MAX_BEACON_TARGETS_CAN} targets")
    tilt_index = base - 3
    per = 31 if fd else 3
    parts_can: list[Part] = []
    for k in range(math.ceil(n_lidar / per)):
        first = k * per
        parts_can.append(Part(f"LIDAR_{k}", "lidar", first, min(per, n_lidar - first), k))
    parts_can.append(Part("COMPASS", "compass", n_lidar, 2))
    if goal_mode == "beacons":
        if num_targets:
            parts_can.append(Part("BEACONS", "beacons", n_lidar + 2, goal_width))
    else:
        parts_can.append(Part("GOAL_VECTOR", "goal_vector", n_lidar + 2, 2))
    if tilt:
        parts_can.append(Part("TILT", "tilt", tilt_index, 2))
    parts_can.append(Part("HAZARD", "hazard", base - 1, 1))
    # the on-board inputs: one frame (CAN) / message per option (MAVLink NAMED_VALUE_FLOAT, whose
    # name is the part's), after HAZARD, so every layout without them keeps its parts and indices
    k = base
    onboard_can: list[Part] = []
    onboard_mav: list[Part] = []
    if home:
        onboard_can.append(Part("HOME_VECTOR", "home_vector", k, 2))
        onboard_mav += [Part("HOME_DX", "home_dx", k, 1), Part("HOME_DY", "home_dy", k + 1, 1)]
        k += 2
    if clock:
        onboard_can.append(Part("MISSION_CLOCK", "mission_clock", k, 1))
        onboard_mav.append(Part("MSN_CLOCK", "mission_clock", k, 1))
        k += 1
    if left:
        onboard_can.append(Part("TARGETS_LEFT", "targets_left", k, 1))
        onboard_mav.append(Part("TGT_LEFT", "targets_left", k, 1))
    parts_can += onboard_can
    parts_mav: list[Part] = []
    for k in range(math.ceil(n_lidar / MAVLINK_LIDAR_SLOTS)):
        first = k * MAVLINK_LIDAR_SLOTS
        parts_mav.append(
            Part(f"OBSTACLE_DISTANCE_{k}", "lidar", first, min(MAVLINK_LIDAR_SLOTS, n_lidar - first), k)
        )
    if tilt:  # ATTITUDE.pitch/roll: the same message as the heading, hence the same part
        parts_mav.append(Part("ATTITUDE", "compass", n_lidar, 2, first2=tilt_index, count2=2))
    else:
        parts_mav.append(Part("ATTITUDE", "compass", n_lidar, 2))
    if goal_mode == "beacons":
        if num_targets:
            parts_mav.append(Part("BEACONS", "beacons", n_lidar + 2, goal_width))
    else:
        parts_mav.append(Part("GOAL_DX", "goal_dx", n_lidar + 2, 1))
        parts_mav.append(Part("GOAL_DY", "goal_dy", n_lidar + 3, 1))
    parts_mav.append(Part("HAZARD", "hazard", base - 1, 1))
    parts_mav += onboard_mav
    return WireLayout(
        name=str(layout.get("name", "layout")),
        n_lidar=n_lidar,
        lidar_range_m=float(layout.get("lidar_range_m", 10.0)),
        goal_mode=goal_mode,
        num_targets=num_targets,
        width=width,
        input_names=names,
        fd=fd,
        parts_can=tuple(parts_can),
        parts_mavlink=tuple(parts_mav),
        lidar_proximity=_proximity(layout),
        tilt=tilt,
        home_vector=home,
        mission_clock=clock,
        targets_left=left,
    )


def require_bus(wl: WireLayout, bus: str) -> None:
    """Refuse, before anything is built, a layout that `bus` cannot carry."""
    if bus not in ("can", "mavlink"):
        raise WireError(f"unknown bus {bus!r}")
    if bus == "mavlink" and wl.goal_mode == "beacons" and wl.num_targets > MAX_BEACON_TARGETS_MAVLINK:
        raise WireError(f"MAVLink BEACONS carries at most {MAX_BEACON_TARGETS_MAVLINK} targets")


def _proximity(layout: dict) -> bool:
    encoding = layout.get("lidar_encoding", "range")
    if encoding not in LIDAR_ENCODINGS:
        raise WireError(f"layout lidar_encoding {encoding!r} is not one of {LIDAR_ENCODINGS}")
    return encoding == "proximity"


# --- exact quantisation (mirrored in firmware_templates/firmware/fw_quant.h) -------------------------


def _finite_or_zero(x: float) -> float:
    """NaN and infinities never reach the wire: NaN becomes 0, infinities saturate (same in C)."""
    if math.isnan(x):
        return 0.0
    return x


def q_round(x: float, scale: float, lo: int, hi: int) -> int:
    """`floor(x*scale + 0.5)` clamped to [lo, hi]; identical to `fw_q_round` in C."""
    x = _finite_or_zero(float(x))
    y = math.floor(x * scale + 0.5) if math.isfinite(x * scale + 0.5) else (hi if x > 0 else lo)
    return int(min(max(y, lo), hi))


def _range_fraction(x: float, wl: WireLayout) -> float:
    """An input as the fraction of full scale the LIDAR measured (what the wire's distance encodes)."""
    x = float(x)
    if math.isnan(x):
        return 0.0  # a NaN reading goes out as an obstacle at 0 m, whichever the encoding
    return 1.0 - x if wl.lidar_proximity else x


def _input(fraction: float, wl: WireLayout) -> float:
    """The firmware's last step: the distance's fraction of full scale -> the input (fw_lidar_input)."""
    return 1.0 - fraction if wl.lidar_proximity else fraction


def lidar_to_mm(x: float, wl: WireLayout) -> int:
    return q_round(_range_fraction(x, wl), float(wl.lidar_range_mm), 0, wl.lidar_range_mm)


def mm_to_lidar(mm: int, wl: WireLayout) -> float:
    return _input(float(mm) / float(wl.lidar_range_mm), wl)


def unit_to_raw(x: float) -> int:
    return q_round(x, float(UNIT_SCALE), -UNIT_SCALE, UNIT_SCALE)


def raw_to_unit(raw: int) -> float:
    return float(raw) / float(UNIT_SCALE)


def hazard_to_raw(x: float) -> int:
    return q_round(x, float(HAZARD_SCALE), 0, HAZARD_SCALE)


def raw_to_hazard(raw: int) -> float:
    return float(raw) / float(HAZARD_SCALE)


# The mission clock and targets left are fractions in [0, 1] as the hazard is: the same uint16.
fraction_to_raw = hazard_to_raw
raw_to_fraction = raw_to_hazard


def beacon_bit(x: float) -> int:
    return 1 if float(x) >= 0.5 else 0


def clip_command(x: float) -> float:
    """The firmware's command clamp: NaN -> 0, then [-1, 1]. Same as `fw_clip_unit` in C."""
    x = float(x)
    if math.isnan(x):
        return 0.0
    return min(max(x, -1.0), 1.0)


def quantise_command(out: list[float] | tuple[float, ...]) -> tuple[int, int]:
    """Network outputs -> the CAN command's raw (v, omega)."""
    return unit_to_raw(clip_command(out[0])), unit_to_raw(clip_command(out[1]))


# MAVLink carries floats: float32 rounding is the quantisation.
def f32(x: float) -> float:
    return float(np.float32(x))


def lidar_to_cm(x: float, wl: WireLayout) -> int:
    """OBSTACLE_DISTANCE in cm; a full-range reading is sent as max_distance + 1 ("no obstacle")."""
    x = _range_fraction(x, wl)
    if x >= 1.0:
        return wl.lidar_range_cm + 1
    return q_round(x, float(wl.lidar_range_cm), 0, wl.lidar_range_cm)


def cm_to_lidar(cm: int, wl: WireLayout) -> float:
    if cm > wl.lidar_range_cm:
        return _input(1.0, wl)
    return _input(float(cm) / float(wl.lidar_range_cm), wl)


@dataclass(frozen=True)
class MavScales:
    """Physical scales of SET_POSITION_TARGET_LOCAL_NED: normalised (v, omega) * max -> m/s, rad/s."""

    v_max_mps: float = 1.0
    omega_max_rps: float = 1.0


def mav_command(out: list[float] | tuple[float, ...], scales: MavScales) -> tuple[float, float]:
    """Network outputs -> (vx m/s, yaw_rate rad/s) as float32 values. NED yaw rate is clockwise-positive."""
    v = clip_command(out[0])
    w = clip_command(out[1])
    return f32(v * scales.v_max_mps), f32(-(w * scales.omega_max_rps))


def mav_action(vx: float, yaw_rate: float, scales: MavScales) -> tuple[float, float]:
    """What the rover side makes of a received SET_POSITION_TARGET_LOCAL_NED."""
    return float(vx) / scales.v_max_mps, -(float(yaw_rate) / scales.omega_max_rps)


def heading_to_yaw(s: float, c: float) -> float:
    """ATTITUDE.yaw (float32 radians) from the sin/cos the simulator gives."""
    return f32(math.atan2(float(s), float(c)))


def tilt_to_rad(x: float) -> float:
    """ATTITUDE.pitch/roll (float32 radians) from a tilt input.

    The input is clamped first (NaN -> 0, [-1, 1], as the firmware will read it anyway), so the
    angle on the wire is always a finite float32 within +-30 deg.
    """
    return f32(clip_command(x) * TILT_FULL_SCALE_RAD)


def rad_to_tilt(rad: float) -> float:
    """The firmware's tilt input from ATTITUDE.pitch/roll: one division by the rendered double,
    then `fw_clip_unit`. The clamp matters: float32(30 deg in rad) exceeds the double, so a full
    slope would read 1 + 3e-8, and another sender may report a slope steeper than 30 deg."""
    return clip_command(float(rad) / TILT_FULL_SCALE_RAD)
