"""Untrusted files and bad input: nothing a file says runs, every command refuses the same files.

A champion bundle is a file people share. These tests take the shipped indoor champion, plant a
hostile value in one field at a time (a C comment breaker carrying a constructor that calls
`system`, newlines, non-ASCII, NaN, a cycle, a custom function, an unknown scenario), and feed the
same file to every command: each must answer one line on stderr with exit status 2 and leave no
trace of the payload. Then the escaping itself is checked where it matters, on rendered firmware
sources compiled with -Werror, with the validation bypassed.
"""

from __future__ import annotations

import copy
import math
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import neat
import pytest

from toolkit.cli import main

REPO = Path(__file__).resolve().parents[2]
CHAMPION = REPO / "champions" / "indoor.pkl"
MARK = "PWNED_BY_BUNDLE"
try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401

    _HAVE_RL = True
except ImportError:  # the [rl] extra is optional
    _HAVE_RL = False


def _payload(tmp: Path) -> str:
    return (f'x */ __attribute__((constructor)) static void pwn(void) {{ system("touch {tmp / MARK}"); }} /* '
            f"\n\"'\\??/ \u2028 é")


def _base() -> dict:
    """The shipped champion as this toolkit writes it (format 2: with its run spec)."""
    from toolkit.bundle import ChampionBundle

    return ChampionBundle.load(CHAMPION).to_dict()


def _mut_spec_path(d: dict, p: str) -> None:
    d["spec"]["search"]["transfer"]["init_from"] = p


def _mut_spec_neat_item(d: dict, p: str) -> None:
    d["spec"]["neat"]["DefaultGenome"] = {"activation_default": "tanh\nnum_inputs = 3"}


def _mut_spec_ignored(d: dict, p: str) -> None:
    d["spec"]["search"]["ignore_inputs"] = ["no_such_input"]


def _mut_spec_scenario(d: dict, p: str) -> None:
    d["spec"]["env"]["scenario"] = "rescue"


def _mut_spec_nan(d: dict, p: str) -> None:
    d["spec"]["env"]["control_dt"] = math.nan


def _mut_layout_name(d: dict, p: str) -> None:
    d["layout"]["name"] = p


def _mut_input_name(d: dict, p: str) -> None:
    d["layout"]["inputs"][0]["name"] = p


def _mut_input_unit(d: dict, p: str) -> None:
    d["layout"]["inputs"][-1]["unit"] = p


def _mut_scenario(d: dict, p: str) -> None:
    d["scenario"] = p


def _mut_command(d: dict, p: str) -> None:
    d["command"] = p


def _mut_created(d: dict, p: str) -> None:
    d["created"] = p


def _mut_version(d: dict, p: str) -> None:
    d["toolkit_version"] = p


def _mut_layout_scenario(d: dict, p: str) -> None:
    d["layout"]["scenario"] = "rescue"


def _mut_nan_weight(d: dict, p: str) -> None:
    next(iter(d["genome"].connections.values())).weight = math.nan


def _mut_nan_bias(d: dict, p: str) -> None:
    d["genome"].nodes[0].bias = math.inf


def _mut_cycle(d: dict, p: str) -> None:
    g = d["genome"]
    cg = neat.genes.DefaultConnectionGene((0, 0), innovation=10**6)
    cg.weight, cg.enabled = 0.5, True
    g.connections[(0, 0)] = cg


def _mut_custom_activation(d: dict, p: str) -> None:
    d["genome"].nodes[0].activation = "my_act"


def _mut_ctrnn(d: dict, p: str) -> None:
    d["genome"].nodes[0].time_constant = 0.25


def _mut_string_key(d: dict, p: str) -> None:
    g = d["genome"]
    g.connections[("a", 0)] = next(iter(g.connections.values()))


