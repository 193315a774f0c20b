"""Refusing an array that a voxel size would make too large, before it is allocated.

A voxel size read from metadata can be absurd (a resolution tag in the wrong unit, a z step of
1e-12 m beside an x step of 1e-5 m). Resampling to cubic voxels or building level-set grids at
such a voxel size asks for arrays of tens of GiB or more, and the machine then swaps or the
process is killed long after the cause was read. :func:`check_allocation` compares what an
array would take with the memory of the machine first, and the message says the bytes and the
value at fault.
"""

from __future__ import annotations

import os

from lsdem.errors import ShapeError

__all__ = ["check_allocation", "physical_memory", "format_bytes"]

#: Assumed memory (bytes) where the operating system does not say.
FALLBACK_MEMORY = 64 * 2**30


def physical_memory() -> int:
    """Bytes of physical memory of this machine (:data:`FALLBACK_MEMORY` where unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return FALLBACK_MEMORY


def format_bytes(n: float) -> str:
    """``n`` bytes in GiB, MiB or bytes, for messages."""
    if n >= 2**30:
        return f"{n / 2**30:.3g} GiB"
    if n >= 2**20:
        return f"{n / 2**20:.3g} MiB"
    return f"{int(n)} bytes"


def check_allocation(n_bytes: float, what: str, cause: str, *, limit: float | None = None, error=ShapeError) -> None:
    """Raise `error` when an array of `n_bytes` would not fit in memory.

    Parameters
    ----------
    n_bytes : float
        Bytes the operation would allocate (a float: the product of absurd dimensions overflows
        integers of fixed size).
    what : str
        The array, as the message names it (``"resampling to 1e-12 m: a grid of (...) float32"``).
    cause : str
        The value at fault and what to do (``"spacing z = 1e-12 m from scan.tif; check the voxel
        size"``).
    limit : float, optional
        Largest bytes accepted; default the physical memory of the machine.
    error : type
        The project exception to raise.
    """
    bound = f"the {format_bytes(physical_memory())} of memory of this machine" if limit is None else None
    limit = physical_memory() if limit is None else float(limit)
    if not n_bytes <= limit:
        bound = bound or f"the limit of {format_bytes(limit)}"
        raise error(f"{what} would need {format_bytes(n_bytes)}, more than {bound}: {cause}")
