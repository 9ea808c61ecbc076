"""`toolkit inspect`, `export` and `verify` end to end: exit codes, files, reports."""

from __future__ import annotations

import json
import math
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main

ROOT = Path(__file__).parents[2]
REF = ROOT / "tests" / "data" / "reference-genomes"
BIPEDAL = REF / "bipedal-walker" / "winner-feedforward.pickle"
BIPEDAL_CFG = REF / "bipedal-walker" / "config-feedforward"
XOR = REF / "xor-json" / "xor_winner.json"
FAST = ["--opt-levels=-O0,-O3"]


def test_export_c_and_micropython(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(BIPEDAL), "--config", str(BIPEDAL_CFG), "--target", "c", "--out", str(tmp_path / "c")]) == 0
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["controller.c", "controller.h",
                                                                  "controller.manifest.json"]
    h = (tmp_path / "c" / "controller.h").read_text()
    assert "#define CONTROLLER_NUM_INPUTS  24" in h and "#define CONTROLLER_NUM_OUTPUTS 4" in h
    assert "#define CONTROLLER_NUM_USED_INPUTS 9" in h
    assert main(["export", str(XOR), "--target", "micropython", "--name", "xor_nn", "--out", str(tmp_path / "py")]) == 0
    src = (tmp_path / "py" / "xor_nn.py").read_text()
    imports = [ln for ln in src.splitlines() if ln.startswith(("import", "from"))]
    assert imports == ["import math"]
    assert "9 of 24 used" in capsys.readouterr().out


def test_export_name_prefix_builds(tmp_path: Path) -> None:
    assert main(["export", str(XOR), "--target", "c", "--name", "rover_nn", "--out", str(tmp_path)]) == 0
    h = (tmp_path / "rover_nn.h").read_text()
    assert "void rover_nn_activate(const double *in, double *out);" in h and "ROVER_NN_NUM_USED_INPUTS" in h
    main_c = tmp_path / "main.c"
    main_c.write_text('#include "rover_nn.h"\nint main(void){double i[ROVER_NN_NUM_INPUTS]={1.0,0.0};'
                      "double o[ROVER_NN_NUM_OUTPUTS];rover_nn_reset();rover_nn_activate(i,o);"
                      "return (o[0] > 0.5 && rover_nn_used_inputs[0] == 0) ? 0 : 1;}\n")
    for cc in ("gcc", "clang"):
        if shutil.which(cc):
            exe = tmp_path / f"m-{cc}"
            subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-ffp-contract=off", "-O2",
                            "-o", str(exe), str(main_c), str(tmp_path / "rover_nn.c"), "-lm"], check=True)
            assert subprocess.run([str(exe)]).returncode == 0


