import json

import numpy as np
import pytest

from sim.layout import SensorLayout, lidar_meaning_differences, make_layout, per_target_twin


@pytest.mark.parametrize(
    ("sectors", "goal_mode", "width"),
    [(16, "beacons", 16 + 2 + 10 + 1), (None, "beacons", 720 + 2 + 10 + 1), (8, "vector", 8 + 2 + 2 + 1)],
)
def test_width_and_order(sectors, goal_mode, width):
    layout = make_layout("indoor", lidar_sectors=sectors, goal_mode=goal_mode)
    assert layout.width == width
    names = layout.names
    lidar = layout.lidar_width
    assert all(n.startswith("sector_" if sectors else "lidar_") for n in names[:lidar])
    assert names[lidar:lidar + 2] == ("heading_sin", "heading_cos")
    assert names[-1] == "hazard"
    if goal_mode == "beacons":
        assert names[lidar + 2:lidar + 4] == ("target0_left", "target0_right")
        assert names[-2] == "target4_right"
    else:
        assert names[lidar + 2:lidar + 4] == ("goal_dx", "goal_dy")


def test_dict_round_trip_through_json():
    layout = make_layout("indoor", lidar_sectors=12, goal_mode="vector")
    data = json.loads(json.dumps(layout.to_dict()))
    assert SensorLayout.from_dict(data) == layout
    assert make_layout(lidar_sectors=None).to_dict()["lidar_sectors"] is None


def test_ranges_and_outdoor_range():
    layout = make_layout()
    assert layout.lidar_range_m == 10.0
    assert make_layout("outdoor").lidar_range_m == 20.0
    for spec in layout.inputs:
        expected = (-1.0, 1.0) if spec.name.startswith("heading") else (0.0, 1.0)
        assert (spec.low, spec.high) == expected


def test_rejects_bad_options():
    with pytest.raises(ValueError):
        make_layout(goal_mode="compass")
    with pytest.raises(ValueError):
        make_layout(lidar_sectors=0)


def test_lidar_range_is_a_layout_option_named_in_the_layout():
    layout = make_layout("inspection", lidar_sectors=4, goal_mode="vector", lidar_range_m=5.0)
    assert layout.lidar_range_m == 5.0 and layout.name == "inspection-s4-5m-vector-tilt"
    assert layout.inputs[0].unit == "fraction of 5 m"
    assert SensorLayout.from_dict(json.loads(json.dumps(layout.to_dict()))) == layout
    # the scenario's own range given explicitly is the default layout, name and all
    assert make_layout("inspection", 4, "vector", lidar_range_m=20.0) == make_layout("inspection", 4, "vector")
    assert make_layout(lidar_range_m=4).name == "indoor-s16-4m-beacons"
    for bad in (0.0, -3.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lidar_range_m must be a positive number of metres"):
            make_layout("rescue", lidar_range_m=bad)


def test_proximity_encoding_is_named_and_round_trips_and_range_layouts_are_unchanged():
    prox = make_layout("inspection", 4, "vector", lidar_range_m=1.5, lidar_encoding="proximity")
    assert prox.proximity and prox.name == "inspection-s4-1.5m-prox-vector-tilt"
    assert prox.inputs[0].unit == "1 - fraction of 1.5 m"
    data = json.loads(json.dumps(prox.to_dict()))
    assert data["lidar_encoding"] == "proximity" and SensorLayout.from_dict(data) == prox
    # a range layout's dict has no new key, so every bundle made before the option is unchanged
    plain = make_layout("inspection", 4, "vector").to_dict()
    assert "lidar_encoding" not in plain and SensorLayout.from_dict(plain).lidar_encoding == "range"
    # the encoding is exact at both ends and decodes back to metres
    values = prox.encode_lidar(np.array([0.0, 0.75, 1.5]))
    assert values.tolist() == [1.0, 0.5, 0.0]
    assert prox.decode_lidar(values).tolist() == [0.0, 0.75, 1.5]
    for bad in ("inverse", None):
        with pytest.raises(ValueError, match="lidar_encoding must be one of"):
            make_layout(lidar_encoding=bad)
        with pytest.raises(ValueError, match="lidar_encoding must be one of"):
            SensorLayout.from_dict({**plain, "lidar_encoding": bad})


def test_lidar_meaning_differences_names_range_and_encoding_with_their_defaults():
    plain = make_layout("inspection", 4, "vector").to_dict()
    short = make_layout("inspection", 4, "vector", lidar_range_m=1.5).to_dict()
    prox = make_layout("inspection", 4, "vector", lidar_range_m=1.5, lidar_encoding="proximity").to_dict()
    assert lidar_meaning_differences(plain, dict(plain)) == {}
    assert lidar_meaning_differences(plain, short) == {"lidar_range_m": (20.0, 1.5)}
    assert lidar_meaning_differences(short, prox) == {"lidar_encoding": ("range", "proximity")}
    assert lidar_meaning_differences(plain, prox) == {"lidar_range_m": (20.0, 1.5),
                                                      "lidar_encoding": ("range", "proximity")}
    # a dict without the keys (a bare layout) reads as no range and the range encoding
    assert lidar_meaning_differences({}, plain) == {"lidar_range_m": (None, 20.0)}
    assert lidar_meaning_differences({"lidar_encoding": "range"}, {}) == {}


def test_pooled_beacons_layout_its_dict_and_its_per_target_twin():
    pooled = make_layout("rescue", 16, "beacons", lidar_range_m=3, lidar_encoding="proximity", pooled_beacons=True)
    plain = make_layout("rescue", 16, "beacons", lidar_range_m=3, lidar_encoding="proximity")
    assert pooled.name == "rescue-s16-3m-prox-beacons-pooled-tilt" and pooled.pooled_beacons
    assert pooled.num_targets == 1 and pooled.width == plain.width - 6
    assert [n for n in pooled.names if "beacon" in n or n.startswith("target")] == ["beacon_left", "beacon_right"]
    data = pooled.to_dict()
    assert data["pooled_beacons"] is True and SensorLayout.from_dict(json.loads(json.dumps(data))) == pooled
    assert "pooled_beacons" not in plain.to_dict()  # layouts without the option write what they always wrote
    assert SensorLayout.from_dict(plain.to_dict()).pooled_beacons is False
    assert per_target_twin(pooled) == plain and per_target_twin(plain) is plain
    with pytest.raises(ValueError, match="needs goal_mode 'beacons'"):
        make_layout("rescue", 4, "vector", pooled_beacons=True)
