"""The simulator's end of the CAN bus: python-can messages encoded with cantools, through the
user-space `udp_vcan` bus (default) or python-can's `socketcan` interface (`--channel vcan0`).

Every frame sent or received can be recorded with `can.Logger` (.log candump / .asc), stamped
`log_epoch_s` + simulated time: absolute Unix times, as candump writes, so candump-format tools
(can-utils log2asc, python-can's LogReader) keep every frame's time. In lockstep the epoch is a
fixed constant (hil.sitl.LOCKSTEP_LOG_EPOCH_S), so logs of the same run are identical.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field
from typing import Any

import can

from hil import wire
from hil.can_db import IDS, CanWire, Malformed
from hil.core_model import CoreModel
from hil.vcan import UdpCanBus


@dataclass
class Reply:
    """What the firmware answered to one exchange."""

    mode: int
    command: tuple[Any, Any]  # wire values: raw int16 (CAN) or float32 (MAVLink)
    action: tuple[float, float]  # what the rover side makes of it, normalised (v, omega)
    state: int
    counters: dict[str, int] = field(default_factory=dict)


class CanSimLink:
    """Harness side of the CAN wire for one firmware."""

    bus_name = "can"

    def __init__(
        self,
        wl: wire.WireLayout,
        channel: str | None = None,
        log_path: str | None = None,
        log_epoch_s: float = 0.0,
    ) -> None:
        self.wl = wl
        self.wire = CanWire(wl)
        self.channel = channel
        self.log_channel = channel or "udp_vcan"  # candump logs need a channel name without spaces
        if channel is not None:
            self.bus: can.BusABC = can.Bus(
                interface="socketcan", channel=channel, fd=True, receive_own_messages=False
            )
        else:
            self.bus = UdpCanBus("0", fd=True)
        self.logger: Any = can.Logger(log_path) if log_path else None
        self.log_epoch_s = log_epoch_s
        self.sim_time_s = 0.0
        self.frames_sent = 0
        self.frames_received = 0

    # --- firmware wiring -------------------------------------------------------------------------
    def firmware_args(self) -> list[str]:
        if self.channel is not None:
            return ["--socketcan", self.channel]
        return ["--local-port", "0", "--remote-port", str(self.bus.port)]

    def attach(self, fw_port: int | None) -> None:
        if fw_port is not None and isinstance(self.bus, UdpCanBus):
            self.bus.set_peer(fw_port)

    # --- frames ------------------------------------------------------------------------------------
    def sensor_payloads(self, obs: Any, frame: int, t_ms: int = 0) -> list[can.Message]:
        return [self.wire.message(i, d) for i, d in self.wire.encode_sensors(obs, frame)]

    def sync_payload(self, frame: int, t_ms: int) -> can.Message:
        i, d = self.wire.encode_sync(frame, t_ms)
        return self.wire.message(i, d)

    def corrupt(self, msg: can.Message, how: str, rng: random.Random) -> can.Message:
        data = bytearray(msg.data)
        if how == "crc":
            pos = rng.randrange(len(data))
            data[pos] ^= 1 << rng.randrange(8)
        else:  # a wrong DLC: one byte short or (classic) a stray byte too many is not representable
            data = data[:-1]
        return can.Message(
            arbitration_id=msg.arbitration_id,
            data=bytes(data),
            is_extended_id=False,
            is_fd=msg.is_fd,
            bitrate_switch=msg.bitrate_switch,
            check=False,
        )

    def model_rx(self, model: CoreModel, msg: can.Message) -> bool:
        """Apply a delivered frame to the model exactly as link_can.c does. True if a reply is due."""
        can_id, data = msg.arbitration_id, bytes(msg.data)
        try:
            if can_id == IDS["SIM_SYNC"]:
                frame, t_ms = self.wire.decode_sync(data)
                return model.sync(frame, t_ms, frame & 0xFF)
            f = self.wire.decode_sensor(can_id, data)
            part = self.wl.parts_can[f.part_index]
            model.part(f.part_index, f.seq, part.first, f.values)
        except Malformed:
            model.malformed += 1
        return False

    def send(self, msg: can.Message) -> None:
        msg.timestamp = self.log_epoch_s + self.sim_time_s
        msg.is_rx = False
        msg.channel = self.log_channel
        self.bus.send(msg)
        self.frames_sent += 1
        if self.logger:
            self.logger(msg)

    def await_reply(self, frame: int, t_ms: int, timeout_s: float) -> Reply | None:
        """Collect COMMAND, STATUS and COUNTERS for `frame`; None on timeout (never blocks longer)."""
        seq = frame & 0xFF
        deadline = time.monotonic() + timeout_s
        got: dict[str, dict[str, int]] = {}
        while time.monotonic() < deadline:
            msg = self.bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            if msg is None:
                continue
            self.frames_received += 1
            msg.timestamp = self.log_epoch_s + self.sim_time_s
            msg.is_rx = True
            msg.channel = self.log_channel
            if self.logger:
                self.logger(msg)
            try:
                name, sig = self.wire.decode_reply(msg.arbitration_id, bytes(msg.data))
            except (Malformed, KeyError):
                continue
            if sig.get("SEQ") != seq:
                continue
            if name == "COMMAND":
                got = {"COMMAND": sig}
            elif "COMMAND" in got and name in ("STATUS", "COUNTERS"):
                got[name] = sig
            if len(got) == 3:
                c, s, k = got["COMMAND"], got["STATUS"], got["COUNTERS"]
                return Reply(
                    mode=c["MODE"],
                    command=(c["V"], c["OMEGA"]),
                    action=(wire.raw_to_unit(c["V"]), wire.raw_to_unit(c["OMEGA"])),
                    state=s["STATE"],
                    counters={
                        "malformed": k["MALFORMED"],
                        "gaps": k["GAPS"],
                        "duplicates": k["DUPLICATES"],
                        "stale": s["STALE"],
                        "restarts": s["RESTARTS"],
                        "failsafe_count": s["FAILSAFE_COUNT"],
                    },
                )
        return None

    def expected(self, model: CoreModel) -> tuple[int, tuple[int, int], int, dict[str, int]]:
        """The reply the firmware must give, as wire values (counters saturate like the C)."""
        c = model.counters()
        sat = {
            "malformed": 65535,
            "gaps": 65535,
            "duplicates": 65535,
            "stale": 255,
            "restarts": 255,
            "failsafe_count": 65535,
        }
        return (
            model.mode,
            (wire.unit_to_raw(model.cmd_v), wire.unit_to_raw(model.cmd_w)),
            model.state,
            {k: min(v, sat[k]) for k, v in c.items()},
        )

    @staticmethod
    def observed(r: Reply) -> tuple[int, tuple[Any, Any], int, dict[str, int]]:
        return (r.mode, r.command, r.state, r.counters)

    def close(self) -> None:
        if self.logger:
            self.logger.stop()
            self.logger = None
        self.bus.shutdown()