def test_export_errors_leave_nothing_behind(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "out"
    blocker.write_text("a file, not a directory")
    assert main(["export", str(XOR), "--target", "c", "--out", str(blocker)]) == 2
    assert main(["export", str(XOR), "--target", "c", "--name", "9bad", "--out", str(tmp_path / "x")]) == 2
    assert main(["export", str(BIPEDAL), "--target", "c", "--out", str(tmp_path / "y")]) == 2  # needs --config
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert "--config" in capsys.readouterr().err


def test_malicious_pickle_via_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    p = tmp_path / "champion.pkl"
    p.write_bytes(pickle.dumps({"format": "rover-toolkit-champion", "genome": Evil()}))
    for cmd in ("inspect", "export", "verify"):
        extra = ["--target", "c", "--out", str(tmp_path / "o")] if cmd == "export" else []
        assert main([cmd, str(p), *extra]) == 2
        assert not marker.exists()
    assert "refused to unpickle global" in capsys.readouterr().err


def test_inspect_prints_report_ir_and_draws(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if not shutil.which("dot"):
        pytest.skip("graphviz not installed")
    for suffix in ("svg", "png"):
        out = tmp_path / f"net.{suffix}"
        assert main(["inspect", str(BIPEDAL), "--config", str(BIPEDAL_CFG), "--graph", str(out),
                     "--json", str(tmp_path / "ir.json")]) == 0
        assert out.stat().st_size > 500
    text = capsys.readouterr().out
    assert "program: 11 node evaluations, 22 links" in text and '"format": "rover-toolkit-ir"' in text
    doc = json.loads((tmp_path / "ir.json").read_text())
    assert doc["pruning"]["used_inputs"] == [0, 3, 4, 5, 6, 11, 19, 22, 23]
    assert (tmp_path / "net.svg").read_text().lstrip().startswith(("<?xml", "<svg"))


@pytest.mark.parametrize("target", ["c", "micropython"])
def test_verify_reference_genomes(tmp_path: Path, target: str, capsys: pytest.CaptureFixture[str]) -> None:
    rep = tmp_path / "r.json"
    assert main(["verify", str(BIPEDAL), "--config", str(BIPEDAL_CFG), "--target", target, *FAST,
                 "--random", "300", "--report", str(rep)]) == 0
    r = json.loads(rep.read_text())
    assert r["bit_identical"] is True and r["targets"]
    if target == "c":
        assert {t["compiler"] for t in r["targets"]} == {"gcc", "clang"}
        assert all("-ffp-contract=off" in t["flags"] and "-std=c99" in t["flags"] for t in r["targets"])
    assert all(t["open_loop"]["compared"] > 500 for t in r["targets"])
    assert main(["verify", str(XOR), "--target", target, *FAST, "--random", "200"]) == 0
    assert "bit-identical" in capsys.readouterr().out


def test_verify_detects_a_one_ulp_change(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c"
    assert main(["export", str(XOR), "--target", "c", "--out", str(out)]) == 0
    c = (out / "controller.c").read_text()

    m = re.search(r"z = (\(?-?0x1\.[0-9a-f]{13}p[+-]\d+\)?) \+ z;", c)
    lit = m.group(1)
    nxt = math.nextafter(float.fromhex(lit.strip("()")), math.inf)  # one ulp up: a single bias bit
    bumped = f"({nxt.hex()})" if nxt < 0 else nxt.hex()
    (out / "controller.c").write_text(c.replace(f"z = {lit} + z;", f"z = {bumped} + z;", 1))
    rep = tmp_path / "r.json"
    assert main(["verify", str(XOR), "--target", "c", "--sources", str(out), "--compilers", "gcc",
                 "--opt-levels=-O2", "--report", str(rep)]) == 1
    text = capsys.readouterr().out
    assert "MISMATCH" in text and "neat:" in text and "target:" in text
    r = json.loads(rep.read_text())
    assert r["bit_identical"] is False
    first = r["targets"][0]["open_loop"]["first_mismatches"][0]
    assert first["neat_hex"] != first["target_hex"] and first["inputs_hex"]
    assert "verified sources" in first["first_differing_node"]["note"]


def test_verify_names_the_first_differing_node(tmp_path: Path) -> None:
    """A trace build rendered from a *different* program pinpoints the node that differs."""
    import neat
    from codegen_helpers import config, genome

    from codegen.ir import compile_genome
    from codegen.verify import NeatReference, build_c, first_differing_node

    cfg = config(2, 1)
    g = genome([(0, "tanh", "sum", 0.1, 1.0), (3, "relu", "sum", 0.2, 1.0), (4, "sigmoid", "sum", 0.0, 1.0)],
               [(-1, 3, 1.0), (3, 4, 2.0), (4, 0, 1.0), (-2, 0, 1.0)])
    prog = compile_genome(g, cfg.genome_config)
    g.nodes[4].bias = 1e-3  # the reference now differs at node 4 (and, through it, node 0)
    make = lambda: NeatReference(lambda: neat.nn.FeedForwardNetwork.create(g, cfg), False)  # noqa: E731
    tb = build_c(prog, tmp_path, "gcc" if shutil.which("gcc") else "clang", "-O0", trace=True)
    node = first_differing_node(prog, make, tb, [[0.5, 0.25]], 0)
    assert node["key"] == 4 and node["activation"] == "sigmoid"


def test_cli_subprocess_exit_codes(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "toolkit.cli"]
    ok = subprocess.run([*exe, "inspect", str(XOR)], cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0 and "rover-toolkit-ir" in ok.stdout
    bad = subprocess.run([*exe, "inspect", str(tmp_path / "missing.pkl")], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def _sim_bundle(tmp_path: Path, feed_forward: bool, seed: int) -> Path:
    from codegen_zoo import make_genome, zoo_config_text

    from toolkit.bundle import ChampionBundle
    from toolkit.neat_config import config_from_text

    sim_layout = pytest.importorskip("sim.layout")
    layout = sim_layout.make_layout()
    text = zoo_config_text(feed_forward, layout.width, 2, 2)
    g, _cfg = make_genome(seed, feed_forward, 30, layout.width, 2, 2, config_from_text(text))
    path = tmp_path / f"champion-{seed}.pkl"
    ChampionBundle(g, text, layout.to_dict(), "indoor", seed, 0.0, feed_forward=feed_forward).save(path)
    return path


@pytest.mark.parametrize("feed_forward", [True, False])
def test_verify_closed_loop_on_a_bundle(tmp_path: Path, feed_forward: bool) -> None:
    bundle = _sim_bundle(tmp_path, feed_forward, 5)
    rep = tmp_path / "r.json"
    for target in ("c", "micropython"):
        assert main(["verify", str(bundle), "--target", target, "--steps", "120", "--seed", "3", *FAST,
                     "--random", "200", "--report", str(rep)]) == 0
        r = json.loads(rep.read_text())
        cl = r["closed_loop"]
        assert r["bit_identical"] and cl["reference_steps"] > 0
        assert all(t["identical"] and t["steps"] == cl["reference_steps"] for t in cl["targets"])
        assert sum(n for k, n in r["open_loop"]["sequences"].items() if k.startswith("sim-trace")) == cl["reference_steps"]
        assert len(cl["episodes"]) == 3
