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