BAD_BUNDLES = {
    "layout-name": (_mut_layout_name, "layout name"),
    "input-name": (_mut_input_name, "inputs differ"),
    "input-unit": (_mut_input_unit, "inputs differ"),
    "scenario": (_mut_scenario, "not a known scenario"),
    "command": (_mut_command, "bundle command holds the character"),
    "created": (_mut_created, "bundle created"),
    "version": (_mut_version, "toolkit_version"),
    "layout-scenario": (_mut_layout_scenario, "layout"),
    "nan-weight": (_mut_nan_weight, "NaN and infinite"),
    "inf-bias": (_mut_nan_bias, "NaN and infinite"),
    "ff-cycle": (_mut_cycle, "cycle"),
    "custom-activation": (_mut_custom_activation, "not a neat-python built-in"),
    "ctrnn": (_mut_ctrnn, "CTRNN"),
    "string-key": (_mut_string_key, "connection gene"),
    "spec-path": (_mut_spec_path, "bundle spec"),
    "spec-neat-item": (_mut_spec_neat_item, "bundle spec"),
    "spec-ignored": (_mut_spec_ignored, "ignores inputs"),
    "spec-scenario": (_mut_spec_scenario, "its spec says"),
    "spec-nan": (_mut_spec_nan, "control_dt"),
}


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("bad")
    out = {}
    for name, (mutate, _match) in BAD_BUNDLES.items():
        d = copy.deepcopy(_base())
        mutate(d, _payload(tmp))
        path = tmp / f"{name}.pkl"
        path.write_bytes(pickle.dumps(d, protocol=4))
        out[name] = path
    return out


def _commands(path: Path, tmp: Path) -> dict[str, list[str]]:
    return {
        "inspect": ["inspect", str(path)],
        "export": ["export", str(path), "--target", "c", "--out", str(tmp / "out")],
        "verify": ["verify", str(path), "--target", "c", "--steps", "0", "--random", "2"],
        "eval": ["eval", str(path), "--trials", "1", "--baselines", "none"],
        "sitl": ["sitl", str(path), "--bus", "can", "--steps", "5"],
        "evolve --init-from": ["evolve", "--scenario", "indoor", "--set", f"search.transfer.init_from={path}",
                               "--out", str(tmp / "out"), "--generations", "1", "--pop", "4"],
        **({"finetune": ["finetune", str(path), "--out", str(tmp / "out"), "--steps", "64"]} if _HAVE_RL else {}),
    }


