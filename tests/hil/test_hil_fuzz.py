"""Bounded libFuzzer runs of the firmware's frame decoding (CAN and MAVLink) from the committed
corpus: no crash, no sanitizer report. `make fuzz` runs the same harness for longer."""

from __future__ import annotations

import shutil

import pytest

from hil import wire
from hil.build import build_firmware
from hil.fuzz import CORPUS, build_fuzzer, run_fuzzer

pytestmark = pytest.mark.skipif(shutil.which("clang") is None, reason="libFuzzer needs clang")


@pytest.mark.parametrize("bus", ["can", "mavlink"])
@pytest.mark.parametrize("which", ["shipped", "tilt_proximity"])
def test_bounded_fuzz_run_is_clean(controller, breed_champion, build_root, tmp_path, bus, which):
    """The shipped champion's layout, and a field layout with the tilt decode paths (CAN TILT
    frame, ATTITUDE pitch/roll) and proximity LIDAR inputs."""
    if which == "tilt_proximity":
        from toolkit.controllers import controller_from_source

        path = breed_champion(tmp_path / "tilt.pkl", seed=4, lidar_sectors=4, goal_mode="vector",
                              scenario="inspection", lidar_range_m=1.5, lidar_encoding="proximity")
        controller = controller_from_source(path)
        assert wire.wire_layout(controller.layout).tilt
    assert sorted(p.name for p in (CORPUS / bus).iterdir()), "the seed corpus is committed"
    wl = wire.wire_layout(controller.layout)
    fw = build_firmware(controller.sources, wl, bus, build_root=build_root)
    exe = build_fuzzer(fw, tmp_path / "bin")
    res = run_fuzzer(exe, bus, seconds=3, workdir=tmp_path / "work")
    assert res.ok, res.tail
    assert res.runs > 1000
    assert not list((tmp_path / "work").glob("crash-*"))
