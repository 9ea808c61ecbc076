"""The simulator's end of the MAVLink link: pymavlink encodes and parses, UDP on 127.0.0.1.

Message mapping (also in link_mavlink.c and docs/sitl.md): OBSTACLE_DISTANCE for the lidar (body
FRD, clockwise, several messages with increment_f/angle_offset), ATTITUDE.yaw for the heading
(and, in tilt layouts, ATTITUDE.pitch/roll for the tilt inputs: radians, 30 deg = 1), NAMED_VALUE_INT "BEACONS"/"SIM_SYNC", NAMED_VALUE_FLOAT "GOAL_DX"/"GOAL_DY"/"HAZARD" (and, in layouts with the on-board
inputs, "HOME_DX"/"HOME_DY"/"MSN_CLOCK"/"TGT_LEFT"). Commands
come back as SET_POSITION_TARGET_LOCAL_NED (body frame, vx + yaw_rate). The simulator is MAVLink
system 51; the firmware is the vehicle, system 1, component 1 (autopilot).
"""

from __future__ import annotations

import hashlib
import math
import random
import select
import socket
import struct
import time
from typing import Any

from pymavlink.dialects.v20 import common as mav2

from hil import wire
from hil.build import MAVLINK_SIM_SYSID, mavlink_increment, mavlink_lidar_chunks
from hil.can_link import Reply
from hil.core_model import CoreModel

SITL_KEY = hashlib.sha256(b"rover-toolkit-sitl").digest()  # same key as link_mavlink.c
SIM_LINK_ID = 2
FW_LINK_ID = 1
SIGN_EPOCH_UNIX = 1420070400  # 2015-01-01 00:00:00 UTC: MAVLink signing timestamps count from here


def signing_now() -> int:
    """The current time as a MAVLink signing timestamp: 10 us units since 2015-01-01 UTC.

    The signing spec's clock, and what pymavlink's `setup_signing` starts from by default, so a
    stream stamped from it is accepted by a receiver whose own clock says "now".
    """
    return max(1, int((time.time() - SIGN_EPOCH_UNIX) * 100_000))
TYPE_MASK = 0x05C7
_COUNTER_NAMES = {
    "FW_MALF": "malformed",
    "FW_GAPS": "gaps",
    "FW_DUPS": "duplicates",
    "FW_STALE": "stale",
    "FW_RST": "restarts",
    "FW_FSCNT": "failsafe_count",
}


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).rstrip("\0")


def quantise_observation_mavlink(obs: Any, wl: wire.WireLayout) -> list[float]:
    """The inputs the firmware assembles from one intact MAVLink exchange (closed form)."""
    out = [0.0] * wl.width
    for i in range(wl.n_lidar):
        out[i] = wire.cm_to_lidar(wire.lidar_to_cm(obs[i], wl), wl)
    c = wl.compass_index
    yaw = wire.heading_to_yaw(obs[c], obs[c + 1])
    out[c], out[c + 1] = math.sin(yaw), math.cos(yaw)
    if wl.tilt:
        t = wl.tilt_index
        out[t] = wire.rad_to_tilt(wire.tilt_to_rad(obs[t]))
        out[t + 1] = wire.rad_to_tilt(wire.tilt_to_rad(obs[t + 1]))
    g = wl.goal_index
    if wl.goal_mode == "beacons":
        for j in range(2 * wl.num_targets):
            out[g + j] = float(wire.beacon_bit(obs[g + j]))
    else:
        out[g], out[g + 1] = wire.f32(obs[g]), wire.f32(obs[g + 1])
    out[wl.hazard_index] = wire.f32(obs[wl.hazard_index])
    for k in range(wl.hazard_index + 1, wl.width):  # the on-board inputs: NAMED_VALUE_FLOAT each
        out[k] = wire.f32(obs[k])
    return out


