"""The restricted unpickler refuses real malicious pickles and still loads genuine genomes.

Every malicious payload here would create a marker file if it ran; each test first proves the
payload is live (plain `pickle.loads` creates the marker) where that is safe to do, then asserts
that `safe_loads` raises a `ToolkitError` naming the refused global and that no marker appears.
"""

from __future__ import annotations

import copyreg
import os
import pickle
import shlex
import subprocess
import sys
from pathlib import Path

import neat
import numpy as np
import pytest

from toolkit.errors import ToolkitError
from toolkit.safe_pickle import safe_load, safe_loads

REF = Path(__file__).parents[1] / "data" / "reference-genomes"
BIPEDAL = REF / "bipedal-walker" / "winner-feedforward.pickle"


class _OsSystem:
    def __init__(self, marker: Path) -> None:
        self.cmd = f"touch {shlex.quote(str(marker))}"

    def __reduce__(self):
        return (os.system, (self.cmd,))


class _Popen:
    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (subprocess.Popen, (["touch", self.marker],))


class _Eval:
    def __init__(self, marker: Path, fn=eval) -> None:
        self.code = f"open({str(marker)!r}, 'w').write('pwned')"
        self.fn = fn

    def __reduce__(self):
        return (self.fn, (self.code,))


def _getattr_chain(marker: Path) -> bytes:
    """Hand-assembled protocol 2 stream: getattr(__import__('os'), 'system')('touch marker')."""
    cmd = f"touch {shlex.quote(str(marker))}".encode()
    return (
        b"\x80\x02"
        b"cbuiltins\ngetattr\n"
        b"(cbuiltins\n__import__\n(X\x02\x00\x00\x00ostRX\x06\x00\x00\x00systemtR"
        b"(X" + len(cmd).to_bytes(4, "little") + cmd + b"tR."
    )


def _proto0_global(marker: Path) -> bytes:
    cmd = f"touch {shlex.quote(str(marker))}"
    return f"cos\nsystem\n(V{cmd}\ntR.".encode()


def _proto0_inst(marker: Path) -> bytes:
    cmd = f"touch {shlex.quote(str(marker))}"
    return f"(V{cmd}\nios\nsystem\n.".encode()


def _genome_with(evil: object) -> neat.DefaultGenome:
    genome = pickle.loads(BIPEDAL.read_bytes())
    node = next(iter(genome.nodes.values()))
    node.activation = evil  # deep inside an otherwise valid genome
    return genome


def _payloads(marker: Path) -> dict[str, tuple[bytes, str]]:
    """name -> (pickle bytes, the global the error must name)."""
    genome_evil = _genome_with(_OsSystem(marker))
    return {
        "os.system": (pickle.dumps(_OsSystem(marker)), "posix.system"),
        "os.system-proto0": (pickle.dumps(_OsSystem(marker), protocol=0), "posix.system"),
        "subprocess.Popen": (pickle.dumps(_Popen(marker)), "subprocess.Popen"),
        "builtins.eval": (pickle.dumps(_Eval(marker)), "builtins.eval"),
        "builtins.exec": (pickle.dumps(_Eval(marker, exec)), "builtins.exec"),
        "getattr-chain": (_getattr_chain(marker), "builtins.getattr"),
        "GLOBAL-opcode": (_proto0_global(marker), "os.system"),
        "INST-opcode": (_proto0_inst(marker), "os.system"),
        "nested-in-genome": (pickle.dumps(genome_evil, protocol=4), "posix.system"),
        "nested-in-bundle": (
            pickle.dumps({"format": "rover-toolkit-champion", "genome": genome_evil, "fitness": np.float64(1.0)}),
            "posix.system",
        ),
    }


@pytest.mark.parametrize(
    "name",
    ["os.system", "os.system-proto0", "subprocess.Popen", "builtins.eval", "builtins.exec", "getattr-chain",
     "GLOBAL-opcode", "INST-opcode", "nested-in-genome", "nested-in-bundle"],
)
def test_malicious_pickle_is_refused_and_nothing_runs(tmp_path: Path, name: str) -> None:
    marker = tmp_path / "pwned"
    data, global_name = _payloads(marker)[name]
    with pytest.raises(ToolkitError) as info:
        safe_loads(data)
    assert global_name in str(info.value)
    assert "refused" in str(info.value)
    assert not marker.exists()


