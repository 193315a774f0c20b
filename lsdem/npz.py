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


def read_npz(path, error: type[Exception], what: str) -> dict:
    """All arrays of an ``.npz`` file, by name (no pickles).

    Parameters
    ----------
    path : str or Path
    error : type of Exception
        The caller's exception (e.g. ``SurrogateError``).
    what : str
        What the file should be, for the messages ("surrogate file").

    Raises
    ------
    error
        ``"<path>: no such <what>"``, or ``"<path>: not a readable <what> (corrupt or foreign):
        <reason>"`` for a file that cannot be read as an archive of arrays (:data:`READ_ERRORS`).
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {what}")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except READ_ERRORS as exc:
        raise error(f"{path}: not a readable {what} (corrupt or foreign): {exc}") from exc
