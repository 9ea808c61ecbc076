"""Honest SITL reports (issue 20): every requested fault is judged on its own window, a fault the
run never reached says so, a field that means nothing for a run is absent, the episode is the one
the champion was trained on, and the wire's timestamps are the ones other tools expect (MAVLink
signing per the spec, absolute CAN log times through can-utils and python-can)."""

from __future__ import annotations

import dataclasses
import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.sitl import LOCKSTEP_LOG_EPOCH_S, SitlOptions, make_env, run_sitl
from toolkit.controllers import controller_from_source

REPO = Path(__file__).resolve().parents[2]
FAILSAFE_KEYS = (
    "failsafe_within_deadline",
    "stopped_in_failsafe",
    "control_resumed",
    "stopped_while_firmware_down",
    "fault_verdict",
)


def sitl(ctrl, build_root, *faults: str, **kw) -> dict:
    r = run_sitl(ctrl, SitlOptions(build_root=build_root, faults=list(faults), seed=1, **kw))
    assert r["error"] is None and not r["firmware_crashed"] and r["first_mismatch"] is None, r
    json.dumps(r)
    return r


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "sitl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def test_no_fault_run_carries_no_failsafe_verdicts(controller, build_root):
    r = sitl(controller, build_root, steps=30)
    assert r["faults"] == [] and r["failsafe_events"] == []
    for key in FAILSAFE_KEYS:
        assert key not in r, key  # nothing was tested, so nothing "passed"
    assert r["bit_identical"]


def test_a_fault_after_the_end_of_the_episode_is_not_exercised(controller, build_root):
    short = dataclasses.replace(controller, max_time_s=3.0)  # the episode ends after 30 steps
    r = sitl(short, build_root, "kill@50-60", "dup:0@0-10", "stop@100-150", steps=400)
    assert r["steps"] == 30 and r["firmware_kills"] == 0 and r["firmware_starts"] == 1
    kill, dup, stop = r["faults"]
    assert kill["requested"] == "kill@50-60" and kill["verdict"] == "not exercised"
    assert kill["exercised"] == {"steps": 0, "killed": False} and "effect" not in kill
    assert dup["verdict"] == "not exercised" and dup["exercised"] == {"steps": 10, "frames": 0}
    assert stop["verdict"] == "not exercised" and "before the stop at step 100" in stop["why"][0]
    assert r["fault_verdict"] == "not exercised"
    for key in ("control_resumed", "stopped_while_firmware_down", "stopped_in_failsafe"):
        assert key not in r, key


def test_a_run_ending_inside_a_kill_window_claims_no_resumed_control(controller, build_root):
    """`kill@50-100` and the run over at step 96: the kill happened, the restart never did."""
    r = sitl(controller, build_root, "kill@50-100", steps=96, episodes=10**6)
    assert r["steps"] == 96 and r["firmware_kills"] == 1 and r["firmware_starts"] == 1
    (kill,) = r["faults"]
    assert kill["verdict"] == "incomplete" and "inside the window" in kill["why"][0]
    assert kill["exercised"] == {"steps": 46, "killed": True, "restarted": False}
    assert kill["effect"]["stopped_while_firmware_down"] is True
    assert "control_resumed" not in kill["effect"] and "control_resumed" not in r
    assert r["stopped_while_firmware_down"] is True and r["fault_verdict"] == "incomplete"


def test_two_kill_windows_are_judged_each_with_its_own_grace(controller, build_root):
    r = sitl(controller, build_root, "kill@10-20", "kill@40-50", steps=70, episodes=10**6)
    assert r["firmware_kills"] == 2 and r["firmware_starts"] == 3
    for rec, end in zip(r["faults"], (20, 50), strict=True):
        assert rec["verdict"] == "pass", rec
        assert rec["exercised"] == {"steps": 10, "killed": True, "restarted": True}
        eff = rec["effect"]
        assert eff["stopped_while_firmware_down"] is True and eff["control_resumed"] is True
        assert eff["resumed_at_step"] == end and eff["resume_latency_ms"] == 0
        assert eff["rover_stopped_after_ms"] == 200  # the rover side's deadline after its own kill
    assert r["control_resumed"] is True and r["stopped_while_firmware_down"] is True
    assert r["fault_verdict"] == "pass"


