"""Make the packages under test importable from the repository root.

Pytest (prepend import mode) puts test folders on ``sys.path``. A test folder named like a package
(``tests/lsdem``, ``tests/imaging``, without ``__init__.py``) would then be imported as an empty
namespace package instead of the editable install, whose import hook runs after the path search.
A regular package anywhere on ``sys.path`` wins over namespace portions, so adding the root is
enough.
"""

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parent.parent)
if _ROOT not in sys.path:
    sys.path.append(_ROOT)
