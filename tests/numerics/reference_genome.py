"""neat-python's BipedalWalker winner as a compiled program, for the numeric-mode tests.

Why here and not in codegen: the file lives in tests/data (a user's install has no tests/), and
loading a pickle goes through the toolkit's safe loader, which codegen does not import.
"""

from __future__ import annotations

from pathlib import Path

from codegen.ir import Program, compile_genome
from toolkit.sources import load_source

REFERENCE_GENOME = Path(__file__).resolve().parents[1] / "data" / "reference-genomes" / "bipedal-walker"


def reference_genome() -> Program:
    """The BipedalWalker winner (24 inputs, 4 outputs): a real evolved ~50-weight genome."""
    src = load_source(REFERENCE_GENOME / "winner-feedforward.pickle", REFERENCE_GENOME / "config-feedforward")
    return compile_genome(src.genome, src.config.genome_config, src.feed_forward)
