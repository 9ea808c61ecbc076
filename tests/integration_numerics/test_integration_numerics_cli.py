"""`toolkit export/verify --numeric/--math/--board/--vm` end to end, through the CLI entry point.

Why through `toolkit.cli.main`: issue 4 is only done when a user can reach it. Each test runs the
real targets the options select (host gcc+clang, Cortex-M4/M0 in Unicorn, the MicroPython VM under
Node with .py and .mpy) and reads the JSON report verify writes. Tests that need a tool skip with
the reason when it is missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from codegen.targets import cortex_m
from codegen.targets import micropython_vm as mpvm
from toolkit.cli import main

needs_arm = pytest.mark.skipif(not cortex_m.toolchain_available("cortex-m4"),
                               reason="arm-none-eabi-gcc / unicorn / pyelftools missing")
needs_vm = pytest.mark.skipif(not mpvm.available(), reason="MicroPython VM (node + npm ci) missing")
needs_avr = pytest.mark.skipif(not cortex_m.toolchain_available("avr"), reason="avr-gcc missing")
FAST = ["--opt-levels=-O0,-O2", "--random", "100"]


def _sim_available() -> bool:
    try:
        import sim.episode  # noqa: F401
    except ImportError:
        return False
    return True


def verify(args: list[str], tmp_path: Path, name: str = "report.json") -> tuple[int, dict]:
    report = tmp_path / name
    rc = main(["verify", *args, "--report", str(report)])
    return rc, json.loads(report.read_text()) if report.exists() else {}


# ---------------------------------------------------------------------------------------------
# export

def test_export_default_is_float64_libm(bipedal: list[str], tmp_path: Path) -> None:
    assert main(["export", *bipedal, "--target", "c", "--out", str(tmp_path / "a")]) == 0
    man = json.loads((tmp_path / "a" / "controller.manifest.json").read_text())
    assert (man["numeric"], man["math"]) == ("float64", "libm")
    assert "void controller_activate(const double *in, double *out);" in (tmp_path / "a" / "controller.h").read_text()
    assert not (tmp_path / "a" / "portable_math.h").exists()  # the genome compiler's own code, unchanged


@pytest.mark.parametrize(("mode", "api", "extra_file"), [
    (["--math", "portable"], "const double *in, double *out", "portable_math.h"),
    (["--numeric", "float32"], "const float *in, float *out", "portable_mathf.h"),
    (["--numeric", "fixed", "--frac-bits", "12"], "const int32_t *in, int32_t *out", None),
])
def test_export_c_modes(bipedal: list[str], tmp_path: Path, mode: list[str], api: str, extra_file: str | None) -> None:
    out = tmp_path / "c"
    assert main(["export", *bipedal, "--target", "c", *mode, "--name", "walker", "--out", str(out)]) == 0
    h = (out / "walker.h").read_text()
    assert f"void walker_activate({api});" in h
    if extra_file:
        assert (out / extra_file).is_file()
    else:
        assert "#define WALKER_FRAC_BITS 12" in h
    man = json.loads((out / "walker.manifest.json").read_text())
    assert man["numeric"] == (mode[1] if mode[0] == "--numeric" else "float64") and man["math"] != "libm"
    for cc in ("gcc", "clang"):  # the exported text builds warning-free as shipped
        if shutil.which(cc):
            subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off", "-O2",
                            "-c", str(out / "walker.c"), "-o", str(tmp_path / f"w-{cc}.o")], check=True)


def test_export_micropython_fixed_and_portable(bipedal: list[str], tmp_path: Path) -> None:
    assert main(["export", *bipedal, "--target", "micropython", "--numeric", "fixed", "--out", str(tmp_path / "f")]) == 0
    assert "activate_into" in (tmp_path / "f" / "controller.py").read_text()
    assert main(["export", *bipedal, "--target", "micropython", "--math", "portable", "--out", str(tmp_path / "p")]) == 0
    assert "def pm_tanh" in (tmp_path / "p" / "controller.py").read_text()


# ---------------------------------------------------------------------------------------------
# unsupported combinations: exit 2, "unsupported" and the name, nothing written

def _with_activation(src: Path, dst: Path, activation: str) -> Path:
    from toolkit.bundle import ChampionBundle

    b = ChampionBundle.load(src)
    node = next(iter(b.genome.nodes.values()))
    node.activation = activation
    b.save(dst)
    return dst


@pytest.mark.parametrize("activation", ["sin", "exp"])
def test_fixed_refuses_activation(champion: Path, tmp_path: Path, activation: str,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    src = _with_activation(champion, tmp_path / f"{activation}.pkl", activation)
    out = tmp_path / "out"
    assert main(["export", str(src), "--target", "c", "--numeric", "fixed", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unsupported" in err and activation in err
    assert not out.exists()
    assert main(["verify", str(src), "--numeric", "fixed", "--steps", "0"]) == 2
    assert "unsupported" in capsys.readouterr().err
    # the float modes can do it: portable float64 exports the same genome
    assert main(["export", str(src), "--target", "c", "--math", "portable", "--out", str(out)]) == 0


def test_unsupported_combinations(bipedal: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    cases = [
        (["export", *bipedal, "--target", "c", "--numeric", "float32", "--math", "libm", "--out", str(out)], "libm"),
        (["export", *bipedal, "--target", "micropython", "--numeric", "float32", "--out", str(out)], "float32"),
        (["verify", *bipedal, "--numeric", "float32", "--math", "libm"], "libm"),
        (["verify", *bipedal, "--board", "cortex-m4"], "libm"),  # float64 libm is only exact on this libm
        (["verify", *bipedal, "--target", "micropython", "--vm", "micropython"], "libm"),
    ]
    for argv, name in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "unsupported" in err and name in err, (argv, err)
    assert not out.exists()
    # a board project that cannot exist is refused before anything is written
    assert main(["export", *bipedal, "--target", "c", "--numeric", "float32", "--board", "avr",
                 "--project", str(tmp_path / "proj"), "--out", str(out)]) == 2
    assert not out.exists() and not (tmp_path / "proj").exists()


# ---------------------------------------------------------------------------------------------
# verify on the real targets, reference bipedal genome

@needs_arm
@needs_vm
def test_verify_portable_float64_host_m4_vm(bipedal: list[str], tmp_path: Path) -> None:
    rc, rep = verify([*bipedal, "--math", "portable", "--board", "host,cortex-m4", *FAST], tmp_path)
    assert rc == 0 and rep["bit_identical"], rep.get("mismatches")
    assert (rep["numeric"], rep["math"], rep["board"]) == ("float64", "portable", ["host", "cortex-m4"])
    labels = [t["target"] for t in rep["targets"]]
    assert {"host-gcc", "host-gcc -O0", "cortex-m4"} <= set(labels), labels
    assert max(rep["max_abs_error"]) < 1e-12  # portable math is within an ulp or two of glibc
    assert rep["outcome_unchanged"] is None and "closed_loop_note" in rep  # 24 inputs, 4 outputs: no rover
    rc, rep = verify([*bipedal, "--target", "micropython", "--vm", "micropython", "--math", "portable", "--random",
                      "100"], tmp_path, "vm.json")
    assert rc == 0 and rep["bit_identical"] and rep["vm"] == "micropython"
    assert [t["target"] for t in rep["targets"]] == ["micropython-vm", "micropython-vm-mpy"]


@needs_arm
def test_verify_float32_host_vs_m4(bipedal: list[str], tmp_path: Path) -> None:
    rc, rep = verify([*bipedal, "--numeric", "float32", "--board", "host,cortex-m4", *FAST], tmp_path)
    assert rc == 0 and rep["bit_identical"], rep.get("mismatches")
    assert rep["math"] == "portable" and "cortex-m4" in [t["target"] for t in rep["targets"]]
    assert 0 < max(rep["max_abs_error"]) < 1e-4 and len(rep["max_abs_error"]) == 4
    assert rep["measurements"]["cortex-m4"]["instructions_max"] > 0


@needs_arm
@needs_vm
def test_verify_fixed_host_m4_m0_vm(bipedal: list[str], tmp_path: Path) -> None:
    # --name: every target builds the code under the exported prefix, as `export --name` writes it
    rc, rep = verify([*bipedal, "--numeric", "fixed", "--board", "host,cortex-m4,cortex-m0", "--name", "rover_ctl",
                      *FAST], tmp_path)
    assert rc == 0 and rep["bit_identical"], rep.get("mismatches")
    assert rep["name"] == "rover_ctl"
    assert {"cortex-m4", "cortex-m0"} <= {t["target"] for t in rep["targets"]} and rep["frac_bits"] == 16
    assert all(t["comparisons"] > 0 and t["mismatch"] is None for t in rep["targets"])
    assert max(rep["max_abs_error"]) < 0.1
    rc, rep = verify([*bipedal, "--target", "micropython", "--vm", "micropython", "--numeric", "fixed",
                      "--frac-bits", "12", "--random", "100", "--name", "rover_ctl"], tmp_path, "vm.json")
    assert rc == 0 and rep["bit_identical"], rep.get("mismatches")
    assert "micropython-vm-heap" not in rep["mismatches"]  # activate_into allocates nothing
    rc, rep = verify([*bipedal, "--target", "micropython", "--numeric", "fixed", "--random", "50"], tmp_path, "cp.json")
    assert rc == 0 and rep["vm"] == "cpython" and rep["targets"][0]["target"].startswith("micropython module under")


# ---------------------------------------------------------------------------------------------
# the champion: closed loop in the simulator, outcome unchanged

@needs_arm
@pytest.mark.skipif(not _sim_available(), reason="simulator not importable")
@pytest.mark.parametrize("mode", [["--numeric", "float32", "--board", "host,cortex-m4"],
                                  ["--numeric", "fixed", "--board", "host,cortex-m4,cortex-m0"],
                                  ["--math", "portable", "--board", "host,cortex-m4"],
                                  ["--target", "micropython", "--vm", "micropython", "--math", "portable"],
                                  ["--target", "micropython", "--vm", "micropython", "--numeric", "fixed"]],
                         ids=["float32", "fixed", "portable-float64", "vm-portable-float64", "vm-fixed"])
def test_verify_champion_closed_loop(champion: Path, tmp_path: Path, mode: list[str]) -> None:
    rc, rep = verify([str(champion), *mode, "--steps", "60", "--episodes", "2", "--opt-levels=-O2", "--random", "50"],
                     tmp_path)
    assert rc == 0 and rep["bit_identical"], rep.get("mismatches")
    assert rep["outcome_unchanged"] is True and rep["deviation_traces"] == "simulator"
    eps = rep["closed_loop"]["episodes"]
    assert [e["seed"] for e in eps] == [0, 1] and all(e["same_success"] for e in eps)
    assert any(n.startswith("sim-trace") for n in rep["open_loop"]["sequences"])
    assert len(rep["max_abs_error"]) == 2


def test_verify_default_mode_reports_mode_fields(champion: Path, tmp_path: Path) -> None:
    rc, rep = verify([str(champion), "--target", "micropython", "--steps", "20", "--episodes", "1", "--random", "50"],
                     tmp_path)
    assert rc == 0 and rep["bit_identical"]
    assert (rep["numeric"], rep["math"], rep["vm"]) == ("float64", "libm", "cpython")
    assert rep["max_abs_error"] == [0.0, 0.0]


# ---------------------------------------------------------------------------------------------
# footprint report and board projects

@needs_arm
def test_export_report_float32_m4_meets_targets(bipedal: list[str], tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["export", *bipedal, "--target", "c", "--numeric", "float32", "--board", "cortex-m4", "--report",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dense MLP 3x256" in text and "dense MLP / NEAT on cortex-m4" in text
    rows = json.loads((out / "controller.manifest.json").read_text())["footprint"]
    neat, mlp = rows
    assert neat["weights"] < 60 and mlp["weights"] > 10000
    assert neat["flash"] < 2048 and neat["ram"] + neat["stack"] < 256 and neat["instructions"] < 2000, neat
    assert mlp["flash"] > 100 * neat["flash"] and mlp["instructions"] > 100 * neat["instructions"]


@needs_avr
def test_export_report_fixed_avr(bipedal: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", *bipedal, "--target", "c", "--numeric", "fixed", "--board", "avr", "--report",
                 "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    assert "> 32768 B flash" in text and "dense MLP / NEAT on avr" in text
    neat = json.loads((tmp_path / "o" / "controller.manifest.json").read_text())["footprint"][0]
    assert neat["board"] == "avr" and 0 < neat["flash"] < 32768 and neat["ram"] < 2048


def test_export_host_project_builds_and_runs(champion: Path, tmp_path: Path) -> None:
    proj = tmp_path / "proj"
    assert main(["export", str(champion), "--target", "c", "--numeric", "fixed", "--board", "host",
                 "--project", str(proj), "--out", str(tmp_path / "out")]) == 0
    assert (proj / "Makefile").is_file() and (proj / "hal.h").is_file() and (proj / "main.c").is_file()
    assert not list(tmp_path.glob(".proj.*.tmp"))  # the temporary sibling is gone
    subprocess.run(["make", "-s", "-C", str(proj)], check=True, capture_output=True)
    line = " ".join(["0.5"] * 29)
    out = subprocess.run([str(proj / "controller_host")], input=line + "\n", capture_output=True, text=True,
                         check=True).stdout.split()
    assert len(out) == 2 and all(-1e9 < float(v) < 1e9 for v in out)


@needs_arm
def test_export_cortex_m4_project(bipedal: list[str], tmp_path: Path) -> None:
    proj = tmp_path / "m4"
    assert main(["export", *bipedal, "--target", "c", "--numeric", "float32", "--board", "cortex-m4",
                 "--project", str(proj), "--out", str(tmp_path / "out")]) == 0
    assert (proj / "platformio.ini").is_file() and (proj / "arduino" / "controller" / "controller.ino").is_file()
    assert (proj / "link.ld").is_file() and (proj / "startup.c").is_file()


# ---------------------------------------------------------------------------------------------
# failures are reported, with exit status 1

def test_verify_reports_a_flipped_bit(bipedal: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from codegen.numerics import verify_modes

    real = verify_modes.host_outputs

    def flipped(*a, **kw):  # noqa: ANN002, ANN003, ANN202 - same signature as host_outputs
        out = real(*a, **kw)
        out[0][3][1] += 1  # one Q16 unit on output 1 of step 3
        return out

    monkeypatch.setattr(verify_modes, "host_outputs", flipped)
    rc, rep = verify([*bipedal, "--numeric", "fixed", "--compilers", "gcc", "--opt-levels=-O2", "--random", "20"],
                     tmp_path)
    assert rc == 1 and not rep["bit_identical"]
    first = rep["targets"][0]["first_mismatch"]
    assert (first["trace"], first["step"], first["output"]) == (0, 3, 1) and len(first["inputs"]) == 24
    assert "MISMATCH on host-gcc" in capsys.readouterr().out


@pytest.mark.skipif(not _sim_available(), reason="simulator not importable")
def test_verify_changed_outcome_fails(champion: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from codegen.numerics.verify_modes import ModePolicy
    from toolkit.commands import verify as verify_cmd

    real = verify_cmd._episode

    def episode(env_factory, policy, reset, seed, steps):  # noqa: ANN001, ANN202
        res = real(env_factory, policy, reset, seed, steps)
        res["success"] = isinstance(policy, ModePolicy)  # pretend the mode's run reached the goal
        return res

    monkeypatch.setattr(verify_cmd, "_episode", episode)
    rc, rep = verify([str(champion), "--numeric", "fixed", "--compilers", "gcc", "--opt-levels=-O2", "--random", "20",
                      "--steps", "10", "--episodes", "1"], tmp_path)
    assert rc == 1 and rep["bit_identical"] and rep["outcome_unchanged"] is False


def test_mode_exports_are_reproducible(bipedal: list[str], tmp_path: Path) -> None:
    for d in ("a", "b"):
        assert main(["export", *bipedal, "--target", "c", "--numeric", "fixed", "--out", str(tmp_path / d)]) == 0
    for f in ("controller.c", "controller.h", "controller.manifest.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
