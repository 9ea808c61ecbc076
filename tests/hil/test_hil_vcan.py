"""The user-space virtual CAN bus is a real python-can bus: Notifier, Logger and LogReader work."""

from __future__ import annotations

import time

import can
import pytest

from hil import wire
from hil.can_db import CanWire
from hil.vcan import CAN_MTU, CANFD_MTU, UdpCanBus, pack_frame, unpack_frame


def test_frames_are_socketcan_struct_bytes():
    m = can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False)
    raw = pack_frame(m)
    assert len(raw) == CAN_MTU and raw[4] == 3 and raw[8:11] == b"\x01\x02\x03"
    fd = can.Message(arbitration_id=0x200, data=bytes(range(64)), is_extended_id=False, is_fd=True)
    assert len(pack_frame(fd)) == CANFD_MTU
    back = unpack_frame(pack_frame(fd))
    assert back is not None and back.is_fd and bytes(back.data) == bytes(range(64))
    assert unpack_frame(b"\0" * 15) is None


def test_python_can_tools_on_the_virtual_bus(tmp_path):
    a = can.Bus(interface="udp_vcan", channel="0")
    b = UdpCanBus(f"0>{a.port}")
    a.set_peer(b.port)
    reader = can.BufferedReader()
    notifier = can.Notifier(a, [reader])
    try:
        for i in range(5):
            b.send(can.Message(arbitration_id=0x100 + i, data=bytes([i] * 8), is_extended_id=False))
        got = []
        deadline = time.monotonic() + 5
        while len(got) < 5 and time.monotonic() < deadline:
            m = reader.get_message(timeout=0.5)
            if m is not None:
                got.append(m.arbitration_id)
        assert got == [0x100 + i for i in range(5)]
    finally:
        notifier.stop()
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_logs_read_back_and_decode_with_the_dbc(tmp_path, suffix):
    from sim.layout import make_layout

    wl = wire.wire_layout(make_layout("indoor").to_dict())
    w = CanWire(wl)
    path = tmp_path / f"bus{suffix}"
    logger = can.Logger(str(path))
    frames = [w.encode_sync(1, 0), *w.encode_sensors([0.5] * wl.width, 1)]
    for k, (i, d) in enumerate(frames):
        logger(can.Message(timestamp=k * 0.001, arbitration_id=i, data=d, is_extended_id=False))
    logger.stop()
    back = list(can.LogReader(str(path)))
    assert [m.arbitration_id for m in back] == [i for i, _ in frames]
    decoded = w.db.decode_message(back[0].arbitration_id, bytes(back[0].data))
    assert decoded["FRAME"] == 1