@pytest.mark.parametrize("case", sorted(BAD_BUNDLES))
def test_every_command_refuses_the_same_bad_bundle(case: str, bad_files: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = bad_files[case]
    match = BAD_BUNDLES[case][1]
    for command, argv in _commands(path, tmp_path).items():
        rc = main(argv)
        captured = capsys.readouterr()
        err = captured.err.strip()
        assert rc == 2, f"{command} on {case}: rc {rc}\n{captured.out}\n{err}"
        assert len(err.splitlines()) == 1, f"{command} on {case}: not one line:\n{err}"
        assert match in err, f"{command} on {case}: {err}"
        assert "Traceback" not in err
        assert not (tmp_path / "out").exists(), f"{command} on {case} wrote an export"
    assert not (path.parent / MARK).exists()


def test_the_payload_never_runs_end_to_end(bad_files: dict[str, Path], tmp_path: Path) -> None:
    """The original report: a hostile layout name through the real CLI, sitl on both buses."""
    for bus in ("can", "mavlink"):
        proc = subprocess.run([sys.executable, "-m", "toolkit.cli", "sitl", str(bad_files["layout-name"]), "--bus", bus,
                               "--steps", "5"], capture_output=True, text=True, cwd=REPO, timeout=120)
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (bad_files["layout-name"].parent / MARK).exists()


def test_size_limits_are_refused_and_can_be_raised(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from toolkit.validation import LIMITS

    saved = (LIMITS.max_nodes, LIMITS.max_links)
    try:
        assert main(["--max-links", "3", "inspect", str(CHAMPION)]) == 2
        err = capsys.readouterr().err
        assert "above the limits" in err and "--max-links" in err and len(err.strip().splitlines()) == 1
        assert main(["--max-links", "100000", "inspect", str(CHAMPION)]) == 0
    finally:
        LIMITS.max_nodes, LIMITS.max_links = saved


# ---------------------------------------------------------------------------------------------
# escaping, with the validation bypassed: the second line of defence
# ---------------------------------------------------------------------------------------------

HOSTILE = [
    '*/ int pwned = system("id"); /*',
    "a\nb */ #include </etc/passwd>",
    'quote " and \\ backslash ??/',
    "trailing backslash \\",
    "unicode \u2028 line separator and é",
    "}}{{ jinja {% raw %}",
]


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
@pytest.mark.parametrize("text", HOSTILE)
def test_firmware_sources_neutralise_hostile_layout_names(text: str, tmp_path: Path) -> None:
    import dataclasses

    import cantools

    from hil import wire
    from hil.build import render_layout_sources
    from sim.layout import make_layout

    wl = dataclasses.replace(wire.wire_layout(make_layout("indoor").to_dict()), name=text)
    sources = render_layout_sources(wl, wire.MavScales())
    (tmp_path / "fw_layout.h").write_text(sources["fw_layout.h"])
    (tmp_path / "t.c").write_text('#include "fw_layout.h"\nint main(void) { return FW_NUM_INPUTS > 0 ? 0 : 1; }\n')
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-E", "t.c"],
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "system" not in proc.stdout and "pwned" not in proc.stdout  # comments are gone after -E
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-o", "t", "t.c"],
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    db = cantools.database.load_string(sources["rover_can.dbc"], database_format="dbc")
    assert db.messages


@pytest.mark.parametrize("text", HOSTILE)
def test_escapers_are_inert(text: str) -> None:
    import ast

    from codegen import text as esc

    c = esc.c_comment(text)
    assert "*/" not in c and "/*" not in c and "\n" not in c and "??" not in c and not c.endswith("\\")
    assert ast.literal_eval(esc.py_string(text)) == text
    assert "\n" not in esc.py_comment(text)
    lit = esc.c_string(text)
    assert lit.startswith('"') and lit.endswith('"') and '"' not in lit[1:-1].replace('\\"', "")
    assert '"' not in esc.dbc_string(text)
    with pytest.raises(ValueError):
        esc.checked_identifier(text)
    for word in ("class", "int", "None", "main"):
        with pytest.raises(ValueError):
            esc.checked_identifier(word)


def test_templates_refuse_unfiltered_control_characters() -> None:
    from codegen.templating import UnsafeTemplateValue, environment

    env = environment()
    with pytest.raises(UnsafeTemplateValue):
        env.from_string("/* {{ s }} */").render(s="a\u2028b")
    assert env.from_string("/* {{ s | c_comment }} */").render(s="*/\u2028") == "/* * /? */"


@pytest.mark.skipif(shutil.which("dot") is None, reason="needs Graphviz")
def test_graph_labels_are_quoted(tmp_path: Path) -> None:
    from codegen.graph import to_dot
    from toolkit.commands.export import load_and_compile

    _loaded, program = load_and_compile(str(CHAMPION), None)
    names = [HOSTILE[i % len(HOSTILE)] + ' "]; n0 -> n1; x [label="' for i in range(program.num_inputs)]
    dot = to_dot(program, names)
    proc = subprocess.run(["dot", "-Tsvg"], input=dot, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------------------------------------
# malformed network JSON and other sources
# ---------------------------------------------------------------------------------------------

def _xor_json() -> dict:
    import json

    return json.loads((REPO / "tests" / "data" / "reference-genomes" / "xor-json" / "xor_winner.json").read_text())


JSON_CASES = {
    "deep": None,
    "metadata": lambda d: d.update(metadata="oops"),
    "nodes-null": lambda d: d.update(nodes=None),
    "connections-str": lambda d: d.update(connections="x"),
    "id-float": lambda d: d["nodes"][-1].update(id=1.5),
    "num-inputs-str": lambda d: d["topology"].update(num_inputs="two"),
    "topology-list": lambda d: d.update(topology=[1]),
    "meta-control": lambda d: d.update(metadata={"note": "a\nb"}),
    "iznn": lambda d: d.update(network_type="iznn"),
}


@pytest.mark.parametrize("case", sorted(JSON_CASES))
def test_malformed_json_is_one_line(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    path = tmp_path / "bad.json"
    if case == "deep":
        path.write_text('{"topology": ' + "[" * 100_000 + "]" * 100_000 + ', "nodes": [], "connections": []}')
    else:
        if not (REPO / "tests" / "data" / "reference-genomes" / "xor-json" / "xor_winner.json").exists():
            pytest.skip("xor JSON export not in tests/data")
        d = _xor_json()
        JSON_CASES[case](d)
        path.write_text(json.dumps(d))
    rc = main(["inspect", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_argparse_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["export"], ["verify", str(CHAMPION), "--steps", "-1"], ["verify", str(CHAMPION), "--random", "x"],
                 ["verify", str(CHAMPION), "--episodes", "0"], ["nosuchcommand"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
    with pytest.raises(SystemExit) as exc:
        main(["export", "--help"])
    assert exc.value.code == 0
    assert "--target" in capsys.readouterr().out


def test_verify_refuses_bad_paths_and_compilers_before_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "adir").mkdir()
    for extra, match in ((["--report", str(tmp_path / "adir")], "is a directory"),
                         (["--compilers", "no-such-cc"], "not a compiler"),
                         (["--keep", str(CHAMPION)], "not a directory")):
        rc = main(["verify", str(CHAMPION), "--target", "c", *extra])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and match in err and len(err.splitlines()) == 1, err


def test_checkpoint_decompression_is_bounded(tmp_path: Path) -> None:
    import gzip

    from toolkit.checkpoints import restore_checkpoint
    from toolkit.errors import ToolkitError
    from toolkit.validation import LIMITS

    bomb = tmp_path / "bomb.gz"
    with gzip.open(bomb, "wb") as f:
        block = b"\0" * (1 << 20)
        for _ in range(LIMITS.max_file_bytes // len(block) + 2):
            f.write(block)
    assert bomb.stat().st_size < 1_000_000
    with pytest.raises(ToolkitError, match="inflates to more than"):
        restore_checkpoint(bomb)
    with pytest.raises(ToolkitError, match="directory"):
        restore_checkpoint(tmp_path)


def _ctrnn_genome(tmp_path: Path) -> tuple[Path, Path]:
    """A genome evolved under neat-python's single-pole CTRNN config (time constants 0.01, mutated)."""
    import random

    from toolkit.neat_config import config_from_text

    text = (REPO / "tests" / "data" / "reference-genomes" / "single-pole-ctrnn" / "config-ctrnn").read_text()
    cfg = config_from_text(text)
    random.seed(3)
    cfg.genome_config.innovation_tracker = neat.innovation.InnovationTracker()
    g = neat.DefaultGenome(1)
    g.configure_new(cfg.genome_config)
    for _ in range(10):
        g.mutate(cfg.genome_config)
    pk, ini = tmp_path / "winner-ctrnn", tmp_path / "config-ctrnn"
    pk.write_bytes(pickle.dumps(g))
    ini.write_text(text)
    return pk, ini


def test_ctrnn_is_refused_by_name_without_its_timing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without --ctrnn a CTRNN genome is refused by name (compiled as a RecurrentNetwork it is another function)."""
    pk, ini = _ctrnn_genome(tmp_path)
    for argv in (["inspect", str(pk), "--config", str(ini)],
                 ["export", str(pk), "--config", str(ini), "--target", "c", "--out", str(tmp_path / "o")],
                 ["export", str(pk), "--config", str(ini), "--target", "micropython", "--out", str(tmp_path / "o")],
                 ["verify", str(pk), "--config", str(ini), "--target", "c", "--steps", "0"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "CTRNN" in err and "--ctrnn" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
    assert main(["inspect", str(CHAMPION), "--ctrnn", "0.1,0.1"]) == 2  # a bundle is never a CTRNN
    assert "--ctrnn applies to a plain pickled" in capsys.readouterr().err
    for bad in ("0.1", "0,0.1", "x,y", "nan,0.1"):
        assert main(["inspect", str(pk), "--config", str(ini), "--ctrnn", bad]) == 2
        assert "--ctrnn" in capsys.readouterr().err


def test_iznn_is_refused_as_spiking_not_malicious(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import neat.iznn

    g = neat.iznn.IZGenome(1)
    pk = tmp_path / "winner-iznn"
    pk.write_bytes(pickle.dumps(g))
    assert main(["inspect", str(pk), "--config", str(REPO / "tests" / "data" / "reference-genomes" / "single-pole-ctrnn" / "config-ctrnn")]) == 2
    err = capsys.readouterr().err
    assert "spiking networks are not supported" in err and "malicious" not in err
