"""tests/rl: the optional RL extra (torch, stable-baselines3). Every module skips cleanly without torch."""

import sys
from pathlib import Path

# The codegen zoo (random genomes from neat-python's own mutation operators) lives next to its tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "codegen"))

try:  # import the real simulator before tests/ lands on sys.path (see tests/codegen/conftest.py)
    import sim  # noqa: F401
except ImportError:
    pass

ROOT = Path(__file__).resolve().parents[2]
CHAMPION = ROOT / "champions" / "indoor.pkl"
REFERENCE = ROOT / "tests" / "data" / "reference-genomes"
