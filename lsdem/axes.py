"""The one place where image axes (z, y, x) become physical axes (x, y, z).

Image arrays (CT volumes, label volumes, masks) are indexed in scikit-image order
``[plane, row, column] = [z, y, x]``; physical vectors and every grid inside lsdem are ordered
``(x, y, z)``. Both functions below are the only conversion between the two.
"""

from __future__ import annotations

import numpy as np

from .errors import ShapeError


def image_to_physical(array_zyx: np.ndarray, spacing_zyx) -> tuple[np.ndarray, np.ndarray]:
    """Re-index an image array and its spacing from (z, y, x) to (x, y, z).

    Parameters
    ----------
    array_zyx : ndarray, shape (nz, ny, nx)
        Image-ordered array. Not modified.
    spacing_zyx : float or sequence of 3 floats
        Voxel size along z, y, x (length units of the scan, usually metres).

    Returns
    -------
    array_xyz : ndarray, shape (nx, ny, nz)
        A view of the input with axes reversed (C-contiguity is not guaranteed).
    spacing_xyz : ndarray, shape (3,)
        Voxel size along x, y, z.
    """
    array_zyx = np.asarray(array_zyx)
    if array_zyx.ndim != 3:
        raise ShapeError(f"image array must be 3-D (z, y, x); got shape {array_zyx.shape}")
    spacing = check_spacing(spacing_zyx, name="spacing_zyx")
    return array_zyx.transpose(2, 1, 0), spacing[::-1].copy()


def image_index_to_physical(index_zyx: np.ndarray, spacing_zyx, origin_zyx=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Physical (x, y, z) position of image voxel indices (z, y, x).

    Parameters
    ----------
    index_zyx : ndarray, shape (..., 3)
        Voxel indices (may be fractional), image order.
    spacing_zyx, origin_zyx : sequence of 3 floats
        Voxel size and position of voxel (0, 0, 0), image order.

    Returns
    -------
    ndarray, shape (..., 3)
        Positions in physical order (x, y, z).
    """
    spacing = check_spacing(spacing_zyx, name="spacing_zyx")
    index = np.asarray(index_zyx, dtype=np.float64)
    pos_zyx = np.asarray(origin_zyx, dtype=np.float64) + index * spacing
    return pos_zyx[..., ::-1].copy()


def check_spacing(spacing, name: str = "spacing", ndim: int = 3) -> np.ndarray:
    """Validate a voxel spacing (scalar or per axis) and return it as float64 array (ndim,).

    Raises
    ------
    ShapeError
        If any entry is not finite or not strictly positive.
    """
    s = np.asarray(spacing, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(ndim, float(s))
    if s.shape != (ndim,):
        raise ShapeError(f"{name} must be a scalar or {ndim} values; got {spacing!r}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ShapeError(f"{name} must be finite and positive; got {spacing!r}")
    return s
