"""Make the test helpers (tests/_naive.py, tests/lsdem/_shapes.py) importable by module name."""

import sys
from pathlib import Path

for _p in (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))
