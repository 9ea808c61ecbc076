"""Data flows one way: sim -> toolkit (evolve, bundle) -> codegen -> targets -> hil (SITL).

The stages below the command layer must not reach up: sim imports none of codegen, hil, toolkit;
codegen imports neither hil nor toolkit; hil imports no toolkit; and no package reads tests/.
Function-level imports count too (an arrow hidden inside a function is still an arrow).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FORBIDDEN = {
    "sim": ("codegen", "hil", "toolkit", "tests"),
    "codegen": ("hil", "toolkit", "tests"),
    "hil": ("toolkit", "tests"),
    "firmware_templates": ("codegen", "hil", "toolkit", "sim", "tests"),
}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_upward_imports(package: str) -> None:
    bad = []
    for path in sorted((REPO / package).rglob("*.py")):
        for line, module in _imports(path):
            if module.split(".")[0] in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_package_reads_the_tests_folder(package: str) -> None:
    bad = [str(p.relative_to(REPO)) for p in sorted((REPO / package).rglob("*.py"))
           if '"tests"' in p.read_text() or "'tests'" in p.read_text()]
    assert not bad, bad
