"""tests/perf fixtures. Helpers live in `perf_synthetic` (a uniquely named module: every test
directory has a conftest.py, so `from conftest import ...` could pick up another directory's)."""

from __future__ import annotations

from typing import Any

import pytest

from toolkit import neat_speedups


@pytest.fixture(autouse=True)
def _restore_neat() -> Any:
    """Every test leaves neat-python unpatched, whatever it did (other suites share the process)."""
    yield
    neat_speedups.uninstall()
