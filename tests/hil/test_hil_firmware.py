"""The firmware process on its own: a MAVLink peer nobody here wrote sees the vehicle, garbage
never crashes it, and in real-time mode its wall-clock watchdog stops the rover by itself."""

from __future__ import annotations

import os
import random
import socket
import time

import pytest
from pymavlink import mavutil

from hil import wire
from hil.build import build_firmware
from hil.can_db import CanWire
from hil.firmware import FirmwareProcess
from hil.vcan import UdpCanBus


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def wl(controller):
    return wire.wire_layout(controller.layout)


def test_ground_station_sees_a_ground_rover(controller, build_root, wl):
    fw = build_firmware(controller.sources, wl, "mavlink", build_root=build_root)
    gcs_port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
    proc = FirmwareProcess(
        fw.exe, ["--local-port", "0", "--gcs-port", str(gcs_port), "--heartbeat-ms", "100"]
    )
    try:
        proc.start()
        hb = gcs.wait_heartbeat(timeout=10)
        assert hb is not None
        assert hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER
        assert gcs.target_system == 1
        st = gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
        assert st is not None
        assert hb.get_srcSystem() == 1 and hb.system_status == mavutil.mavlink.MAV_STATE_BOOT
    finally:
        proc.stop()
        gcs.close()
    assert not proc.crashes


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_garbage_datagrams_are_counted_never_crash(controller, build_root, wl, bus):
    fw = build_firmware(controller.sources, wl, bus, build_root=build_root)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    proc = FirmwareProcess(fw.exe, ["--local-port", "0", "--remote-port", str(sink.getsockname()[1])])
    try:
        port = proc.start()
        rng = random.Random(4)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(3000):
            n = rng.choice([0, 1, 15, 16, 17, 71, 72, 73, rng.randrange(300)])
            tx.sendto(os.urandom(n) if n else b"", ("127.0.0.1", port))
        time.sleep(0.3)
        assert proc.alive()
    finally:
        rc = proc.stop()
    assert rc == 0 and not proc.crashes


def test_realtime_wall_clock_watchdog_stops_the_rover(controller, build_root, wl):
    """With the simulator silent the firmware cannot see simulated time pass; on a board its own
    clock must still stop the rover. In real-time mode it sends a zero FAILSAFE command itself."""
    fw = build_firmware(controller.sources, wl, "can", build_root=build_root)
    w = CanWire(wl)
    bus = UdpCanBus("0")
    proc = FirmwareProcess(
        fw.exe, ["--local-port", "0", "--remote-port", str(bus.port), "--wall-deadline-ms", "200"]
    )
    try:
        bus.set_peer(proc.start())
        for i, d in (*w.encode_sensors([0.5] * wl.width, 1), w.encode_sync(1, 0)):
            bus.send(w.message(i, d))
        t0 = time.monotonic()
        modes = []
        while time.monotonic() - t0 < 3 and wire.MODE_FAILSAFE not in modes:
            m = bus.recv(timeout=0.5)
            if m is not None and m.arbitration_id == 0x080:
                modes.append(w.decode_reply(m.arbitration_id, bytes(m.data))[1]["MODE"])
        elapsed = time.monotonic() - t0
        assert modes[0] == wire.MODE_FRESH and modes[-1] == wire.MODE_FAILSAFE
        assert 0.15 < elapsed < 2.0
    finally:
        proc.stop()
        bus.shutdown()


def _commands_through_firmware(ctrl, wl, build_root, bus: str, observations: list[list[float]]) -> list:
    """Each observation, one frame each, through the sender and the real firmware: the replies' commands.

    Every reply must be FRESH and equal the in-process model's command for the same frames, and the
    firmware must exit cleanly having activated once per frame.
    """
    from hil.core_model import CoreModel
    from hil.sitl import SitlOptions, make_link

    fw = build_firmware(ctrl.sources, wl, bus, build_root=build_root)
    link = make_link(wl, SitlOptions(bus=bus))
    proc = FirmwareProcess(fw.exe, [*link.firmware_args(), "--deadline-ms", "200", "--wall-deadline-ms", "0"])
    ref = ctrl.make_reference()
    parts = wl.parts_can if bus == "can" else wl.parts_mavlink
    model = CoreModel(wl.width, len(parts), 200, ref.activate, ref.reset)
    commands = []
    try:
        link.attach(proc.start())
        for frame, obs in enumerate(observations, start=1):
            t_ms = 100 * frame
            for payload in [*link.sensor_payloads(obs, frame, t_ms), link.sync_payload(frame, t_ms)]:
                link.send(payload)
                link.model_rx(model, payload)
            reply = link.await_reply(frame, t_ms, 5.0)
            assert reply is not None and reply.mode == wire.MODE_FRESH
            assert link.observed(reply) == link.expected(model), obs
            commands.append(reply.command)
    finally:
        rc = proc.stop()
        link.close()
    assert rc == 0 and not proc.crashes
    assert model.activations == len(observations)
    return commands


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_firmware_reads_the_tilt_inputs_at_their_edges(tilt_vector_champion_path, build_root, bus):
    """Tilt observations the episodes never reach (full scale, beyond it, NaN, infinities) go through
    the sender's clamp and the real firmware; its command must be the model's each time, and must
    move with the tilt alone. (The sender clamps, so the firmware itself only sees values in [-1, 1].)"""
    import math

    from toolkit.controllers import controller_from_source

    ctrl = controller_from_source(tilt_vector_champion_path)
    twl = wire.wire_layout(ctrl.layout)
    assert twl.goal_mode == "vector" and twl.tilt_index == twl.goal_index + 2
    # (pitch, roll) never cancel under the pinned weights (+2 on v, -2 on omega from each)
    tilts = [(0.0, 0.0), (0.25, 0.125), (1.0, 1.0), (2.0, 3.0), (math.nan, math.inf), (-math.inf, 0.125)]
    # open ground (nothing within range), heading 0, goal ahead, no hazard: the outputs of this
    # genome stay off saturation there, so the tilt shows in the command
    commands = _commands_through_firmware(
        ctrl, twl, build_root, bus, [[1.0] * twl.n_lidar + [0.0, 1.0, 1.0, 0.0, p, r, 0.0] for p, r in tilts])
    assert len(set(commands[:3])) == 3  # the tilt, and only the tilt, changed: the firmware reads it
    assert commands[2] == commands[3]  # beyond full scale saturates


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_firmware_reads_the_pooled_beacon_pair(pooled_beacons_champion_path, build_root, bus):
    """`--pooled-beacons` on the wire: the one pair goes as a one-target BEACONS part. Every lit
    combination through the real firmware gives the model's command, and the command moves with it."""
    from toolkit.controllers import controller_from_source

    ctrl = controller_from_source(pooled_beacons_champion_path)
    pwl = wire.wire_layout(ctrl.layout)
    assert pwl.goal_mode == "beacons" and pwl.num_targets == 1
    lit = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
    # open ground (proximity 0: nothing within range), heading 0, level, no hazard
    commands = _commands_through_firmware(
        ctrl, pwl, build_root, bus, [[0.0] * pwl.n_lidar + [0.0, 1.0, a, b, 0.0, 0.0, 0.0] for a, b in lit])
    assert len(set(commands[:3])) == 3  # none, one side, both: the firmware reads the pair
    assert commands[0] == commands[4]
