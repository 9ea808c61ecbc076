"""The wire description: DBC rendered from the layout, cantools round trips, exact quantisation."""

from __future__ import annotations

import math
import struct

import cantools
import numpy as np
import pytest

from hil import wire
from hil.can_db import CanWire, Malformed, crc8, quantise_observation_can
from hil.mavlink_link import quantise_observation_mavlink


def bits(xs) -> list[int]:
    return [struct.unpack("<Q", struct.pack("<d", float(x)))[0] for x in xs]


@pytest.fixture(scope="module")
def layout() -> dict:
    from sim.layout import make_layout

    return make_layout("indoor").to_dict()


def test_dbc_is_valid_and_describes_every_input(layout):
    wl = wire.wire_layout(layout)
    w = CanWire(wl)
    db = cantools.database.load_string(w.dbc_text, database_format="dbc")
    names = {m.name for m in db.messages}
    assert {"SIM_SYNC", "COMPASS", "BEACONS", "HAZARD", "COMMAND", "STATUS", "COUNTERS"} <= names
    lidar = [m for m in db.messages if m.name.startswith("LIDAR_")]
    assert sum(len([s for s in m.signals if s.name.startswith("R")]) for m in lidar) == wl.n_lidar
    assert all(m.length == 8 for m in db.messages)
    assert db.get_message_by_name("LIDAR_0").get_signal_by_name("R0").unit == "mm"


def test_can_fd_and_full_720_ray_layouts():
    from sim.layout import make_layout

    full = make_layout("indoor", lidar_sectors=None).to_dict()
    classic = wire.wire_layout(full)
    fd = wire.wire_layout(full, fd=True)
    assert len([p for p in classic.parts_can if p.kind == "lidar"]) == 240
    assert len([p for p in fd.parts_can if p.kind == "lidar"]) == math.ceil(720 / 31)
    db = CanWire(fd).db
    m = db.get_message_by_name("LIDAR_0")
    assert m.is_fd and m.length == 64
    assert len([p for p in fd.parts_mavlink if p.kind == "lidar"]) == 10  # OBSTACLE_DISTANCE x 72


def test_decode_of_encode_is_the_closed_form_quantisation_bit_for_bit(layout):
    wl = wire.wire_layout(layout)
    w = CanWire(wl)
    rng = np.random.default_rng(1)
    for _ in range(50):
        obs = rng.uniform(-0.2, 1.2, wl.width)
        obs[wl.compass_index : wl.compass_index + 2] = rng.uniform(-1, 1, 2)
        assert bits(w.quantised_inputs(obs)) == bits(quantise_observation_can(obs, wl))
    edge = np.array([0.0, 1.0, 0.5, 1e-300, -0.0, np.nan, np.inf, -np.inf] * 4)[: wl.width]
    assert bits(w.quantised_inputs(edge)) == bits(quantise_observation_can(edge, wl))


def test_quantisation_is_exact_where_it_can_be(layout):
    wl = wire.wire_layout(layout)
    assert wire.mm_to_lidar(wire.lidar_to_mm(0.25, wl), wl) == 0.25
    assert wire.raw_to_unit(wire.unit_to_raw(-1.0)) == -1.0
    assert wire.quantise_command([math.nan, 7.0]) == (0, wire.UNIT_SCALE)
    q = quantise_observation_mavlink(np.full(wl.width, 1.0), wl)
    assert q[0] == 1.0  # full range travels as max_distance + 1, "no obstacle"


def test_proximity_layout_sends_distances_and_decodes_to_one_minus_the_fraction():
    """The wire carries the distance whatever the encoding; the input side flips it (as the firmware does)."""
    from sim.layout import make_layout

    ranged = wire.wire_layout(make_layout(lidar_range_m=4.0).to_dict())
    prox = wire.wire_layout(make_layout(lidar_range_m=4.0, lidar_encoding="proximity").to_dict())
    assert prox.lidar_proximity and not ranged.lidar_proximity
    assert "lidar_encoding" not in ranged.to_dict() and prox.to_dict()["lidar_encoding"] == "proximity"
    for frac in (0.0, 0.25, 0.5, 1.0):
        assert wire.lidar_to_mm(1.0 - frac, prox) == wire.lidar_to_mm(frac, ranged)
        assert wire.lidar_to_cm(1.0 - frac, prox) == wire.lidar_to_cm(frac, ranged)
        assert wire.mm_to_lidar(wire.lidar_to_mm(1.0 - frac, prox), prox) == 1.0 - frac
    assert wire.cm_to_lidar(prox.lidar_range_cm + 1, prox) == 0.0  # "no obstacle" = nothing near
    # a NaN reading goes out as an obstacle at 0 m in both encodings
    assert wire.lidar_to_mm(math.nan, prox) == wire.lidar_to_mm(math.nan, ranged) == 0
    with pytest.raises(ValueError, match="lidar_encoding"):
        wire.wire_layout({**make_layout().to_dict(), "lidar_encoding": "inverse"})


