"""Self-describing exports: names, units and exactness in the header, module and manifest; safe repeats.

The arithmetic is not what these tests are about (test_exactness and the numerics tests prove it);
they check what an integrator reads: `in[CONTROLLER_IN_HAZARD]` compiles against every shipped
champion in every numeric mode, hostile layout strings stay inert, and `export` refuses to clobber.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from codegen.export import export_program, render_files
from codegen.interface import ExportFacts, describe
from toolkit.cli import main

ROOT = Path(__file__).parents[2]
CHAMPIONS = sorted((ROOT / "champions").glob("*.pkl"))
SHIPPED = [p for p in CHAMPIONS if p.stem in ("indoor", "rescue", "inspection")]
XOR = ROOT / "tests" / "data" / "reference-genomes" / "xor-json" / "xor_winner.json"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off", "-O1"]
MODES = {"float64": [], "float32": ["--numeric", "float32"], "fixed": ["--numeric", "fixed"]}

# A user's main loop: reads sensors into in[] by generated name, drives by generated output index.
USER_MAIN = r"""
#include <stdio.h>
#include <string.h>
#include "rover.h"

#ifdef ROVER_FRAC_BITS
#define VALUE(x) ((ROVER_VALUE_T)((x) * (1L << ROVER_FRAC_BITS)))
#else
#define VALUE(x) ((ROVER_VALUE_T)(x))
#endif

