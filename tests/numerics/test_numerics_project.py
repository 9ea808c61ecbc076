"""Firmware projects: the host project builds and runs in CI; MCU projects cross-build."""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import pytest
from reference_genome import reference_genome

from codegen.numerics.render_modes import ModeSpec, reference
from codegen.targets import project
from codegen.targets.errors import TargetError


@pytest.fixture(scope="module")
def walker():  # noqa: ANN201
    return reference_genome()


@pytest.mark.parametrize("spec", [ModeSpec("float64", "portable"), ModeSpec("fixed")], ids=["float64", "fixed"])
def test_host_project_builds_and_runs(walker, spec: ModeSpec, tmp_path: Path) -> None:  # noqa: ANN001
    project.write_project(walker, spec, "host", tmp_path)
    subprocess.run(["make", "-s", "-C", str(tmp_path)], check=True, capture_output=True)
    rng = random.Random(3)
    steps = [[round(rng.uniform(-1, 1), 6) for _ in range(24)] for _ in range(5)]
    out = subprocess.run([str(tmp_path / "controller_host")], input="\n".join(" ".join(map(str, s)) for s in steps),
                         capture_output=True, text=True, check=True).stdout.splitlines()
    ref = reference(walker, spec)
    assert len(out) == len(steps)
    for line, s in zip(out, steps, strict=True):
        want = ref.activate(ref.quantize_inputs(s)) if spec.numeric == "fixed" else ref.activate(s)
        if spec.numeric == "fixed":
            want = ref.dequantize(want)
        assert [float(w) for w in line.split()] == [float(w) for w in want]


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing")
@pytest.mark.parametrize(("board", "spec", "cpu", "estack"), [
    ("cortex-m4", ModeSpec("float32", "portable"), "Tag_CPU_name: \"7E-M\"", 0x20000000 + 96 * 1024),
    ("cortex-m0", ModeSpec("fixed"), "Tag_CPU_name: \"6S-M\"", 0x20000000 + 8 * 1024),
], ids=["cortex-m4", "cortex-m0"])
def test_cortex_m_project_builds(walker, board: str, spec: ModeSpec, cpu: str, estack: int,  # noqa: ANN001
                                 tmp_path: Path) -> None:
    files = project.write_project(walker, spec, board, tmp_path)
    assert (tmp_path / "platformio.ini").is_file() and (tmp_path / "arduino/controller/controller.ino") in files
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    elf = tmp_path / "controller.elf"
    assert elf.is_file()
    if shutil.which("arm-none-eabi-readelf"):  # the build really is for that core
        attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(elf)], capture_output=True, text=True).stdout
        assert cpu in attrs, attrs
    # linked for the board's part (STM32 flash base, its RAM size), not the emulator's map
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    symbols = {line.split()[-1]: int(line.split()[0], 16) for line in nm.splitlines() if len(line.split()) == 3}
    assert symbols["_estack"] == estack and symbols["vector_table"] >= 0x08000000


@pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="avr-gcc missing")
def test_avr_project_builds_fixed_only(walker, tmp_path: Path) -> None:  # noqa: ANN001
    with pytest.raises(TargetError, match="fixed"):
        project.write_project(walker, ModeSpec("float32", "portable"), "avr", tmp_path / "no")
    project.write_project(walker, ModeSpec("fixed"), "avr", tmp_path)
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "controller.elf" in proc.stdout or (tmp_path / "controller.elf").is_file()


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc missing")
@pytest.mark.parametrize("board", ["cortex-m4", "cortex-m0"])
def test_float64_cortex_m_project_links_the_correctly_rounded_add_sub(walker, board: str,  # noqa: ANN001
                                                                      tmp_path: Path) -> None:
    """The float64 project ships rover_softdouble.c (also in the sketch folder) and its add/sub win over libgcc's."""
    files = project.write_project(walker, ModeSpec("float64", "portable"), board, tmp_path)
    assert tmp_path / "rover_softdouble.c" in files and tmp_path / "arduino/controller/rover_softdouble.c" in files
    assert "rover_softdouble.c" in (tmp_path / "Makefile").read_text()
    ldflags = ("--specs=nano.specs --specs=nosys.specs -nostartfiles -Wl,--gc-sections -T link.ld "
               "-Wl,-Map=link.map")  # the Makefile's own, plus a link map
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), f"LDFLAGS={ldflags}"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    nm = subprocess.run(["arm-none-eabi-nm", str(tmp_path / "controller.elf")], capture_output=True, text=True,
                        check=True).stdout
    symbols = {line.split()[-1] for line in nm.splitlines() if len(line.split()) == 3}
    assert {"__aeabi_dadd", "__aeabi_dsub"} <= symbols
    # no libgcc archive member that defines the double add/sub was pulled in: ours are the ones linked
    pulled = (tmp_path / "link.map").read_text().split("Discarded input sections")[0]
    members = {m for m in ("_arm_addsubdf3.o", "adddf3.o", "subdf3.o") if f"libgcc.a({m})" in pulled}
    assert not members, members
    assert "libgcc.a(" in pulled  # the map does list the members that were pulled (multiply, divide, ...)
    # an Arduino sketch folder compiles rover_softdouble.c on its own as well: weak definitions, no clash
    from codegen.targets.cortex_m import BOARD_FLAGS

    srcs = [str(tmp_path / f) for f in ("main.c", "hal_mcu.c", "startup.c", "controller.c", "rover_softdouble.c")]
    proc = subprocess.run(["arm-none-eabi-gcc", "-std=c99", "-Os", "-ffp-contract=off", *BOARD_FLAGS[board],
                           "-I", str(tmp_path), *srcs, *ldflags.replace("link.ld", str(tmp_path / "link.ld"))
                           .replace("link.map", str(tmp_path / "both.map")).split(), "-o", str(tmp_path / "b.elf"),
                           "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
