import sys
from pathlib import Path

# zoo.py / multi.py are test helpers next to the tests.
sys.path.insert(0, str(Path(__file__).parent))