def test_crc_and_dlc_checks_reject_corruption(layout):
    wl = wire.wire_layout(layout)
    w = CanWire(wl)
    can_id, data = w.encode_sync(5, 500)
    assert w.decode_sync(data) == (5, 500)
    bad = bytearray(data)
    bad[2] ^= 0x10
    with pytest.raises(Malformed):
        w.decode_sync(bytes(bad))
    with pytest.raises(Malformed):
        w.decode_sync(data[:7])
    # the CRC covers the id: the same payload under another id fails
    assert crc8(can_id, data[:-1]) != crc8(can_id + 1, data[:-1])


def test_layout_that_breaks_the_contract_order_is_refused(layout):
    broken = dict(layout)
    broken["inputs"] = list(reversed(layout["inputs"]))
    with pytest.raises(ValueError, match="order"):
        wire.wire_layout(broken)


# --- tilt inputs (field layouts): CAN TILT frame, MAVLink ATTITUDE.pitch/roll -----------------------


@pytest.fixture(scope="module")
def tilt_layout() -> dict:
    from sim.layout import make_layout

    return make_layout("inspection", lidar_sectors=4, goal_mode="vector").to_dict()


def test_tilt_layout_parts_put_tilt_just_before_hazard(tilt_layout):
    wl = wire.wire_layout(tilt_layout)
    assert wl.tilt and wl.width == 11 and wl.tilt_index == 8 and wl.hazard_index == 10
    assert wl.input_names[wl.tilt_index : wl.tilt_index + 2] == ("tilt_pitch", "tilt_roll")
    assert [(p.name, p.first, p.count) for p in wl.parts_can] == [
        ("LIDAR_0", 0, 3), ("LIDAR_1", 3, 1), ("COMPASS", 4, 2), ("GOAL_VECTOR", 6, 2), ("TILT", 8, 2),
        ("HAZARD", 10, 1),
    ]
    # MAVLink: one ATTITUDE message, one part, two input ranges (heading, tilt)
    att = next(p for p in wl.parts_mavlink if p.name == "ATTITUDE")
    assert (att.first, att.count, att.first2, att.count2) == (4, 2, 8, 2)
    assert len(wl.parts_mavlink) == 5 and wl.to_dict()["tilt"] is True


def test_tilt_frame_round_trips_through_cantools_with_the_rendered_dbc(tilt_layout):
    wl = wire.wire_layout(tilt_layout)
    w = CanWire(wl)
    db = cantools.database.load_string(w.dbc_text, database_format="dbc")
    msg = db.get_message_by_name("TILT")
    assert msg.frame_id == 0x124 and msg.length == 8 and msg.senders == ["SIM"]
    for sig in ("TILT_PITCH", "TILT_ROLL"):
        s = msg.get_signal_by_name(sig)
        assert s.is_signed and s.length == 16 and s.scale == 2.0**-14
    obs = np.zeros(wl.width)
    obs[wl.tilt_index : wl.tilt_index + 2] = (0.25, -1.0)
    frames = dict(w.encode_sensors(obs, 261))
    data = frames[0x124]
    assert data[-1] == crc8(0x124, data[:-1])  # the same E2E framing as every sensor frame
    raw = db.decode_message(0x124, data, scaling=False)
    assert (raw["SEQ"], raw["TILT_PITCH"], raw["TILT_ROLL"]) == (261 & 0xFF, 4096, -16384)
    phys = db.decode_message(0x124, data)
    assert (phys["TILT_PITCH"], phys["TILT_ROLL"]) == (0.25, -1.0)
    assert bytes(msg.encode({**phys, "CRC": data[-1]})) == data  # and back through cantools
    f = w.decode_sensor(0x124, data)
    assert wl.parts_can[f.part_index].name == "TILT" and f.values == [0.25, -1.0]
    bad = bytearray(data)
    bad[1] ^= 0x01
    with pytest.raises(Malformed):
        w.decode_sensor(0x124, bytes(bad))


