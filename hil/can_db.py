"""The CAN wire: a DBC rendered from the sensor layout, and the Python side's encode/decode through it.

The DBC is the single description of the wire. The firmware's pack/unpack C is generated from the
same file by `cantools generate_c_source` (see `hil/build.py`), and this module encodes and decodes
with cantools, so the two sides cannot disagree about bit positions. The values are carried raw
(scale 1 or a power of two); the exact conversions live in `hil/wire.py` and `fw_quant.h`.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import cantools

from codegen.templating import environment
from hil import wire
from hil.wire import Part, WireLayout

# 11-bit identifiers. Commands from the firmware win arbitration over sensor traffic.
IDS = {
    "COMMAND": 0x080,
    "STATUS": 0x090,
    "COUNTERS": 0x091,
    "SIM_SYNC": 0x100,
    "COMPASS": 0x120,
    "BEACONS": 0x121,
    "GOAL_VECTOR": 0x122,
    "HAZARD": 0x123,
    "TILT": 0x124,  # only in layouts with the tilt inputs
    # only in layouts with the on-board inputs (sim.layout.make_layout home_vector, mission_clock, targets_left)
    "HOME_VECTOR": 0x125,
    "MISSION_CLOCK": 0x126,
    "TARGETS_LEFT": 0x127,
    "LIDAR_BASE": 0x200,
}


def _crc8_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        crc = b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(can_id: int, data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init/xorout 0xFF) over the id's two bytes and `data`.

    Including the id makes a frame that arrives under the wrong id fail, as AUTOSAR E2E does with
    its data id. Mirrors `fw_crc8` in C (bitwise there, table-driven here: same function).
    """
    crc = _CRC8[0xFF ^ (can_id & 0xFF)]
    crc = _CRC8[crc ^ ((can_id >> 8) & 0x07)]
    for b in data:
        crc = _CRC8[crc ^ b]
    return crc ^ 0xFF


def render_dbc(wl: WireLayout, version: str = "0.1.0") -> str:
    """Render `rover_can.dbc.j2` for this layout (StrictUndefined: a missing value is an error)."""
    env = environment("firmware", trim_blocks=False)
    return env.get_template("rover_can.dbc.j2").render(
        version=version,
        ids=IDS,
        lidar_parts=[p for p in wl.parts_can if p.kind == "lidar"],
        lidar_dlc=64 if wl.fd else 8,
        range_mm=wl.lidar_range_mm,
        goal_mode=wl.goal_mode,
        num_targets=wl.num_targets,
        n_lidar=wl.n_lidar,
        layout_name=wl.name,
        fd=wl.fd,
        tilt=wl.tilt,
        home_vector=wl.home_vector,
        mission_clock=wl.mission_clock,
        targets_left=wl.targets_left,
    )


class Malformed(Exception):
    """A frame the firmware would count as malformed and drop (bad DLC, bad CRC, unknown id)."""


@dataclass
class SensorFrame:
    """A decoded sensor frame: the part it fills, its sequence byte and the decoded input values."""

    part_index: int
    seq: int
    values: list[float]


