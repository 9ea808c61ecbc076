"""neat-python's CTRNN compiled: the C and MicroPython controllers equal `CTRNN.advance` bit for bit.

Genomes are evolved under neat-python's own single-pole CTRNN config (time constants from 0.01,
mutated), as `examples/single-pole-balancing/evolve-ctrnn.py` evolves them, and driven the way that
example drives them: `net.advance(inputs, time_step, time_step)` once per control step. A second
timing (advance 0.03 s in 0.007 s steps) exercises the shortened last sub-step.
"""

from __future__ import annotations

import pickle
import random
from pathlib import Path

import neat
import pytest

from toolkit.cli import main
from toolkit.neat_config import config_from_text

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "tests" / "data" / "reference-genomes" / "single-pole-ctrnn" / "config-ctrnn"


def _evolved(seed: int, mutations: int) -> neat.DefaultGenome:
    cfg = config_from_text(CONFIG.read_text())
    cfg.genome_config.innovation_tracker = neat.innovation.InnovationTracker()
    state = random.getstate()
    random.seed(seed)
    try:
        g = neat.DefaultGenome(seed)
        g.configure_new(cfg.genome_config)
        for i in range(mutations):
            g.mutate(cfg.genome_config)  # time constants, biases, weights and topology as evolution does
            if i % 3 == 0:
                g.mutate_add_connection(cfg.genome_config)  # and a denser recurrent graph than 60 steps give
            if i % 9 == 0:
                g.mutate_add_node(cfg.genome_config)
    finally:
        random.setstate(state)
    return g


@pytest.mark.parametrize(("seed", "timing"), [(20, "0.01,0.01"), (14, "0.03,0.007"), (28, "0.05,0.01")])
@pytest.mark.parametrize("target", ["c", "micropython"])
def test_ctrnn_is_bit_exact(seed: int, timing: str, target: str, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    g = _evolved(seed, 60)  # 15-16 nodes, 21-23 enabled links (seeds chosen for size, not for results)
    assert any(n.time_constant != 1.0 for n in g.nodes.values()) and len(g.connections) > 20
    pk = tmp_path / "winner-ctrnn"
    pk.write_bytes(pickle.dumps(g))
    extra = ["--compilers", "gcc", "--opt-levels=-O0,-O2"] if target == "c" else ["--math", "libm"]
    rc = main(["verify", str(pk), "--config", str(CONFIG), "--ctrnn", timing, "--target", target, "--steps", "0",
               "--random", "300", *extra])
    out = capsys.readouterr().out
    assert rc == 0 and "bit-identical" in out, out


def test_ctrnn_differs_from_recurrent_network() -> None:
    """What the refusal protects against: the same genome as a RecurrentNetwork is another function."""
    from toolkit.sources import CtrnnActivation

    cfg = config_from_text(CONFIG.read_text())
    g = _evolved(20, 60)
    ctrnn = CtrnnActivation(neat.ctrnn.CTRNN.create(g, cfg), 0.01, 0.01)
    rnn = neat.nn.RecurrentNetwork.create(g, cfg)
    rng = random.Random(0)
    diff = 0.0
    for _ in range(200):
        x = [rng.uniform(-1, 1) for _ in range(4)]
        diff = max(diff, max(abs(a - b) for a, b in zip(ctrnn.activate(x), rnn.activate(x), strict=True)))
    assert diff > 1e-3


def test_ctrnn_export_declares_itself(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pk = tmp_path / "winner-ctrnn"
    pk.write_bytes(pickle.dumps(_evolved(14, 60)))
    assert main(["export", str(pk), "--config", str(CONFIG), "--ctrnn", "0.01,0.01", "--target", "c",
                 "--out", str(tmp_path / "out")]) == 0
    c = (tmp_path / "out" / "controller.c").read_text()
    assert "CTRNN.advance(inputs, 0.01, 0.01)" in c
    assert main(["export", str(pk), "--config", str(CONFIG), "--ctrnn", "0.01,0.01", "--target", "c",
                 "--numeric", "float32", "--out", str(tmp_path / "out32")]) == 2
    assert "float64 --math libm only" in capsys.readouterr().err
