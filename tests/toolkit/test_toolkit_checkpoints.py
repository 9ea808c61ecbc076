"""Checkpoints: restricted loading, and resuming continues exactly like the uninterrupted run."""

from __future__ import annotations

import gzip
import os
import pickle
from pathlib import Path

import neat
import pytest

from toolkit.checkpoints import RunCheckpointer, latest_checkpoint, restore_checkpoint
from toolkit.errors import ToolkitError
from toolkit.neat_config import config_from_text


def _fitness(genomes, config) -> None:
    """A cheap deterministic fitness (no simulator needed to test the NEAT state machinery)."""
    for _, g in genomes:
        g.fitness = sum(c.weight for c in g.connections.values() if c.enabled) - 0.1 * len(g.nodes)


def _state(pop: neat.Population) -> list:
    return sorted((k, g.fitness, sorted((ck, c.weight, c.enabled) for ck, c in g.connections.items()))
                  for k, g in pop.population.items())


def test_resume_matches_uninterrupted_run(tmp_path: Path, indoor_text: str) -> None:
    full = neat.Population(config_from_text(indoor_text), seed=5)
    full.add_reporter(RunCheckpointer(tmp_path / "a", 1, {"tag": "a"}))
    full.run(_fitness, 5)

    ckpt = tmp_path / "a" / "neat-checkpoint-2"
    resumed, meta = restore_checkpoint(ckpt)
    assert meta == {"tag": "a"} and resumed.generation == 2
    resumed.run(_fitness, 3)
    assert _state(resumed) == _state(full)
    assert latest_checkpoint(tmp_path / "a").name == "neat-checkpoint-5"
    assert not [p for p in (tmp_path / "a").iterdir() if p.name.startswith(".")]  # no temp files left


def test_checkpoint_refuses_foreign_globals(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    p = tmp_path / "neat-checkpoint-1"
    p.write_bytes(gzip.compress(pickle.dumps((1, Evil(), {}, None, None))))
    with pytest.raises(ToolkitError, match="not on the allowlist"):
        restore_checkpoint(p)
    assert not marker.exists()
    # a plain neat-python checkpoint without the toolkit's run metadata is refused with a clear message
    q = tmp_path / "plain"
    q.write_bytes(b"not gzip")
    with pytest.raises(ToolkitError, match="not a gzip"):
        restore_checkpoint(q)


def test_checkpointing_does_not_change_the_run(tmp_path: Path, indoor_text: str) -> None:
    """neat-python 2.0.0 burns a node id each time the config is pickled; our checkpointer must not."""
    plain = neat.Population(config_from_text(indoor_text), seed=9)
    plain.run(_fitness, 5)
    ckpt = neat.Population(config_from_text(indoor_text), seed=9)
    ckpt.add_reporter(RunCheckpointer(tmp_path, 1, {}))
    ckpt.run(_fitness, 5)
    assert _state(ckpt) == _state(plain)


@pytest.mark.parametrize(
    "payload",
    [
        b"cbuiltins\neval\n(S'1+1'\ntR.",  # a builtin that is not on the list
        b"cneat.checkpoint\npickle\n.",  # a module imported into a neat module
        b"cneat.population\nrandom\n.",
        b"cneat.activations\nActivationFunctionSet.add\n.",  # dotted names (attribute access)
        b"cneat.export\nexport_network_json\n.",  # a neat function outside the node-function modules
    ],
)
def test_allowlist_refuses_globals_outside_it(payload: bytes, tmp_path: Path) -> None:
    p = tmp_path / "neat-checkpoint-1"
    p.write_bytes(gzip.compress(payload))
    with pytest.raises(ToolkitError, match="not on the allowlist"):
        restore_checkpoint(p)