def test_two_stop_windows_each_fail_safe_at_the_deadline_and_resume(controller, build_root):
    r = sitl(controller, build_root, "stop@10-20", "stop@40-50", steps=70, episodes=10**6)
    assert r["failsafe_events"] == [[11, 20], [41, 50]]
    for rec, start, end in zip(r["faults"], (10, 40), (20, 50), strict=True):
        assert rec["verdict"] == "pass", rec
        eff = rec["effect"]
        assert eff["failsafe_expected_at_step"] == start + 1 and eff["failsafe_entered"] is True
        assert eff["failsafe_latency_ms"] == [200] and eff["stopped_in_failsafe"] is True
        assert eff["control_resumed"] is True and eff["resumed_at_step"] == end
        assert rec["exercised"]["steps"] == 10 and rec["exercised"]["frames"] > 0


def test_require_faults_fails_when_a_fault_never_fired(champion_path, tmp_path):
    report = tmp_path / "r.json"
    args = [
        str(champion_path),
        "--max-time",
        "3",
        "--steps",
        "400",
        "--fault",
        "stop@100-150",
        "--fault",
        "kill@200-230",
        "--report",
        str(report),
    ]
    proc = cli(*args)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # honest report, but not asked to insist
    r = json.loads(report.read_text())
    assert [f["verdict"] for f in r["faults"]] == ["not exercised", "not exercised"]
    assert r["episode"]["max_time_s"] == 3.0 and r["episode"]["max_time_from"] == "--max-time"
    assert json.loads(proc.stdout)["faults"] == {
        "stop@100-150": "not exercised",
        "kill@200-230": "not exercised",
    }
    proc = cli(*args, "--require-faults")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    proc = cli(str(champion_path), "--steps", "40", "--fault", "stop@10-20", "--require-faults")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_rescue_champion_runs_its_trained_episode_length(build_root):
    path = REPO / "champions" / "rescue.pkl"
    if not path.exists():
        pytest.skip("champions/rescue.pkl is not shipped in this checkout")
    from toolkit.bundle import ChampionBundle

    trained = ChampionBundle.load(path).trained_max_time_s
    assert trained == 600.0  # the task limit indoors is 300 s: the old default cut it in half
    ctrl = controller_from_source(path)
    assert ctrl.max_time_s == trained and ctrl.control_dt == 0.1
    opts = SitlOptions(build_root=build_root, steps=5)
    env = make_env(ctrl, opts)
    try:
        assert env.unwrapped.max_time_s == trained
    finally:
        env.close()
    r = run_sitl(ctrl, opts)
    assert r["episode"] == {
        "max_time_s": 600.0,
        "max_time_from": "bundle",
        "control_dt_s": 0.1,
        "control_dt_from": "bundle",
    }
    assert r["bit_identical"]


def test_episode_flags_override_the_bundle_and_the_report_says_so(controller, build_root):
    r = run_sitl(controller, SitlOptions(build_root=build_root, max_time_s=3.0, control_dt=0.2))
    assert r["steps"] == 15 and r["episodes"][0]["steps"] == 15  # 3 s at 0.2 s
    assert r["episode"]["max_time_from"] == "--max-time" and r["episode"]["control_dt_from"] == "--control-dt"
    assert r["inprocess"]["trajectory_identical"] and r["bit_identical"]  # the same episode in process


@pytest.fixture
def default_gcs(monkeypatch):
    """A ground station as pymavlink users make one: MAVLink 2, setup_signing(key) with its defaults
    (initial_timestamp = the current time)."""
    from pymavlink import mavutil

    from hil.mavlink_link import SITL_KEY

    before = getattr(mavutil, "current_dialect", "ardupilotmega")
    monkeypatch.setenv("MAVLINK20", "1")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    gcs.setup_signing(SITL_KEY)
    yield port, gcs
    gcs.close()
    monkeypatch.delenv("MAVLINK20")
    mavutil.set_dialect(before)


def test_signed_mavlink_is_accepted_by_a_default_pymavlink_receiver(controller, build_root, default_gcs):
    from pymavlink.dialects.v20 import common as mav2

    from hil.mavlink_link import SITL_KEY

    port, gcs = default_gcs
    # the old scheme, timestamps from 1, is what such a receiver refuses: the check means something
    old = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    old.signing.secret_key, old.signing.link_id, old.signing.timestamp = SITL_KEY, 1, 1
    old.signing.sign_outgoing = True
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(old.heartbeat_encode(10, 8, 0, 0, 0).pack(old), ("127.0.0.1", port))
    time.sleep(0.05)
    m = gcs.recv_match(blocking=False)
    assert m is not None and m.get_type() == "BAD_DATA" and gcs.mav.signing.badsig_count == 1

    # a kill in the middle: the restarted firmware's clock goes on past the last timestamp seen
    r = sitl(controller, build_root, "kill@10-15", bus="mavlink", sign=True, gcs_port=port, steps=30)
    assert r["fault_verdict"] == "pass" and r["signed_messages_received"] >= 8 * 25
    assert r["signing"]["timestamp_units"] == "10 us since 2015-01-01 00:00:00 UTC"
    types: dict[str, int] = {}
    signed = 0
    while (m := gcs.recv_match(blocking=False)) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
        signed += bool(m.get_signed())
    assert "BAD_DATA" not in types and gcs.mav.signing.badsig_count == 1  # only the old-scheme packet
    assert types["SET_POSITION_TARGET_LOCAL_NED"] == 25 and signed == sum(types.values())
    assert gcs.mav.signing.goodsig_count == signed