int main(void)
{
    static const char *const names[] = ROVER_INPUT_NAMES;
    static const char *const units[] = ROVER_INPUT_UNITS;
    static const double low[] = ROVER_INPUT_LOW;
    static const double high[] = ROVER_INPUT_HIGH;
    static const char *const outputs[] = ROVER_OUTPUT_NAMES;
    ROVER_VALUE_T in[ROVER_NUM_INPUTS];
    ROVER_VALUE_T out[ROVER_NUM_OUTPUTS];
    int i;
    for (i = 0; i < ROVER_NUM_INPUTS; i++) {
        in[i] = VALUE(low[i]);
    }
    in[ROVER_IN_HAZARD] = VALUE(0.5);
    in[ROVER_IN_SECTOR_00] = VALUE(high[ROVER_IN_SECTOR_00]);
    rover_reset();
    rover_activate(in, out);
    printf("%s|%s|%s|%s|%s|%d|%d\n", names[ROVER_IN_HAZARD], units[ROVER_IN_SECTOR_00],
           outputs[ROVER_OUT_LINEAR_SPEED], outputs[ROVER_OUT_TURN_RATE], ROVER_NUMERIC,
           ROVER_LIDAR_INPUTS, ROVER_LIDAR_PROXIMITY);
    printf("%s\n", ROVER_EXACTNESS);
    printf("%g %g\n", (double)out[ROVER_OUT_LINEAR_SPEED], (double)out[ROVER_OUT_TURN_RATE]);
    return (strlen(ROVER_SOURCE_SHA256) == 64 && ROVER_OUT_TURN_RATE == 1) ? 0 : 1;
}
"""


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler")
    return cc


def _compilers() -> list[str]:
    """gcc and clang where present (a user may build with either): at least one, else skip."""
    found = [c for c in ("gcc", "clang") if shutil.which(c)]
    if not found:
        pytest.skip("no C compiler")
    return found


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("champion", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_user_main_reads_inputs_by_name(tmp_path: Path, champion: Path, mode: str) -> None:
    out = tmp_path / "fw"
    assert main(["export", str(champion), "--target", "c", *MODES[mode], "--name", "rover", "--out", str(out)]) == 0
    (out / "main.c").write_text(USER_MAIN)
    for cc in _compilers():
        exe = tmp_path / f"rover-{cc}"
        subprocess.run([cc, *CFLAGS, "-o", str(exe), str(out / "main.c"), str(out / "rover.c"), "-lm"], check=True)
        run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    first, exactness = run.stdout.splitlines()[:2]
    hazard, unit, speed, turn, numeric, lidar, prox = first.split("|")
    man = json.loads((out / "rover.manifest.json").read_text())
    assert (hazard, speed, turn, numeric) == ("hazard", "linear_speed", "turn_rate", mode)
    assert unit == man["inputs"][0]["unit"] and unit.endswith(f"fraction of {man['interface']['layout']['lidar_range_m']:g} m")
    assert int(lidar) == man["interface"]["layout"]["lidar_inputs"]
    assert int(prox) == (man["interface"]["layout"]["lidar_encoding"] == "proximity")
    assert exactness == man["exactness"]["statement"]
    assert "ROVER_IN_HAZARD" in {i["macro"] for i in man["inputs"]}  # (on-board inputs, where read, follow it)
    assert all(i["macro"] == "ROVER_IN_" + i["name"].upper() for i in man["inputs"])
    assert man["outputs"][1]["macro"] == "ROVER_OUT_TURN_RATE"
    assert man["source_sha256"] == __import__("hashlib").sha256(champion.read_bytes()).hexdigest()
    assert man["outputs"][0]["scale"] == 1.0 and man["outputs"][1]["scale_unit"] == "rad/s"


def test_manifest_and_header_describe_the_same_interface(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    champ = ROOT / "champions" / "rescue.pkl"
    assert main(["export", str(champ), "--target", "c", "--out", str(tmp_path / "c")]) == 0
    text = capsys.readouterr().out
    assert sum(line.startswith("exactness: bit-exact vs neat-python on: host gcc/clang") for line in
               text.splitlines()) == 1
    h = (tmp_path / "c" / "controller.h").read_text()
    man = json.loads((tmp_path / "c" / "controller.manifest.json").read_text())
    assert man["manifest_version"] == 2 and man["schema"] == "docs/manifest.md"
    for item in man["inputs"]:
        assert f"#define {item['macro']} {item['index']}\n" in h
        assert item["unit"] in h and item["description"] in h
    assert "proximity encoding: 1 - d / 3 m" in h
    assert man["interface"]["control_dt_s"] == 0.1 and "one activation every 0.1 s" in h
    assert man["toolkit_version"] and f'#define CONTROLLER_TOOLKIT_VERSION "{man["toolkit_version"]}"' in h


def test_micropython_export_defaults_to_portable_and_names_its_constants(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    champ = ROOT / "champions" / "inspection.pkl"
    assert main(["export", str(champ), "--target", "micropython", "--out", str(tmp_path / "py")]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("exactness:")]
    assert len(line) == 1 and "MicroPython VM" in line[0].split("; differs")[0]
    man = json.loads((tmp_path / "py" / "controller.manifest.json").read_text())
    assert (man["numeric"], man["math"]) == ("float64", "portable")
    ns: dict[str, object] = {}
    exec(compile((tmp_path / "py" / "controller.py").read_text(), "controller.py", "exec"), ns)  # noqa: S102
    assert ns["INPUT_NAMES"][ns["IN_HAZARD"]] == "hazard" and ns["OUTPUT_NAMES"][ns["OUT_TURN_RATE"]] == "turn_rate"
    assert ns["MATH"] == "portable" and ns["EXACTNESS"] == man["exactness"]["statement"]
    # the libm mode is still there on request, and says where it is not exact
    assert main(["export", str(champ), "--target", "micropython", "--math", "libm", "--out", str(tmp_path / "l")]) == 0
    assert "NOT on: MicroPython VM" in capsys.readouterr().out


def test_source_without_layout_gets_generic_names(tmp_path: Path) -> None:
    assert main(["export", str(XOR), "--target", "c", "--out", str(tmp_path / "c")]) == 0
    man = json.loads((tmp_path / "c" / "controller.manifest.json").read_text())
    assert [i["name"] for i in man["inputs"]] == ["in0", "in1"] and man["outputs"][0]["name"] == "out0"
    assert man["interface"]["layout"] is None and "generic names" in man["interface"]["layout_note"]
    h = (tmp_path / "c" / "controller.h").read_text()
    assert "generic names in0" in h and "#define CONTROLLER_IN_IN1 1" in h


HOSTILE = [
    "*/ int evil_a = 1; /*",
    'quote" int evil_b = 2; "',
    "line\nint evil_c = 3;",
    "tri??/\nint evil_d = 4;",
    "back\\",
    "caf\u00e9 \u202e\u0000 nul",
    "'''; evil_e = 5 #",
    "__import__('os')",
]


def _hostile_layout(base: dict) -> dict:
    layout = json.loads(json.dumps(base))
    layout["name"] = HOSTILE[0]
    layout["scenario"] = HOSTILE[2]
    for i, spec in enumerate(layout["inputs"]):
        if i < len(HOSTILE):
            spec["name"] = HOSTILE[i]
        spec["unit"] = HOSTILE[(i + 1) % len(HOSTILE)] + "\\"
        spec["description"] = HOSTILE[(i + 2) % len(HOSTILE)] + " */ ??= \\"
    return layout


@pytest.mark.parametrize("numeric", ["float64-libm", "float64-portable", "float32", "fixed"])
def test_hostile_layout_strings_stay_in_comments_and_literals(tmp_path: Path, numeric: str) -> None:
    from codegen.numerics.render_modes import ModeSpec
    from toolkit.commands.export import load_and_compile, rover_outputs

    cc = _cc()
    loaded, program = load_and_compile(ROOT / "champions" / "indoor.pkl", None)
    layout = _hostile_layout(loaded.layout)
    facts = ExportFacts(layout=layout, outputs=rover_outputs(), meta={"command": "x --control-dt 0.1",
                        "scenario": HOSTILE[1]}, source_kind="bundle", source_name=HOSTILE[3],
                        source_sha256="00" * 32, toolkit_version=HOSTILE[4])
    num, _, math = numeric.partition("-")
    spec = None if numeric == "float64-libm" else ModeSpec(num, math or "portable")
    out = tmp_path / "c"
    export_program(program, "c", out, "ctl", spec=spec, facts=facts)
    h = (out / "ctl.h").read_text()
    assert h.isascii() and "\u00e9" not in h
    (out / "use.c").write_text('#include "ctl.h"\nstatic const char *const n[] = CTL_INPUT_NAMES;\n'
                               'static const char *const u[] = CTL_INPUT_UNITS;\n'
                               'int main(void) { return (n[0][0] == \'*\' && u[0][0] != 0) ? 0 : 1; }\n')
    subprocess.run([cc, *CFLAGS, "-o", str(tmp_path / "use"), str(out / "use.c"), str(out / "ctl.c"), "-lm"],
                   check=True)
    assert subprocess.run([str(tmp_path / "use")]).returncode == 0
    # after preprocessing (comments gone, #defines consumed) no payload is code
    pre = subprocess.run([cc, "-std=c99", "-E", "-P", str(out / "ctl.h")], capture_output=True, text=True,
                         check=True).stdout
    assert "evil" not in pre
    # the names reach the string tables byte for byte (C octal escapes are exact)
    man = json.loads((out / "ctl.manifest.json").read_text())
    assert [i["macro"] for i in man["inputs"][:len(HOSTILE)]] == [None] * len(HOSTILE)
    assert man["inputs"][0]["name"] == HOSTILE[0]
    if num != "float32":
        py = tmp_path / "py"
        files = render_files(program, "micropython", "ctl", spec if num != "float64" or math else None, facts)
        src = files["ctl.py"]
        assert src.isascii()
        tree = ast.parse(src)
        assigned = {t.id for node in ast.walk(tree) if isinstance(node, ast.Assign) for t in node.targets
                    if isinstance(t, ast.Name)}
        assert not any("evil" in name for name in assigned)
        py.mkdir()
        ns: dict[str, object] = {}
        exec(compile(src, "ctl.py", "exec"), ns)  # noqa: S102
        assert list(ns["INPUT_NAMES"][:len(HOSTILE)]) == [h[:64] for h in HOSTILE]
        assert "evil_e" not in ns


def test_describe_refuses_macros_for_colliding_or_reserved_names() -> None:
    layout = {"inputs": [{"name": n, "low": 0, "high": 1, "unit": "", "description": ""}
                         for n in ("hazard", "Hazard", "int", "ok_1", "9x")], "lidar_sectors": 0}
    d = describe(5, 2, [0], "c", layout, None)
    assert [i["macro"] for i in d["inputs"]] == [None, None, None, "C_IN_OK_1", None]
    assert describe(3, 2, [], "c", layout, None)["inputs"][0]["name"] == "in0"  # wrong width: not used
    assert d["layout"]["lidar_inputs"] is None and d["inputs"][0]["encoding"] is None  # 0 sectors: no LIDAR block
    huge = dict(layout, lidar_sectors=10**9, lidar_range_m=float("inf"))
    d = describe(5, 2, [0], "c", huge, None)
    assert d["layout"]["lidar_inputs"] is None and d["layout"]["lidar_range_m"] is None


# ---------------------------------------------------------------------------------------------
# repeating an export

def _export(out: Path, *extra: str) -> int:
    return main(["export", str(XOR), "--target", "c", "--out", str(out), *extra])


def test_export_refuses_an_existing_export_unless_forced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fw"
    assert main(["export", str(XOR), "--target", "c", "--math", "portable", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert "portable_math.h" in before
    capsys.readouterr()
    assert main(["export", str(XOR), "--target", "c", "--numeric", "fixed", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--force" in err and "already holds another export" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (out / "main.c").write_text("/* the user's own file */\n")
    assert main(["export", str(XOR), "--target", "c", "--numeric", "fixed", "--out", str(out), "--force"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["controller.c", "controller.h", "controller.manifest.json", "main.c"]  # stale header gone
    assert "int32_t" in (out / "controller.h").read_text()
    # a directory with only unrelated files is not another export
    mine = tmp_path / "src"
    mine.mkdir()
    (mine / "app.c").write_text("int x;\n")
    assert _export(mine) == 0 and (mine / "app.c").read_text() == "int x;\n"


def test_failed_export_leaves_the_old_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "fw"
    assert _export(out) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a: object, **k: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", boom)
    assert _export(out, "--force", "--math", "portable") == 2
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["fw"]  # no temporary directory left


def test_export_name_and_out_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("class", "int", "9lives", "a-b", "None"):
        capsys.readouterr()
        assert main(["export", str(XOR), "--target", "micropython", "--name", bad, "--out", str(tmp_path / bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and bad in err
    assert not any(tmp_path.iterdir())
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            capsys.readouterr()
            assert _export(ro / "fw") == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and "cannot write" in err
        finally:
            ro.chmod(0o755)
    if Path("/proc/self").is_dir():  # unwritable even for root
        capsys.readouterr()
        assert _export(Path("/proc/no-such-dir/fw")) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "cannot write" in err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    capsys.readouterr()
    assert _export(blocker) == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1



def test_ctrnn_micropython_export_keeps_libm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A CTRNN compiles in float64/libm only, so the MicroPython portable default must not refuse it."""
    import pickle

    import test_ctrnn  # the CTRNN tests' evolved genomes (tests/codegen)

    pk = tmp_path / "ctrnn.pkl"
    pk.write_bytes(pickle.dumps(test_ctrnn._evolved(20, 30)))
    assert main(["export", str(pk), "--config", str(test_ctrnn.CONFIG), "--ctrnn", "0.01,0.01",
                 "--target", "micropython", "--out", str(tmp_path / "py")]) == 0
    assert "NOT on: MicroPython VM" in capsys.readouterr().out
