import sys
from pathlib import Path

# codegen_zoo.py, codegen_multi.py, codegen_helpers.py are test helpers next to the tests.
sys.path.insert(0, str(Path(__file__).parent))

# Import the simulator now, while sys.path is still clean: once pytest collects a test module that
# sits directly in tests/ it prepends tests/ to sys.path, and with the editable install `import sim`
# would then resolve to the tests/sim directory (a namespace package) instead of the real one.
try:
    import sim  # noqa: F401
except ImportError:  # the closed-loop tests skip without a simulator
    pass
