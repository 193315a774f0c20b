"""Reading a ``.npz`` file whole: every array in memory and the file closed whatever happens.

``numpy.load`` on a corrupt or foreign file can raise after opening it and leave the handle
open; opening the file here first closes it on every path.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

#: What reading a corrupt, truncated or foreign file can raise.
READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError)


def read_npz(path) -> dict:
    """All arrays of an ``.npz`` file, by name (no pickles).

    Raises
    ------
    OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError
        (:data:`READ_ERRORS`) for a file that cannot be read as an archive of arrays; the caller
        turns them into its own error naming the file.
    """
    with open(Path(path), "rb") as fh, np.load(fh, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}
