"""SITL episodes of the champion over CAN and MAVLink: bit for bit against neat-python, and the
whole episode identical to the in-process run that models the bus quantisation."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import can
import pytest

from hil.sitl import SitlOptions, run_sitl
from toolkit.controllers import controller_from_source

STEPS = 120
REPO = Path(__file__).resolve().parents[2]


def opts(build_root, **kw) -> SitlOptions:
    return SitlOptions(build_root=build_root, **{"steps": STEPS, "seed": 0, **kw})


def assert_identical(r: dict) -> None:
    assert r["error"] is None, r["error"]
    assert r["first_mismatch"] is None, r["first_mismatch"]
    assert r["compared_steps"] == r["steps"] > 20
    assert r["inprocess"]["trajectory_identical"] and r["inprocess"]["actions_identical"]
    assert r["inprocess"]["fitness_identical"] and r["fitness"] == r["inprocess"]["fitness"]
    assert r["bit_identical"] is True
    assert not r["firmware_crashed"] and r["firmware_exit_status"] == 0


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_sitl_matches_in_process_bit_for_bit(controller, build_root, bus):
    r = run_sitl(controller, opts(build_root, bus=bus))
    assert_identical(r)
    assert r["modes"]["FRESH"] == r["steps"]
    assert r["frames_dropped"] == 0 and r["failsafe_events"] == []
    json.dumps(r)  # the report is plain JSON


def test_back_to_back_episodes_are_seen_as_simulator_restarts(controller, build_root):
    """Frame counter back to 1 on one firmware process = the simulator restarted: reset, go on."""
    import dataclasses

    short = dataclasses.replace(controller, max_time_s=4.0)  # episodes of at most 40 steps
    r = run_sitl(short, opts(build_root, steps=200, episodes=3))
    json.dumps(r)
    assert r["error"] is None and r["first_mismatch"] is None and r["reply_timeouts"] == 0
    assert len(r["episodes"]) == 3 and sum(e["steps"] for e in r["episodes"]) == r["steps"]
    assert r["firmware_counters"]["restarts"] == 2 and r["firmware_starts"] == 1


def test_can_fd_frames(controller, build_root):
    r = run_sitl(controller, opts(build_root, fd=True, steps=60))
    assert_identical(r)
    assert r["layout"]["can_parts"] == 4  # one 64-byte LIDAR frame carries all 16 sectors


def test_recurrent_champion_over_both_buses(recurrent_champion_path, build_root):
    ctrl = controller_from_source(recurrent_champion_path)
    for bus in ("can", "mavlink"):
        assert_identical(run_sitl(ctrl, opts(build_root, bus=bus, steps=80)))


@pytest.mark.parametrize("bus,fd", [("can", True), ("mavlink", False)])
def test_full_720_ray_layout(full_lidar_champion_path, build_root, bus, fd):
    ctrl = controller_from_source(full_lidar_champion_path)
    r = run_sitl(ctrl, opts(build_root, bus=bus, fd=fd, steps=25))
    assert_identical(r)
    assert r["layout"]["n_lidar"] == 720
    assert r["layout"]["mavlink_parts"] == 10 + 3 and r["layout"]["can_parts"] == (24 if fd else 240) + 3


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_goal_vector_layout(vector_champion_path, build_root, bus):
    ctrl = controller_from_source(vector_champion_path)
    assert ctrl.layout["goal_mode"] == "vector"
    assert_identical(run_sitl(ctrl, opts(build_root, bus=bus, steps=40)))


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_short_lidar_range_layout(short_range_champion_path, build_root, bus):
    ctrl = controller_from_source(short_range_champion_path)
    r = run_sitl(ctrl, opts(build_root, bus=bus, steps=40))
    assert_identical(r)
    assert r["layout"]["lidar_range_mm"] == 4000


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_proximity_encoded_layout(proximity_champion_path, build_root, bus):
    ctrl = controller_from_source(proximity_champion_path)
    r = run_sitl(ctrl, opts(build_root, bus=bus, steps=40))
    assert_identical(r)
    assert r["layout"]["lidar_encoding"] == "proximity" and r["layout"]["lidar_range_mm"] == 4000


@pytest.mark.parametrize("bus", ["can", "mavlink"])
@pytest.mark.parametrize("champion", ["tilt_vector_champion_path", "tilt_beacons_champion_path"])
def test_field_tilt_layout(request, build_root, bus, champion):
    """The field layouts' tilt inputs: CAN TILT frame, MAVLink ATTITUDE.pitch/roll, bit for bit."""
    ctrl = controller_from_source(request.getfixturevalue(champion))
    assert ctrl.scenario in ("inspection", "rescue") and ctrl.layout["name"].endswith("-tilt")
    r = run_sitl(ctrl, opts(build_root, bus=bus, steps=40))
    assert_identical(r)
    assert r["scenario"] == ctrl.scenario and r["layout"]["tilt"] is True
    assert r["modes"]["FRESH"] == r["steps"]
    n_lidar_frames = -(-r["layout"]["n_lidar"] // 3)
    # CAN: one more part (TILT); MAVLink: the same parts, ATTITUDE carries the tilt too
    assert r["layout"]["can_parts"] == n_lidar_frames + 4
    assert r["layout"]["mavlink_parts"] == (4 if ctrl.layout["goal_mode"] == "vector" else 3) + 1


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_pooled_beacons_layout(pooled_beacons_champion_path, build_root, bus):
    """`--pooled-beacons`: the pair travels as a one-target beacon layout (BEACONS frame / message), bit for bit."""
    ctrl = controller_from_source(pooled_beacons_champion_path)
    assert ctrl.layout["pooled_beacons"] is True and ctrl.layout["num_targets"] == 1
    r = run_sitl(ctrl, opts(build_root, bus=bus, steps=40))
    assert_identical(r)
    assert r["layout"]["num_targets"] == 1 and r["layout"]["lidar_encoding"] == "proximity"


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_firmware_builds_pedantic_clean(controller, tmp_path, cc):
    from hil import wire
    from hil.build import build_firmware

    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    for bus in ("can", "mavlink"):
        fw = build_firmware(
            controller.sources,
            wire.wire_layout(controller.layout),
            bus,
            cc=cc,
            extra_cflags=("-Wpedantic",),
            build_root=tmp_path,
        )
        assert fw.exe.exists()


def test_realtime_mode_paces_at_wall_clock(controller, build_root):
    r = run_sitl(controller, opts(build_root, steps=15, realtime=True, compare_inprocess=False))
    assert r["error"] is None and not r["firmware_crashed"] and r["steps"] == 15
    assert r["wall_s"] >= 1.4  # 15 steps of 100 ms simulated time


def test_mavlink_tlog_reads_back_with_pymavlink(controller, build_root, tmp_path):
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    r = run_sitl(controller, opts(build_root, bus="mavlink", steps=25, log=str(tlog)))
    assert_identical(r)
    log = mavutil.mavlink_connection(str(tlog))
    types: dict[str, int] = {}
    while (m := log.recv_match()) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types["SET_POSITION_TARGET_LOCAL_NED"] == 25 and types["OBSTACLE_DISTANCE"] == 25
    assert types["HEARTBEAT"] >= 2  # both directions


def test_mavlink_signing_with_fixed_key(controller, build_root):
    r = run_sitl(controller, opts(build_root, bus="mavlink", sign=True, steps=60))
    assert_identical(r)
    assert r["signed_messages_received"] >= 8 * r["steps"]  # every reply message carries a signature


def test_cli_writes_report_and_a_candump_log_the_dbc_decodes(champion_path, tmp_path):
    report, log = tmp_path / "report.json", tmp_path / "bus.log"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "toolkit.cli",
            "sitl",
            str(champion_path),
            "--bus",
            "can",
            "--steps",
            "40",
            "--report",
            str(report),
            "--log",
            str(log),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(report.read_text())
    for key in (
        "bit_identical",
        "steps",
        "frames_sent",
        "frames_dropped",
        "failsafe_events",
        "fitness",
        "success",
    ):
        assert key in r
    assert r["bit_identical"] and r["steps"] == 40
    frames = list(can.LogReader(str(log)))
    assert len(frames) == r["frames_sent"] + r["frames_received"]
    import cantools

    db = cantools.database.load_file(str(__import__("pathlib").Path(r["firmware"]).parent / "rover_can.dbc"))
    names = {db.get_message_by_frame_id(m.arbitration_id).name for m in frames}
    assert {"SIM_SYNC", "LIDAR_0", "COMMAND", "STATUS", "COUNTERS"} <= names
    cmd = next(m for m in frames if m.arbitration_id == db.get_message_by_name("COMMAND").frame_id)
    assert set(db.decode_message(cmd.arbitration_id, bytes(cmd.data))) >= {"V", "OMEGA", "MODE"}


@pytest.mark.parametrize("name,bus", [("rescue", "can"), ("inspection", "mavlink")])
def test_cli_runs_the_shipped_field_champions(name, bus, tmp_path):
    """`toolkit sitl champions/<field>.pkl`: the tilt layouts of the shipped champions go over the wire."""
    path = REPO / "champions" / f"{name}.pkl"
    if not path.exists():
        pytest.skip(f"{path} is not shipped in this checkout")
    report = tmp_path / "report.json"
    proc = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "sitl", str(path), "--bus", bus, "--steps", "30",
         "--report", str(report)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(report.read_text())
    assert r["bit_identical"] and r["steps"] == 30 and r["scenario"] == name
    assert r["episode"]["max_time_s"] == 600.0 and r["episode"]["max_time_from"] == "bundle"  # as trained
    assert r["layout"]["tilt"] is True and r["layout"]["name"].endswith("-tilt")


@pytest.mark.parametrize("targets,bus,limit", [(25, "can", "24"), (16, "mavlink", "15")])
def test_cli_refuses_a_layout_the_wire_cannot_carry(breed_champion, tmp_path, targets, bus, limit):
    """A usage error with one line and exit status 2, before any firmware is built: no traceback."""
    path = breed_champion(tmp_path / "wide.pkl", lidar_sectors=4, num_targets=targets)
    proc = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "sitl", str(path), "--bus", bus, "--steps", "5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert f"at most {limit} targets" in proc.stderr and "cannot go over the SITL wire" in proc.stderr


def test_cli_rejects_a_bad_fault_spec(champion_path):
    proc = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "sitl", str(champion_path), "--fault", "explode:1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "unknown fault" in proc.stderr


def _has_socketcan(channel: str) -> bool:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind((channel,))
        s.close()
        return True
    except (AttributeError, OSError):
        return False


@pytest.mark.skipif(
    not _has_socketcan("vcan0"), reason="no SocketCAN vcan0 on this machine (no kernel modules)"
)
def test_socketcan_vcan0(controller, build_root):
    assert_identical(run_sitl(controller, opts(build_root, channel="vcan0", steps=60)))


@pytest.mark.skipif(
    not all(shutil.which(t) for t in ("log2asc", "asc2log")), reason="can-utils not installed"
)
def test_can_utils_read_our_logs(controller, build_root, tmp_path):
    """Tools nobody here wrote (can-utils) accept the candump .log and the .asc the harness writes."""
    for suffix in (".log", ".asc"):
        path = tmp_path / f"run{suffix}"
        r = run_sitl(controller, opts(build_root, steps=25, log=str(path)))
        assert_identical(r)
        total = r["frames_sent"] + r["frames_received"]
        if suffix == ".log":
            out = tmp_path / "conv.asc"
            subprocess.run(["log2asc", "-I", str(path), "-O", str(out), "udp_vcan"], check=True, timeout=30)
            lines = [ln for ln in out.read_text().splitlines() if " d " in ln]
        else:
            out = tmp_path / "conv.log"
            subprocess.run(
                ["asc2log", "-I", str(path), "-O", str(out)], check=True, timeout=30, capture_output=True
            )
            lines = [ln for ln in out.read_text().splitlines() if "#" in ln]
        assert len(lines) == total
        assert any(" 80 " in ln or " 080#" in ln or "080#" in ln for ln in lines)  # COMMAND frames
