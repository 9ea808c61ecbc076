"""Each fault kind, with its assertion: failsafe within the deadline (simulated time), the rover
stops, the firmware never crashes, control resumes, and the harness ends with a report."""

from __future__ import annotations

import pytest

from hil.faults import FaultSpecError, parse_faults
from hil.sitl import SitlOptions, run_sitl

DEADLINE = 200


def run(controller, build_root, bus: str, *faults: str, steps: int = 100) -> dict:
    r = run_sitl(
        controller,
        SitlOptions(
            bus=bus,
            steps=steps,
            seed=1,
            faults=list(faults),
            build_root=build_root,
            deadline_ms=DEADLINE,
            reply_timeout_s=2.0,
            episodes=10**6,  # a collision ends an episode, not the run: always `steps` steps
        ),
    )
    assert r["error"] is None, r["error"]
    assert r["steps"] == steps
    assert not r["firmware_crashed"], r["firmware_crash_status"]
    assert r["reply_timeouts"] == 0  # lockstep never stalled waiting for an answer that was due
    # every answer the firmware gave, mode, command and counters, is what the model of the
    # firmware driven by the reference network predicted from the frames actually delivered
    assert r["first_mismatch"] is None, r["first_mismatch"]
    assert r["failsafe_within_deadline"] and r.get("stopped_in_failsafe", True)
    assert r["fault_verdict"] == "pass", r["faults"]
    return r


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_stop_sensor_stream_engages_failsafe_at_the_deadline_and_resumes(controller, build_root, bus):
    r = run(controller, build_root, bus, "stop@20-40", steps=60)
    assert r["failsafe_events"] == [[21, 40]]  # data last at step 19; 200 ms later = step 21
    assert r["failsafe_latency_ms"] == [DEADLINE]
    assert r["modes"]["HOLD"] == 1 and r["modes"]["FAILSAFE"] == 19
    assert r["control_resumed"]


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_drop_fraction(controller, build_root, bus):
    r = run(controller, build_root, bus, "drop:0.08")
    assert r["frames_dropped"] > 0
    assert r["firmware_counters"]["gaps"] > 0  # dropped SYNCs show up as counter gaps
    assert r["compared_steps"] < r["steps"]


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_duplicates_never_step_twice(controller, build_root, bus):
    r = run(controller, build_root, bus, "dup:0.3")
    dup, seen = r["fault_counts"]["duplicated"], r["firmware_counters"]["duplicates"]
    assert dup > 0
    # on MAVLink a duplicated HEARTBEAT (one datagram every 10 frames) is no duplicate to the
    # firmware, so its count may fall short by at most the heartbeats sent; never exceed
    assert seen == dup if bus == "can" else 0 <= dup - seen <= r["steps"] // 10 + 1
    assert r["modes"]["FRESH"] == r["steps"] and r["failsafe_events"] == []


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_tilt_layout_duplicates_count_once_per_message(tilt_vector_champion_path, build_root, bus):
    """MAVLink's ATTITUDE fills heading and tilt as one part: a repeated one is one duplicate.

    Counted twice, the firmware's duplicates would exceed the datagrams duplicated. On MAVLink a
    duplicated HEARTBEAT (one datagram every 10 frames) is no duplicate to the firmware, so there
    the count may fall short by at most the number of heartbeats sent.
    """
    from toolkit.controllers import controller_from_source

    steps = 60
    r = run(controller_from_source(tilt_vector_champion_path), build_root, bus, "dup:0.3", steps=steps)
    dup, seen = r["fault_counts"]["duplicated"], r["firmware_counters"]["duplicates"]
    assert dup > 0
    assert seen == dup if bus == "can" else 0 <= dup - seen <= steps // 10
    assert r["modes"]["FRESH"] == r["steps"] and r["failsafe_events"] == []


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_corrupt_crc_and_dlc_are_counted_and_dropped(controller, build_root, bus):
    r = run(controller, build_root, bus, "corrupt:0.1")
    assert r["fault_counts"]["corrupted"] > 0
    assert r["firmware_counters"]["malformed"] == r["fault_counts"]["corrupted"]


def test_delay_makes_data_stale_and_failsafe_follows(controller, build_root):
    r = run(controller, build_root, "can", "delay:300@30-50", steps=70)
    assert r["failsafe_events"] and r["failsafe_events"][0][0] == 31
    assert r["firmware_counters"]["stale"] > 0 and r["control_resumed"]


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_kill_and_restart_firmware(controller, build_root, bus):
    r = run(controller, build_root, bus, "kill@30-45", steps=70)
    assert r["firmware_kills"] == 1 and r["firmware_starts"] == 2
    assert r["compared_steps"] == r["steps"] - 15
    assert r["stopped_while_firmware_down"] and r["rover_side_stops"] >= 1
    assert r["modes"]["FRESH"] == r["steps"] - 15  # the fresh process drives again at once


def test_all_faults_together_end_with_a_report(controller, build_root):
    r = run(
        controller,
        build_root,
        "can",
        "drop:0.05,dup:0.05,corrupt:0.05",
        "stop@40-55",
        "kill@70-75",
        steps=100,
    )
    assert r["steps"] > 0 and "failsafe_events" in r


def test_fault_spec_errors_are_clear():
    assert [f.describe() for f in parse_faults(["drop:0.1@5-9", "stop@3-4"])] == ["drop:0.1@5-9", "stop@3-4"]
    bad_specs = ("drop:2", "stop@5", "nope:1", "delay:-3", "kill@9-3", "drop:0.5@10-5", "dup:0.1@4-4",
                 "delay:nan", "delay:inf", "drop:nan", "stop:1@2-9", "corrupt:0.1@-3-5")
    for bad in bad_specs:
        with pytest.raises(FaultSpecError):
            parse_faults([bad])
