"""A user-space virtual CAN bus for kernels without SocketCAN, as a python-can interface.

Each UDP datagram on 127.0.0.1 is exactly SocketCAN's `struct can_frame` (16 bytes) or
`struct canfd_frame` (72 bytes), host byte order, so the firmware's codec is the one it uses on
AF_CAN and only the socket differs. Being a `can.BusABC`, it works with python-can's Notifier,
Logger, BufferedReader and `can.Bus(interface="udp_vcan", ...)` (registered below, and as the
`can.interface` entry point `udp_vcan` once pyproject declares it).

channel: "LOCAL_PORT" or "LOCAL_PORT>REMOTE_PORT" (both on 127.0.0.1; LOCAL_PORT 0 = ephemeral).
Without a remote port, frames go to whoever sent the last one (the firmware announces itself).
"""

from __future__ import annotations

import select
import socket
import struct
import time
from typing import Any

import can
import can.interfaces

CAN_MTU = 16
CANFD_MTU = 72
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CANFD_BRS = 0x01
CANFD_ESI = 0x02
CANFD_FDF = 0x04
_CAN_FMT = "=IB3x8s"
_CANFD_FMT = "=IBBxx64s"


def pack_frame(msg: can.Message) -> bytes:
    """A python-can Message as SocketCAN's struct can_frame / canfd_frame bytes."""
    can_id = msg.arbitration_id
    if msg.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if msg.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if msg.is_error_frame:
        can_id |= CAN_ERR_FLAG
    data = bytes(msg.data)
    if msg.is_fd:
        flags = (
            CANFD_FDF
            | (CANFD_BRS if msg.bitrate_switch else 0)
            | (CANFD_ESI if msg.error_state_indicator else 0)
        )
        return struct.pack(_CANFD_FMT, can_id, len(data), flags, data.ljust(64, b"\0"))
    return struct.pack(_CAN_FMT, can_id, len(data), data.ljust(8, b"\0"))


def unpack_frame(buf: bytes, timestamp: float = 0.0, channel: Any = None) -> can.Message | None:
    """SocketCAN frame bytes -> Message; None when the datagram is not a valid frame."""
    if len(buf) == CAN_MTU:
        can_id, length, data = struct.unpack(_CAN_FMT, buf)
        if length > 8:
            return None
        fd, flags = False, 0
    elif len(buf) == CANFD_MTU:
        can_id, length, flags, data = struct.unpack(_CANFD_FMT, buf)
        if length > 64:
            return None
        fd = True
    else:
        return None
    return can.Message(
        timestamp=timestamp,
        arbitration_id=can_id & (CAN_EFF_MASK if can_id & CAN_EFF_FLAG else 0x7FF),
        is_extended_id=bool(can_id & CAN_EFF_FLAG),
        is_remote_frame=bool(can_id & CAN_RTR_FLAG),
        is_error_frame=bool(can_id & CAN_ERR_FLAG),
        is_fd=fd,
        bitrate_switch=bool(flags & CANFD_BRS),
        error_state_indicator=bool(flags & CANFD_ESI),
        dlc=length,
        data=data[:length],
        channel=channel,
        is_rx=True,
        check=False,
    )


class UdpCanBus(can.BusABC):
    """Point-to-point virtual CAN over UDP loopback carrying SocketCAN frame bytes."""

    def __init__(
        self, channel: Any = "0", remote_port: int | None = None, fd: bool = True, **kwargs: Any
    ) -> None:
        text = str(channel)
        local, _, remote = text.partition(">")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind(("127.0.0.1", int(local or 0)))
        self.port = self._sock.getsockname()[1]
        rp = remote_port if remote_port is not None else (int(remote) if remote else None)
        self._peer: tuple[str, int] | None = ("127.0.0.1", rp) if rp else None
        self.fd = fd
        self.malformed_rx = 0
        self.channel_info = f"udp_vcan 127.0.0.1:{self.port}"
        self._clock = None
        super().__init__(channel=channel, **kwargs)

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    def set_peer(self, port: int) -> None:
        self._peer = ("127.0.0.1", port)

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd and not self.fd:
            raise can.CanOperationError("CAN FD frame on a bus opened with fd=False")
        self.send_raw(pack_frame(msg))

    def send_raw(self, datagram: bytes) -> None:
        """Send bytes as they are: used by fault injection to put a malformed frame on the wire."""
        if self._peer is None:
            raise can.CanOperationError("no peer yet: the firmware has not announced itself")
        self._sock.sendto(datagram, self._peer)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        ready, _, _ = select.select([self._sock], [], [], timeout)
        if not ready:
            return None, False
        buf, addr = self._sock.recvfrom(4096)
        if self._peer is None:
            self._peer = addr
        msg = unpack_frame(buf, timestamp=time.time(), channel="udp_vcan")
        if msg is None:
            self.malformed_rx += 1
            return None, False
        return msg, False

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        return [{"interface": "udp_vcan", "channel": "0"}]


def register() -> None:
    """Make `can.Bus(interface="udp_vcan")` work even before pyproject declares the entry point."""
    import can.util

    can.interfaces.BACKENDS.setdefault("udp_vcan", ("hil.vcan", "UdpCanBus"))
    for mod in (can.interfaces, can.util):
        valid = getattr(mod, "VALID_INTERFACES", None)
        if valid is not None and "udp_vcan" not in valid:
            mod.VALID_INTERFACES = frozenset(valid) | {"udp_vcan"}


register()