class MavlinkSimLink:
    """Harness side of the MAVLink link for one firmware."""

    bus_name = "mavlink"

    def __init__(
        self,
        wl: wire.WireLayout,
        scales: wire.MavScales,
        sign: bool = False,
        log_path: str | None = None,
        realtime: bool = False,
        log_epoch_s: float = 0.0,
    ) -> None:
        wire.require_bus(wl, "mavlink")
        self.wl, self.scales, self.sign = wl, scales, sign
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None
        self.tx = mav2.MAVLink(None, srcSystem=MAVLINK_SIM_SYSID, srcComponent=0)
        self.rx = mav2.MAVLink(None, srcSystem=MAVLINK_SIM_SYSID, srcComponent=0)
        self.rx.robust_parsing = True
        # Signing clock (docs/sitl.md, "MAVLink"): both ends start from the wall clock at the
        # start of the run, as the spec asks, and advance with the wall clock, in lockstep with
        # the simulated time where that runs ahead (+1 per message, never backwards). Only the
        # signature bytes depend on it; nothing in the report does.
        self.realtime = realtime
        self.sign_start = signing_now()
        self._mono0 = time.monotonic()
        if sign:
            self.tx.signing.secret_key = SITL_KEY
            self.tx.signing.link_id = SIM_LINK_ID
            self.tx.signing.timestamp = self.sign_start
            self.tx.signing.sign_outgoing = True
            # the receiving end as pymavlink's setup_signing() leaves it by default (now)
            self.rx.signing.secret_key = SITL_KEY
            self.rx.signing.link_id = SIM_LINK_ID
            self.rx.signing.timestamp = signing_now()
        self.chunks = mavlink_lidar_chunks(wl)
        self.onboard = [p for p in wl.parts_mavlink if p.first > wl.hazard_index]  # after HAZARD
        self.increment = mavlink_increment(wl)
        # a .tlog (MAVProxy's format: 8-byte big-endian Unix microseconds, then one packet), stamped
        # log_epoch_s + simulated time (hil.sitl.log_epoch: fixed in lockstep, the real start time
        # with --realtime)
        self.log = open(log_path, "wb") if log_path else None
        self.log_epoch_s = log_epoch_s
        self.sim_time_s = 0.0
        self.frames_sent = 0
        self.frames_received = 0
        self.heartbeats_seen = 0
        self.signed_seen = 0

    def firmware_args(self) -> list[str]:
        """Arguments for a firmware (re)start. Signing: its clock starts past every timestamp this
        end has accepted from a firmware, so a restarted one is not refused as a replay (a board
        keeps its last timestamp across a reset for the same reason, as the spec asks)."""
        args = ["--local-port", "0", "--remote-port", str(self.port)]
        if self.sign:
            seen = [t for (_link, sysid, _comp), t in self.rx.signing.stream_timestamps.items() if sysid == 1]
            start = max([self.sign_start, *(t + 1 for t in seen)])
            args += ["--sign-timestamp", str(start), "--sign-clock", "wall" if self.realtime else "sim"]
        return args

    def _advance_signing(self, t_ms: int) -> None:
        """The simulator's own signing clock, by the same rule as the firmware's (never backwards)."""
        if not self.sign:
            return
        want = self.sign_start + int((time.monotonic() - self._mono0) * 100_000)  # never behind now
        if not self.realtime:
            want = max(want, self.sign_start + t_ms * 100)
        self.tx.signing.timestamp = max(self.tx.signing.timestamp, want)

    def attach(self, fw_port: int | None) -> None:
        if fw_port is not None:
            self.peer = ("127.0.0.1", fw_port)
            hb = self.tx.heartbeat_encode(
                mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, mav2.MAV_STATE_ACTIVE
            )
            self._raw_send(hb.pack(self.tx))

    # --- frames ------------------------------------------------------------------------------------
    def sensor_payloads(self, obs: Any, frame: int, t_ms: int) -> list[bytes]:
        wl, tx = self.wl, self.tx
        self._advance_signing(t_ms)
        out: list[bytes] = []
        if frame % 10 == 1:  # HEARTBEAT both ways: the simulator's at 1 Hz of simulated time
            hb = tx.heartbeat_encode(
                mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, mav2.MAV_STATE_ACTIVE
            )
            out.append(hb.pack(tx))
        for ch in self.chunks:
            dist = [65535] * 72
            for s in range(ch["count"]):
                dist[ch["count"] - 1 - s] = wire.lidar_to_cm(obs[ch["first"] + s], wl)
            m = tx.obstacle_distance_encode(
                t_ms * 1000,
                mav2.MAV_DISTANCE_SENSOR_LASER,
                dist,
                0,
                0,
                wl.lidar_range_cm,
                increment_f=self.increment,
                angle_offset=ch["offset"],
                frame=mav2.MAV_FRAME_BODY_FRD,
            )
            out.append(m.pack(tx))
        c = wl.compass_index
        yaw = wire.heading_to_yaw(obs[c], obs[c + 1])
        roll = pitch = 0.0
        if wl.tilt:
            pitch = wire.tilt_to_rad(obs[wl.tilt_index])
            roll = wire.tilt_to_rad(obs[wl.tilt_index + 1])
        out.append(tx.attitude_encode(t_ms, roll, pitch, yaw, 0.0, 0.0, 0.0).pack(tx))
        g = wl.goal_index
        if wl.goal_mode == "beacons":
            if wl.num_targets:
                bits = 0
                for t in range(wl.num_targets):
                    bits |= wire.beacon_bit(obs[g + 2 * t]) << t
                    bits |= wire.beacon_bit(obs[g + 2 * t + 1]) << (16 + t)
                out.append(tx.named_value_int_encode(t_ms, b"BEACONS", bits).pack(tx))
        else:
            out.append(tx.named_value_float_encode(t_ms, b"GOAL_DX", float(obs[g])).pack(tx))
            out.append(tx.named_value_float_encode(t_ms, b"GOAL_DY", float(obs[g + 1])).pack(tx))
        out.append(tx.named_value_float_encode(t_ms, b"HAZARD", float(obs[wl.hazard_index])).pack(tx))
        for part in self.onboard:  # NAMED_VALUE_FLOAT named as the part: HOME_DX, HOME_DY, MSN_CLOCK, TGT_LEFT
            out.append(tx.named_value_float_encode(t_ms, part.name.encode(), float(obs[part.first])).pack(tx))
        return out

    def sync_payload(self, frame: int, t_ms: int) -> bytes:
        return self.tx.named_value_int_encode(t_ms, b"SIM_SYNC", frame).pack(self.tx)

    def corrupt(self, payload: bytes, how: str, rng: random.Random) -> bytes:
        data = bytearray(payload)
        if how == "crc":  # a payload bit: the CRC-16 catches every single-bit error
            end = len(data) - 2 - (13 if self.sign else 0)
            pos = rng.randrange(10, max(11, end))
            data[pos] ^= 1 << rng.randrange(8)
            return bytes(data)
        return bytes(data[:-1])  # truncated: the length byte no longer matches

    def model_rx(self, model: CoreModel, payload: bytes) -> bool:
        """Apply a delivered datagram to the model as link_mavlink.c does. True if a reply is due."""
        parser = mav2.MAVLink(None)
        parser.robust_parsing = True
        if self.sign:
            parser.signing.secret_key = SITL_KEY
            parser.signing.link_id = 1
        try:
            msgs = parser.parse_buffer(payload) or []
        except Exception:
            msgs = []
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if len(good) != len(msgs) or parser.buf_len() > 0 or not msgs:
            model.malformed += 1
            return False
        due = False
        wl = self.wl
        for m in good:
            t = m.get_type()
            if t == "OBSTACLE_DISTANCE":
                k = next(
                    (i for i, ch in enumerate(self.chunks) if wire.f32(ch["offset"]) == m.angle_offset), None
                )
                if k is None or m.frame != mav2.MAV_FRAME_BODY_FRD or m.max_distance != wl.lidar_range_cm:
                    model.malformed += 1
                    continue
                ch = self.chunks[k]
                vals = [wire.cm_to_lidar(m.distances[ch["count"] - 1 - s], wl) for s in range(ch["count"])]
                model.part(k, m.time_usec // 1000, ch["first"], vals)
            elif t == "ATTITUDE":
                y = float(m.yaw)
                tilt = (
                    (wl.tilt_index, [wire.rad_to_tilt(m.pitch), wire.rad_to_tilt(m.roll)]) if wl.tilt else None
                )
                model.part(
                    len(self.chunks), m.time_boot_ms, wl.compass_index, [math.sin(y), math.cos(y)], also=tilt
                )
            elif t == "NAMED_VALUE_INT":
                name = _name(m.name)
                if name == "SIM_SYNC":
                    due = model.sync(m.value & 0xFFFFFFFF, m.time_boot_ms, m.time_boot_ms) or due
                elif name == "BEACONS":
                    bits = m.value & 0xFFFFFFFF
                    vals = []
                    for i in range(wl.num_targets):
                        vals += [float((bits >> i) & 1), float((bits >> (16 + i)) & 1)]
                    model.part(len(self.chunks) + 1, m.time_boot_ms, wl.goal_index, vals)
            elif t == "NAMED_VALUE_FLOAT":
                name = _name(m.name)
                idx = {p.name: i for i, p in enumerate(wl.parts_mavlink)}
                if name in idx:
                    p = wl.parts_mavlink[idx[name]]
                    model.part(idx[name], m.time_boot_ms, p.first, [float(m.value)])
        return due

    def _log(self, data: bytes) -> None:
        """Append every packet of a datagram to the tlog; bytes that are no packet are skipped."""
        if not self.log:
            return
        stamp = struct.pack(">Q", int(round(self.log_epoch_s * 1e6)) + int(round(self.sim_time_s * 1e6)))
        parser = mav2.MAVLink(None)  # per datagram: a truncated packet must not swallow the next one
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            msgs = []
        for m in msgs:
            if m.get_type() != "BAD_DATA":
                self.log.write(stamp + bytes(m.get_msgbuf()))

    def _raw_send(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)
        self._log(data)

    def send(self, payload: bytes) -> None:
        self._raw_send(payload)
        self.frames_sent += 1

    def await_reply(self, frame: int, t_ms: int, timeout_s: float) -> Reply | None:
        deadline = time.monotonic() + timeout_s
        cmd: Any = None
        counters: dict[str, int] = {}
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                continue
            data, _addr = self.sock.recvfrom(65536)
            self.frames_received += 1
            self._log(data)
            for m in self.rx.parse_buffer(data) or []:
                self.signed_seen += bool(getattr(m, "_signed", False))
                t = m.get_type()
                if t == "HEARTBEAT":
                    self.heartbeats_seen += 1
                elif t == "SET_POSITION_TARGET_LOCAL_NED" and m.time_boot_ms == t_ms:
                    cmd = m
                elif t == "NAMED_VALUE_INT" and m.time_boot_ms == t_ms:
                    name = _name(m.name)
                    if name in _COUNTER_NAMES:
                        counters[_COUNTER_NAMES[name]] = int(m.value)
                    elif name == "FW_MODE" and cmd is not None:
                        vx, yaw = float(cmd.vx), float(cmd.yaw_rate)
                        return Reply(
                            mode=m.value & 0xFF,
                            command=(vx.hex(), yaw.hex()),
                            action=wire.mav_action(vx, yaw, self.scales),
                            state=(m.value >> 8) & 0xFF,
                            counters=counters,
                        )

    def expected(self, model: CoreModel) -> tuple[int, tuple[str, str], int, dict[str, int]]:
        vx, yaw = wire.mav_command((model.cmd_v, model.cmd_w), self.scales)
        return (
            model.mode,
            (vx.hex(), yaw.hex()),
            model.state,
            {k: min(v, 2**31 - 1) for k, v in model.counters().items()},
        )

    @staticmethod
    def observed(r: Reply) -> tuple[int, tuple[Any, Any], int, dict[str, int]]:
        return (r.mode, r.command, r.state, r.counters)

    def close(self) -> None:
        if self.log:
            self.log.close()
            self.log = None
        self.sock.close()