class CanWire:
    """Encode observations to frames and decode frames back, exactly as the firmware does."""

    def __init__(self, wl: WireLayout, dbc_text: str | None = None) -> None:
        self.wl = wl
        self.dbc_text = dbc_text if dbc_text is not None else render_dbc(wl)
        self.db = cantools.database.load_string(self.dbc_text, database_format="dbc")
        self.part_by_id: dict[int, int] = {}
        for i, part in enumerate(wl.parts_can):
            self.part_by_id[self.frame_id(part)] = i
        self.sync_id = IDS["SIM_SYNC"]
        self.dlc = {m.frame_id: m.length for m in self.db.messages}

    @staticmethod
    def frame_id(part: Part) -> int:
        return IDS["LIDAR_BASE"] + part.chunk if part.kind == "lidar" else IDS[part.name]

    def _encode(self, name_or_id: int | str, raw: dict[str, int]) -> tuple[int, bytes]:
        msg = (
            self.db.get_message_by_name(name_or_id)
            if isinstance(name_or_id, str)
            else self.db.get_message_by_frame_id(name_or_id)
        )
        raw = dict(raw)
        raw["CRC"] = 0
        data = bytearray(msg.encode(raw, scaling=False))
        data[-1] = crc8(msg.frame_id, data[:-1])
        return msg.frame_id, bytes(data)

    def message(self, can_id: int, data: bytes) -> can.Message:
        return can.Message(
            arbitration_id=can_id,
            data=data,
            is_extended_id=False,
            is_fd=len(data) > 8,
            bitrate_switch=len(data) > 8,
        )

    # -- simulator -> firmware -------------------------------------------------------------------
    def encode_sensors(self, obs, frame: int) -> list[tuple[int, bytes]]:
        """The sensor frames of one exchange (without SIM_SYNC), in part order."""
        wl = self.wl
        seq = frame & 0xFF
        out: list[tuple[int, bytes]] = []
        for part in wl.parts_can:
            raw: dict[str, int] = {"SEQ": seq}
            if part.kind == "lidar":
                for r in range(part.count):
                    raw[f"R{r}"] = wire.lidar_to_mm(obs[part.first + r], wl)
            elif part.kind == "compass":
                raw["HEADING_SIN"] = wire.unit_to_raw(obs[part.first])
                raw["HEADING_COS"] = wire.unit_to_raw(obs[part.first + 1])
            elif part.kind == "beacons":
                left = right = 0
                for t in range(wl.num_targets):
                    left |= wire.beacon_bit(obs[part.first + 2 * t]) << t
                    right |= wire.beacon_bit(obs[part.first + 2 * t + 1]) << t
                raw["LEFT"], raw["RIGHT"] = left, right
            elif part.kind == "goal_vector":
                raw["GOAL_DX"] = wire.unit_to_raw(obs[part.first])
                raw["GOAL_DY"] = wire.unit_to_raw(obs[part.first + 1])
            elif part.kind == "tilt":
                raw["TILT_PITCH"] = wire.unit_to_raw(obs[part.first])
                raw["TILT_ROLL"] = wire.unit_to_raw(obs[part.first + 1])
            elif part.kind == "hazard":
                raw["HAZARD"] = wire.hazard_to_raw(obs[part.first])
            elif part.kind == "home_vector":
                raw["HOME_DX"] = wire.unit_to_raw(obs[part.first])
                raw["HOME_DY"] = wire.unit_to_raw(obs[part.first + 1])
            elif part.kind == "mission_clock":
                raw["MISSION_CLOCK"] = wire.fraction_to_raw(obs[part.first])
            elif part.kind == "targets_left":
                raw["TARGETS_LEFT"] = wire.fraction_to_raw(obs[part.first])
            out.append(self._encode(self.frame_id(part), raw))
        return out

    def encode_sync(self, frame: int, sim_time_ms: int) -> tuple[int, bytes]:
        return self._encode("SIM_SYNC", {"FRAME": frame & 0xFFFFFFFF, "SIM_TIME_MS": sim_time_ms & 0xFFFFFF})

    def check(self, can_id: int, data: bytes) -> None:
        """The firmware's first line of defence: known id, exact DLC, CRC."""
        if can_id not in self.dlc:
            raise Malformed(f"unknown id 0x{can_id:03x}")
        if len(data) != self.dlc[can_id]:
            raise Malformed(f"id 0x{can_id:03x}: length {len(data)} != {self.dlc[can_id]}")
        if crc8(can_id, data[:-1]) != data[-1]:
            raise Malformed(f"id 0x{can_id:03x}: bad CRC")

    def decode_sensor(self, can_id: int, data: bytes) -> SensorFrame:
        """Decode a sensor frame to input values exactly as `link_can.c` does; raises Malformed."""
        self.check(can_id, data)
        if can_id not in self.part_by_id:
            raise Malformed(f"id 0x{can_id:03x} is not a sensor frame")
        i = self.part_by_id[can_id]
        part = self.wl.parts_can[i]
        raw = self.db.decode_message(can_id, data, scaling=False, decode_choices=False)
        wl = self.wl
        if part.kind == "lidar":
            vals = [
                wire.mm_to_lidar(min(int(raw[f"R{r}"]), wl.lidar_range_mm), wl) for r in range(part.count)
            ]
        elif part.kind == "compass":
            vals = [wire.raw_to_unit(int(raw["HEADING_SIN"])), wire.raw_to_unit(int(raw["HEADING_COS"]))]
        elif part.kind == "beacons":
            vals = []
            for t in range(wl.num_targets):
                vals += [float((int(raw["LEFT"]) >> t) & 1), float((int(raw["RIGHT"]) >> t) & 1)]
        elif part.kind == "goal_vector":
            vals = [wire.raw_to_unit(int(raw["GOAL_DX"])), wire.raw_to_unit(int(raw["GOAL_DY"]))]
        elif part.kind == "tilt":
            vals = [wire.raw_to_unit(int(raw["TILT_PITCH"])), wire.raw_to_unit(int(raw["TILT_ROLL"]))]
        elif part.kind == "home_vector":
            vals = [wire.raw_to_unit(int(raw["HOME_DX"])), wire.raw_to_unit(int(raw["HOME_DY"]))]
        elif part.kind == "mission_clock":
            vals = [wire.raw_to_fraction(min(int(raw["MISSION_CLOCK"]), wire.HAZARD_SCALE))]
        elif part.kind == "targets_left":
            vals = [wire.raw_to_fraction(min(int(raw["TARGETS_LEFT"]), wire.HAZARD_SCALE))]
        else:
            vals = [wire.raw_to_hazard(min(int(raw["HAZARD"]), wire.HAZARD_SCALE))]
        return SensorFrame(i, int(raw["SEQ"]), vals)

    def decode_sync(self, data: bytes) -> tuple[int, int]:
        self.check(self.sync_id, data)
        raw = self.db.decode_message(self.sync_id, data, scaling=False)
        return int(raw["FRAME"]), int(raw["SIM_TIME_MS"])

    # -- firmware -> simulator -------------------------------------------------------------------
    def decode_reply(self, can_id: int, data: bytes) -> tuple[str, dict[str, int]]:
        self.check(can_id, data)
        msg = self.db.get_message_by_frame_id(can_id)
        return msg.name, {k: int(v) for k, v in msg.decode(data, scaling=False, decode_choices=False).items()}

    def quantised_inputs(self, obs) -> list[float]:
        """The inputs the firmware assembles from one intact exchange (decode(encode(obs)))."""
        vals = [0.0] * self.wl.width
        for can_id, data in self.encode_sensors(obs, 0):
            f = self.decode_sensor(can_id, data)
            part = self.wl.parts_can[f.part_index]
            vals[part.first : part.first + part.count] = f.values
        return vals