def test_tilt_quantisation_is_exact_where_it_can_be_and_saturates(tilt_layout):
    wl = wire.wire_layout(tilt_layout)
    t = wl.tilt_index
    # input -> (CAN: int16 at 2**-14, MAVLink: float32 radians / the double, clamped); NaN and
    # infinities as for every input (NaN -> 0, infinities saturate)
    cases = [
        (0.25, 0.25, None), (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), (2.0, 1.0, 1.0), (-0.0, 0.0, -0.0),
        (np.nan, 0.0, 0.0), (np.inf, 1.0, 1.0), (-np.inf, -1.0, -1.0),
    ]
    for x, want_can, want_mav in cases:
        obs = np.full(wl.width, 0.5)
        obs[t : t + 2] = (x, 0.5)
        can_q = quantise_observation_can(obs, wl)[t]
        mav_q = quantise_observation_mavlink(obs, wl)[t]
        assert bits([can_q]) == bits([want_can]), (x, can_q)
        if want_mav is None:  # float32 radians: within a float32 step of the input
            assert mav_q == pytest.approx(x, abs=1e-7)
        else:  # full scale survives float32 rounding only through the clamp
            assert bits([mav_q]) == bits([want_mav]), (x, mav_q)
    assert wire.tilt_to_rad(1.0) == wire.f32(math.radians(30.0)) > math.radians(30.0)
    assert wire.tilt_to_rad(np.nan) == 0.0 and wire.tilt_to_rad(1e300) == wire.tilt_to_rad(1.0)
    assert wire.rad_to_tilt(math.radians(45.0)) == 1.0  # another sender's steeper slope saturates


def test_tilt_decode_of_encode_is_the_closed_form_on_both_buses_bit_for_bit(tilt_layout):
    from hil.core_model import CoreModel
    from hil.mavlink_link import MavlinkSimLink

    wl = wire.wire_layout(tilt_layout)
    w = CanWire(wl)
    link = MavlinkSimLink(wl, wire.MavScales())
    rng = np.random.default_rng(3)
    try:
        for frame in range(1, 41):
            obs = rng.uniform(-0.2, 1.2, wl.width)
            obs[wl.compass_index : wl.compass_index + 2] = rng.uniform(-1, 1, 2)
            obs[wl.tilt_index : wl.tilt_index + 2] = rng.uniform(-1.3, 1.3, 2)
            assert bits(w.quantised_inputs(obs)) == bits(quantise_observation_can(obs, wl))
            model = CoreModel(wl.width, len(wl.parts_mavlink), 200, lambda x: [0.0, 0.0])
            for payload in link.sensor_payloads(obs, frame, 100 * frame):
                link.model_rx(model, payload)
            assert link.model_rx(model, link.sync_payload(frame, 100 * frame))
            assert bits(model.last_inputs) == bits(quantise_observation_mavlink(obs, wl))
            assert model.counters()["stale"] == 0 and model.counters()["duplicates"] == 0
    finally:
        link.close()


def test_layout_header_carries_the_exact_tilt_full_scale(tilt_layout):
    import re

    from hil.build import render_layout_sources

    wl = wire.wire_layout(tilt_layout)
    h = render_layout_sources(wl, wire.MavScales())["fw_layout.h"]
    m = re.search(r"#define FW_TILT_FULL_SCALE_RAD (\S+)", h)
    assert m and float.fromhex(m.group(1)) == wire.TILT_FULL_SCALE_RAD == math.radians(30.0)
    assert f"#define FW_TILT_INDEX {wl.tilt_index}\n" in h


def test_non_tilt_layout_wire_is_unchanged(layout):
    """No TILT frame, no tilt define, the parts and ids of before: indoor wires stay byte for byte."""
    from hil.build import render_layout_sources

    wl = wire.wire_layout(layout)
    assert not wl.tilt and "tilt" not in wl.to_dict()
    assert [p.name for p in wl.parts_can] == [
        *(f"LIDAR_{k}" for k in range(6)), "COMPASS", "BEACONS", "HAZARD",
    ]
    assert [p.name for p in wl.parts_mavlink] == ["OBSTACLE_DISTANCE_0", "ATTITUDE", "BEACONS", "HAZARD"]
    assert all((p.first2, p.count2) == (0, 0) for p in (*wl.parts_can, *wl.parts_mavlink))
    db = CanWire(wl).db
    assert {m.name: m.frame_id for m in db.messages if not m.name.startswith("LIDAR_")} == {
        "SIM_SYNC": 0x100, "COMPASS": 0x120, "BEACONS": 0x121, "HAZARD": 0x123,
        "COMMAND": 0x080, "STATUS": 0x090, "COUNTERS": 0x091,
    }
    src = render_layout_sources(wl, wire.MavScales())
    assert "TILT" not in src["rover_can.dbc"] and "TILT" not in src["fw_layout.h"]
    assert "TILT" not in src["link_can.c"]


def test_tilt_inputs_out_of_place_are_refused(tilt_layout):
    broken = dict(tilt_layout)
    inputs = list(tilt_layout["inputs"])
    inputs[2], inputs[-3] = inputs[-3], inputs[2]  # tilt_pitch among the lidar sectors
    broken["inputs"] = inputs
    with pytest.raises(wire.WireError, match="tilt inputs must come just before hazard"):
        wire.wire_layout(broken)
    with pytest.raises(ValueError, match="inputs, the wire expects"):  # WireError is a ValueError
        wire.wire_layout({**tilt_layout, "inputs": tilt_layout["inputs"][:-1]})
