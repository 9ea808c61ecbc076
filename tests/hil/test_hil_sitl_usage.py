"""Bad input to `toolkit sitl` (issue 19): one clear line on stderr, exit 2, no traceback, and found
before any long work starts.

Most cases name a source file that does not exist: the option's own error must still come out,
which shows it is checked before the champion is even loaded (let alone compiled and built).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from hil import wire
from hil.build import build_firmware
from toolkit.cli import main

REPO = Path(__file__).resolve().parents[2]
MISSING = "no-such-champion.pkl"


def one_line_error(capsys, argv: list[str]) -> str:
    rc = main(["sitl", *argv])
    out = capsys.readouterr()
    assert rc == 2, (rc, out.out, out.err)
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.err, out.err
    assert lines[0].startswith("toolkit sitl: error: ")
    return lines[0]


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--deadline-ms", "-1"], "--deadline-ms must be in [10, 10000]"),
        (["--deadline-ms", "0"], "--deadline-ms must be in [10, 10000]"),
        (["--deadline-ms", "9"], "--deadline-ms must be in [10, 10000]"),
        (["--deadline-ms", "10001"], "--deadline-ms must be in [10, 10000]"),
        (["--deadline-ms", "4294967295"], "--deadline-ms must be in [10, 10000]"),
        (["--bus", "mavlink", "--gcs-port", "70000"], "--gcs-port must be a port in 1..65535"),
        (["--bus", "mavlink", "--gcs-port", "0"], "--gcs-port must be a port in 1..65535"),
        (["--bus", "mavlink", "--gcs-port", "-5"], "--gcs-port must be a port in 1..65535"),
        (["--steps", "0"], "--steps must be at least 1"),
        (["--steps", "-1"], "--steps must be at least 1"),
        (["--timeout", "0"], "--timeout must be a positive number"),
        (["--timeout", "-1"], "--timeout must be a positive number"),
        (["--timeout", "nan"], "--timeout must be a positive number"),
        (["--timeout", "inf"], "--timeout must be a positive number"),
        (["--max-time", "0"], "--max-time must be a positive number"),
        (["--control-dt", "-0.1"], "--control-dt must be a positive number"),
        (["--seed", "-1"], "--seed must be non-negative"),
        (["--fault", "drop:0.5@10-5"], "empty step window"),
        (["--fault", "drop:0.5@7-7"], "empty step window"),
        (["--fault", "delay:nan"], "delay needs a finite number"),
        (["--fault", "delay:inf"], "delay needs a finite number"),
        (["--fault", "drop:nan"], "drop needs a finite number"),
        (["--fault", "kill@10-10"], "empty step window"),
        (["--fault", "stop:3@1-5"], "stop takes no value"),
        (["--bus", "can", "--sign"], "--sign is MAVLink2 signing"),
        (["--bus", "mavlink", "--channel", "vcan0"], "needs --bus can"),
    ],
)
def test_bad_options_are_one_line_before_the_champion_is_loaded(capsys, argv, words):
    line = one_line_error(capsys, [MISSING, *argv])
    assert words in line and "no such file" not in line


def _has_socketcan(channel: str) -> bool:
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((channel,))
        return True
    except (AttributeError, OSError):
        return False


@pytest.mark.skipif(_has_socketcan("vcan0"), reason="this machine has SocketCAN vcan0")
def test_channel_without_socketcan_is_one_line(capsys):
    line = one_line_error(capsys, [MISSING, "--channel", "vcan0"])
    assert "--channel vcan0:" in line and "udp_vcan" in line


def test_output_paths_are_checked_before_the_run(capsys, tmp_path):
    a_file = tmp_path / "plain.txt"
    a_file.write_text("x")
    cases = [
        (["--report", str(tmp_path)], "is a directory"),
        (["--report", str(a_file / "r.json")], "is not a directory"),
        (["--log", str(tmp_path)], "is a directory"),
        (["--log", str(a_file / "x" / "bus.log")], "is not a directory"),
        (["--log", str(tmp_path / "bus.unknownformat")], "python-can writes no such log format"),
    ]
    if Path("/proc/self").is_dir():  # a folder even root cannot create files in
        cases.append((["--report", "/proc/sitl-report.json"], "cannot be written"))
    for argv, words in cases:
        line = one_line_error(capsys, [MISSING, *argv])
        assert words in line and argv[0] in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.txt"]  # no probe left behind


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere: permission bits do not refuse")
def test_a_read_only_directory_is_refused(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        line = one_line_error(capsys, [MISSING, "--report", str(ro / "r.json")])
        assert "cannot be written" in line
    finally:
        ro.chmod(0o700)


def test_scenario_other_than_the_champions_is_refused_like_eval(capsys, champion_path):
    from toolkit.bundle import ChampionBundle

    own = ChampionBundle.load(champion_path).scenario
    other = "rescue" if own != "rescue" else "indoor"
    line = one_line_error(capsys, [str(champion_path), "--scenario", other])
    assert f"champion was evolved for scenario {own!r}, not {other!r}" in line


def test_result_is_printed_before_a_report_that_cannot_be_written(champion_path):
    """/dev/full accepts the open and fails the write: the run's result is already on stdout."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "toolkit.cli",
            "sitl",
            str(champion_path),
            "--steps",
            "10",
            "--report",
            "/dev/full",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "--report /dev/full: cannot be written" in proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["steps"] == 10 and summary["bit_identical"] is True
    assert Path("/dev/full").is_char_device()  # written in place, never replaced by a file


def test_a_real_process_prints_one_line_and_no_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "sitl", MISSING, "--deadline-ms", "-1"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "toolkit sitl: error: --deadline-ms must be in [10, 10000] ms, got -1"


@pytest.mark.parametrize(
    "args",
    [
        ["--deadline-ms", "-1"],
        ["--deadline-ms", "4294967295"],
        ["--deadline-ms", "5"],
        ["--deadline-ms", "20000"],
        ["--deadline-ms", "200x"],
        ["--gcs-port", "70000"],
        ["--remote-port", "0"],
        ["--sign-clock", "moon"],
    ],
)
def test_the_firmware_itself_refuses_numbers_out_of_range(controller, build_root, args):
    """The board's own entry point: a deadline that would wrap to uint32 never reaches the watchdog."""
    fw = build_firmware(
        controller.sources, wire.wire_layout(controller.layout), "mavlink", build_root=build_root
    )
    proc = subprocess.run(
        [str(fw.exe), "--local-port", "0", *args], capture_output=True, text=True, timeout=10
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and args[0] in proc.stderr