def quantise_observation_can(obs, wl: WireLayout) -> list[float]:
    """Closed-form equivalent of `CanWire.quantised_inputs`, for the in-process reference episode."""
    out = [0.0] * wl.width
    for i in range(wl.n_lidar):
        out[i] = wire.mm_to_lidar(wire.lidar_to_mm(obs[i], wl), wl)
    c = wl.compass_index
    out[c] = wire.raw_to_unit(wire.unit_to_raw(obs[c]))
    out[c + 1] = wire.raw_to_unit(wire.unit_to_raw(obs[c + 1]))
    g = wl.goal_index
    if wl.goal_mode == "beacons":
        for j in range(2 * wl.num_targets):
            out[g + j] = float(wire.beacon_bit(obs[g + j]))
    else:
        out[g] = wire.raw_to_unit(wire.unit_to_raw(obs[g]))
        out[g + 1] = wire.raw_to_unit(wire.unit_to_raw(obs[g + 1]))
    if wl.tilt:
        t = wl.tilt_index
        out[t] = wire.raw_to_unit(wire.unit_to_raw(obs[t]))
        out[t + 1] = wire.raw_to_unit(wire.unit_to_raw(obs[t + 1]))
    h = wl.hazard_index
    out[h] = wire.raw_to_hazard(wire.hazard_to_raw(obs[h]))
    if wl.home_vector:
        k = wl.home_index
        out[k] = wire.raw_to_unit(wire.unit_to_raw(obs[k]))
        out[k + 1] = wire.raw_to_unit(wire.unit_to_raw(obs[k + 1]))
    for present, k in ((wl.mission_clock, wl.clock_index), (wl.targets_left, wl.left_index)):
        if present:
            out[k] = wire.raw_to_fraction(wire.fraction_to_raw(obs[k]))
    return out
