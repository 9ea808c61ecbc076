"""The on-board inputs on the SITL wire (issue 23): home vector, mission clock, targets left.

Why: a controller that reads them runs on a board only if the wire carries them exactly as the
in-process reference models it. CAN: one frame per option (HOME_VECTOR 0x125, int16 at 2^-14 as
the goal vector; MISSION_CLOCK 0x126 and TARGETS_LEFT 0x127, uint16 at 2^-15 as the hazard), each
with the sequence byte and CRC-8 of every sensor frame. MAVLink: NAMED_VALUE_FLOAT "HOME_DX",
"HOME_DY", "MSN_CLOCK", "TGT_LEFT" (float32). Layouts without them keep their wire byte for byte.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path

import cantools
import numpy as np
import pytest

from hil import wire
from hil.can_db import CanWire, Malformed, crc8, quantise_observation_can
from hil.mavlink_link import quantise_observation_mavlink
from hil.sitl import SitlOptions, run_sitl

ONBOARD = ("home_dx", "home_dy", "mission_clock", "targets_left")


def bits(xs) -> list[int]:
    return [struct.unpack("<Q", struct.pack("<d", float(x)))[0] for x in xs]


def _layout(scenario: str = "indoor", **kw) -> dict:
    from sim.layout import make_layout

    opts = {"home_vector": True, "mission_clock": True, "targets_left": True, **kw}
    return make_layout(scenario, lidar_sectors=4, **opts).to_dict()


def test_parts_follow_hazard_on_both_buses():
    wl = wire.wire_layout(_layout(goal_mode="vector"))
    assert wl.width == 4 + 2 + 2 + 1 + 4 and wl.hazard_index == 8 and wl.onboard_width == 4
    assert (wl.home_index, wl.clock_index, wl.left_index) == (9, 11, 12)
    assert wl.input_names[wl.hazard_index + 1:] == ONBOARD
    assert [(p.name, p.kind, p.first, p.count) for p in wl.parts_can[-4:]] == [
        ("HAZARD", "hazard", 8, 1), ("HOME_VECTOR", "home_vector", 9, 2),
        ("MISSION_CLOCK", "mission_clock", 11, 1), ("TARGETS_LEFT", "targets_left", 12, 1),
    ]
    assert [(p.name, p.first) for p in wl.parts_mavlink[-5:]] == [
        ("HAZARD", 8), ("HOME_DX", 9), ("HOME_DY", 10), ("MSN_CLOCK", 11), ("TGT_LEFT", 12),
    ]
    d = wl.to_dict()
    assert d["home_vector"] is d["mission_clock"] is d["targets_left"] is True
    # one option alone: its own part only; with tilt the tilt inputs stay just before hazard
    one = wire.wire_layout(_layout("rescue", home_vector=False, targets_left=False))
    assert one.tilt and one.input_names[one.tilt_index:one.tilt_index + 3] == ("tilt_pitch", "tilt_roll", "hazard")
    assert [p.name for p in one.parts_can[-2:]] == ["HAZARD", "MISSION_CLOCK"] and one.clock_index == one.width - 1
    assert [p.name for p in one.parts_mavlink[-2:]] == ["HAZARD", "MSN_CLOCK"]


def test_frames_round_trip_through_cantools_with_the_rendered_dbc():
    wl = wire.wire_layout(_layout())
    w = CanWire(wl)
    db = cantools.database.load_string(w.dbc_text, database_format="dbc")
    home = db.get_message_by_name("HOME_VECTOR")
    assert home.frame_id == 0x125 and home.length == 8 and home.senders == ["SIM"]
    for sig in ("HOME_DX", "HOME_DY"):
        s = home.get_signal_by_name(sig)
        assert s.is_signed and s.length == 16 and s.scale == 2.0**-14
    for name, fid in (("MISSION_CLOCK", 0x126), ("TARGETS_LEFT", 0x127)):
        msg = db.get_message_by_name(name)
        s = msg.get_signal_by_name(name)
        assert msg.frame_id == fid and not s.is_signed and s.length == 16 and s.scale == 2.0**-15
    obs = np.zeros(wl.width)
    obs[wl.home_index:] = (0.25, -1.0, 0.5, 1.0 / 3.0)
    frames = dict(w.encode_sensors(obs, 300))
    data = frames[0x125]
    assert data[-1] == crc8(0x125, data[:-1])
    raw = db.decode_message(0x125, data, scaling=False)
    assert (raw["SEQ"], raw["HOME_DX"], raw["HOME_DY"]) == (300 & 0xFF, 4096, -16384)
    assert db.decode_message(0x126, frames[0x126], scaling=False)["MISSION_CLOCK"] == 16384
    assert db.decode_message(0x127, frames[0x127], scaling=False)["TARGETS_LEFT"] == 10923  # 1/3 at 2^-15
    assert w.decode_sensor(0x125, data).values == [0.25, -1.0]
    assert w.decode_sensor(0x127, frames[0x127]).values == [10923 / 32768]
    bad = bytearray(frames[0x126])
    bad[1] ^= 0x01
    with pytest.raises(Malformed):
        w.decode_sensor(0x126, bytes(bad))


def test_quantisation_saturates_and_nan_is_zero():
    wl = wire.wire_layout(_layout(goal_mode="vector"))
    k = wl.home_index
    for x, home, frac in ((2.0, 1.0, 1.0), (-3.0, -1.0, 0.0), (np.nan, 0.0, 0.0), (np.inf, 1.0, 1.0)):
        obs = np.full(wl.width, 0.5)
        obs[k:] = x
        q = quantise_observation_can(obs, wl)
        assert bits(q[k:]) == bits([home, home, frac, frac]), x


@pytest.mark.parametrize("scenario,kw", [("indoor", {}), ("rescue", {"goal_mode": "vector"}),
                                         ("inspection", {"mission_clock": False})])
def test_decode_of_encode_is_the_closed_form_on_both_buses_bit_for_bit(scenario, kw):
    from hil.core_model import CoreModel
    from hil.mavlink_link import MavlinkSimLink

    wl = wire.wire_layout(_layout(scenario, **kw))
    w = CanWire(wl)
    link = MavlinkSimLink(wl, wire.MavScales())
    rng = np.random.default_rng(5)
    try:
        for frame in range(1, 31):
            obs = rng.uniform(-0.2, 1.2, wl.width)
            obs[wl.compass_index:wl.compass_index + 2] = rng.uniform(-1, 1, 2)
            obs[wl.hazard_index + 1:] = rng.uniform(-1.2, 1.2, wl.onboard_width)
            assert bits(w.quantised_inputs(obs)) == bits(quantise_observation_can(obs, wl))
            model = CoreModel(wl.width, len(wl.parts_mavlink), 200, lambda x: [0.0, 0.0])
            for payload in link.sensor_payloads(obs, frame, 100 * frame):
                link.model_rx(model, payload)
            assert link.model_rx(model, link.sync_payload(frame, 100 * frame))
            assert bits(model.last_inputs) == bits(quantise_observation_mavlink(obs, wl))
            assert bits(model.last_inputs[wl.hazard_index + 1:]) == bits(
                [wire.f32(x) for x in obs[wl.hazard_index + 1:]])
    finally:
        link.close()


def test_header_and_link_sources_name_the_inputs():
    from hil.build import render_layout_sources

    wl = wire.wire_layout(_layout())
    src = render_layout_sources(wl, wire.MavScales())
    h = src["fw_layout.h"]
    for define, value in (("FW_HOME_INDEX", wl.home_index), ("FW_CLOCK_INDEX", wl.clock_index),
                          ("FW_LEFT_INDEX", wl.left_index), ("FW_HAZARD_INDEX", wl.hazard_index)):
        assert f"#define {define} {value}\n" in h
    for name in ("HOME_DX", "HOME_DY", "MSN_CLOCK", "TGT_LEFT"):
        assert f"#define FW_MAV_PART_{name} " in h
    for name in ("HOME_VECTOR", "MISSION_CLOCK", "TARGETS_LEFT"):
        assert f"ROVER_CAN_{name}_FRAME_ID" in src["link_can.c"] and f" {name}: 8 SIM" in src["rover_can.dbc"]
    plain = render_layout_sources(wire.wire_layout(_layout(home_vector=False, mission_clock=False,
                                                           targets_left=False)), wire.MavScales())
    for text in plain.values():
        assert "HOME" not in text and "MISSION_CLOCK" not in text and "TARGETS_LEFT" not in text


def test_on_board_inputs_out_of_place_are_refused():
    d = _layout()
    inputs = list(d["inputs"])
    inputs[-1], inputs[-2] = inputs[-2], inputs[-1]
    with pytest.raises(wire.WireError, match="after hazard come"):
        wire.wire_layout({**d, "inputs": inputs})
    inputs = list(d["inputs"])
    inputs[-5], inputs[-4] = inputs[-4], inputs[-5]  # hazard after home_dx
    with pytest.raises(wire.WireError, match="differs from the contract"):
        wire.wire_layout({**d, "inputs": inputs})


# ---- SITL episodes -------------------------------------------------------------------------------


def _bred(path: Path, scenario: str, seed: int, **layout_kw) -> Path:
    """A mutated seed genome of an on-board layout, every on-board input wired to both outputs
    (weights +-0.8) and tanh outputs (a relu output may sit at 0 and drive straight, so the home
    vector's lateral part would stay 0): an on-board input the firmware decoded wrongly moves the
    command."""
    import neat

    from sim.layout import make_layout
    from toolkit.bundle import ChampionBundle
    from toolkit.neat_config import config_from_text, render_config

    layout = make_layout(scenario, lidar_sectors=4, **layout_kw).to_dict()
    names = [spec["name"] for spec in layout["inputs"]]
    text = render_config(scenario, num_inputs=len(names), pop_size=4)
    config = config_from_text(text)
    genome = sorted(neat.Population(config, seed=seed).population.values(), key=lambda g: g.key)[0]
    state = random.getstate()
    random.seed(seed)
    for _ in range(25):
        genome.mutate(config.genome_config)
    gc = config.genome_config
    for out_key in gc.output_keys[:2]:
        genome.nodes[out_key].activation = "tanh"
    for name in (n for n in names if n in ONBOARD):
        for out_key, weight in zip(gc.output_keys[:2], (0.8, -0.8), strict=True):
            key = (-(names.index(name) + 1), out_key)
            if key not in genome.connections:
                innovation = gc.innovation_tracker.get_innovation_number(key[0], key[1], "add_connection")
                genome.connections[key] = genome.create_connection(gc, key[0], key[1], innovation)
            genome.connections[key].weight = weight
            genome.connections[key].enabled = True
    random.setstate(state)
    ChampionBundle(genome, text, layout, scenario, seed, 0.0).save(path)
    return path


@pytest.fixture(scope="module")
def onboard_champions(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("champion_onboard")
    return {
        "indoor": _bred(root / "indoor.pkl", "indoor", 6, home_vector=True, mission_clock=True, targets_left=True),
        "rescue": _bred(root / "rescue.pkl", "rescue", 11, goal_mode="vector", home_vector=True, targets_left=True),
    }


@pytest.mark.parametrize("bus", ["can", "mavlink"])
@pytest.mark.parametrize("scenario", ["indoor", "rescue"])
def test_sitl_of_an_on_board_layout_is_bit_identical(onboard_champions, build_root, bus, scenario):
    from toolkit.controllers import controller_from_source

    ctrl = controller_from_source(onboard_champions[scenario])
    assert ctrl.layout["inputs"][-1]["name"] == "targets_left"
    r = run_sitl(ctrl, SitlOptions(build_root=build_root, bus=bus, steps=60, seed=1))
    assert r["error"] is None, r["error"]
    assert r["first_mismatch"] is None, r["first_mismatch"]
    assert r["compared_steps"] == r["steps"] > 20 and r["bit_identical"] is True
    assert r["inprocess"]["trajectory_identical"] and r["inprocess"]["actions_identical"]
    assert r["inprocess"]["fitness_identical"] and r["modes"]["FRESH"] == r["steps"]
    assert not r["firmware_crashed"] and r["firmware_exit_status"] == 0
    layout = r["layout"]
    assert layout["home_vector"] is True and layout["targets_left"] is True
    assert layout.get("mission_clock", False) is (scenario == "indoor")
    n_lidar = -(-4 // 3)  # 4 sectors: two LIDAR frames (CAN), one OBSTACLE_DISTANCE (MAVLink)
    onboard_can = 2 + (scenario == "indoor")
    goal_parts = 1
    tilt_can = scenario == "rescue"
    assert layout["can_parts"] == n_lidar + 1 + goal_parts + tilt_can + 1 + onboard_can
    assert layout["mavlink_parts"] == 1 + 1 + (1 if scenario == "indoor" else 2) + 1 + onboard_can + 1