def test_signed_runs_stay_deterministic(controller, build_root):
    """The signing clock starts from the wall clock, yet nothing in the report depends on it."""
    a, b = (sitl(controller, build_root, "drop:0.05", bus="mavlink", sign=True, steps=40) for _ in range(2))
    for r in (a, b):
        r.pop("wall_s"), r.pop("steps_per_s")
    assert a == b


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils (log2asc) not installed")
def test_candump_log_times_survive_log2asc_and_python_can(controller, build_root, tmp_path):
    log, asc = tmp_path / "run.log", tmp_path / "run.asc"
    r = sitl(controller, build_root, steps=25, log=str(log))
    frames = list(can.LogReader(str(log)))
    assert len(frames) == r["frames_sent"] + r["frames_received"]
    times = [m.timestamp for m in frames]
    assert times[0] == LOCKSTEP_LOG_EPOCH_S  # absolute, and the same for every lockstep run
    assert times[-1] == pytest.approx(LOCKSTEP_LOG_EPOCH_S + 2.4, abs=1e-6)  # step 24 at 2.4 s
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "udp_vcan"], check=True, timeout=30)
    rows = [ln.split() for ln in asc.read_text().splitlines() if " d " in ln]
    assert len(rows) == len(frames)
    for row, msg, t in zip(rows, frames, times, strict=True):
        assert float(row[0]) == pytest.approx(t - times[0], abs=1e-6)  # every frame keeps its time
        assert int(row[2], 16) == msg.arbitration_id


def test_logs_of_one_lockstep_seed_are_identical(controller, build_root, tmp_path):
    paths = [tmp_path / f"run{i}.log" for i in range(2)]
    for p in paths:
        sitl(controller, build_root, "drop:0.1", steps=20, log=str(p))
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_realtime_logs_carry_the_real_time(controller, build_root, tmp_path):
    log = tmp_path / "rt.log"
    t0 = time.time()
    sitl(controller, build_root, steps=5, log=str(log), realtime=True, compare_inprocess=False)
    first = next(iter(can.LogReader(str(log)))).timestamp
    assert t0 - 1 <= first <= time.time()


def test_tlog_times_are_absolute(controller, build_root, tmp_path):
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    sitl(controller, build_root, bus="mavlink", steps=10, log=str(tlog))
    m = mavutil.mavlink_connection(str(tlog)).recv_match()
    assert m is not None and m._timestamp == LOCKSTEP_LOG_EPOCH_S


def test_realtime_signing_runs_on_the_wall_clock(controller, build_root, default_gcs):
    """--realtime: the firmware's signing clock is start + wall time since boot (as on a board)."""
    port, gcs = default_gcs
    r = sitl(
        controller,
        build_root,
        bus="mavlink",
        sign=True,
        gcs_port=port,
        steps=8,
        realtime=True,
        compare_inprocess=False,
    )
    assert r["signing"]["clock"] == "wall" and r["signed_messages_received"] >= 8 * 8
    msgs = []
    while (m := gcs.recv_match(blocking=False)) is not None:
        msgs.append(m)
    assert msgs and all(m.get_signed() for m in msgs) and gcs.mav.signing.badsig_count == 0


def test_a_failsafe_still_running_when_the_run_ends_inside_its_window_has_no_outcome(controller, build_root):
    """`delay:300@20`: every sensor set stale from step 20 to the end: failsafe at 21, never left,
    and rightly so; `delay:300@20-30`: the same failsafe, left again when data is fresh."""
    r = sitl(controller, build_root, "delay:300@20", steps=40, episodes=10**6)
    (rec,) = r["faults"]
    assert rec["verdict"] == "pass", rec
    assert rec["effect"]["failsafe_events"] == [[21, None]] and "control_resumed" not in rec["effect"]
    assert "control_resumed" not in r and r["stopped_in_failsafe"] is True
    r = sitl(controller, build_root, "delay:300@20-30", steps=40, episodes=10**6)
    (rec,) = r["faults"]
    assert rec["verdict"] == "pass" and rec["effect"]["control_resumed"] is True, rec
    assert rec["exercised"]["frames"] > 0 and r["control_resumed"] is True