def test_payloads_are_live(tmp_path: Path) -> None:
    """The os.system payloads really do run under plain pickle (so the refusal test can fail)."""
    for name in ("os.system", "getattr-chain", "nested-in-genome"):
        marker = tmp_path / "pwned"
        data, _ = _payloads(marker)[name]
        # Run in a child process: plain pickle executes the payload there, not in the test process.
        code = "import pickle,sys; pickle.loads(sys.stdin.buffer.read())"
        subprocess.run([sys.executable, "-c", code], input=data, cwd=Path(__file__).parents[2], check=False,
                       capture_output=True)
        assert marker.exists(), name
        marker.unlink()


def test_extension_registry_goes_through_the_allow_list(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    code = 0x7A51
    module = os.system.__module__
    copyreg.add_extension(module, "system", code)
    try:
        data = pickle.dumps(_OsSystem(marker), protocol=2)
        assert data[2:3] in (b"\x82", b"\x83") and b"system" not in data  # EXT opcode, no GLOBAL
        with pytest.raises(ToolkitError, match="system"):
            safe_loads(data)
    finally:
        copyreg.remove_extension(module, "system", code)
    assert not marker.exists()


def test_numpy_object_arrays_and_dtypes_are_refused() -> None:
    with pytest.raises(ToolkitError, match="refused"):
        safe_loads(pickle.dumps(np.array([1.0, 2.0])))
    forged = pickle.dumps(np.float64(1.0)).replace(b"f8", b"O8")
    with pytest.raises(ToolkitError, match="dtype"):
        safe_loads(forged)


def test_reconstructor_is_limited_to_genome_classes() -> None:
    data = b"ccopyreg\n_reconstructor\n(cbuiltins\nobject\ncbuiltins\nobject\nNtR."
    with pytest.raises(ToolkitError, match="_reconstructor"):
        safe_loads(data)


def test_persistent_ids_are_refused() -> None:
    with pytest.raises(ToolkitError, match="persistent"):
        safe_loads(b"\x80\x04Pabc\n.")


def test_garbage_and_truncated_pickles_are_toolkit_errors() -> None:
    good = BIPEDAL.read_bytes()
    for data in (b"", b"not a pickle", good[: len(good) // 2]):
        with pytest.raises(ToolkitError):
            safe_loads(data)


def test_reference_genome_loads_with_numpy_fitness() -> None:
    genome = safe_load(BIPEDAL)
    plain = pickle.loads(BIPEDAL.read_bytes())
    assert isinstance(genome, neat.DefaultGenome)
    assert type(genome.fitness) is np.float64 and genome.fitness == plain.fitness
    assert list(genome.nodes) == list(plain.nodes)
    assert list(genome.connections) == list(plain.connections)
    for key, cg in plain.connections.items():
        assert genome.connections[key].weight == cg.weight


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_bundle_shaped_dicts_round_trip_every_protocol(protocol: int) -> None:
    genome = pickle.loads(BIPEDAL.read_bytes())
    bundle = {
        "format": "rover-toolkit-champion", "format_version": 1, "genome": genome, "config_text": "[NEAT]\n",
        "layout": {"inputs": [{"name": "a", "low": 0.0, "high": 1.0}], "lidar_sectors": None},
        "fitness": np.float64(12.5), "seed": 3, "feed_forward": True, "tags": {"x", "y"}, "raw": b"\x00\xff",
    }
    back = safe_loads(pickle.dumps(bundle, protocol=protocol))
    assert back["fitness"] == 12.5 and type(back["fitness"]) is np.float64
    assert back["tags"] == {"x", "y"} and back["raw"] == b"\x00\xff"
    assert list(back["genome"].connections) == list(genome.connections)


def test_missing_file_is_a_toolkit_error(tmp_path: Path) -> None:
    with pytest.raises(ToolkitError, match="cannot read"):
        safe_load(tmp_path / "nope.pkl")
