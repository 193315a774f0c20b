"""The grey-value volume type shared by reading, preprocessing, phantoms and segmentation."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lsdem.axes import check_spacing
from lsdem.errors import ShapeError

__all__ = ["Volume"]


def _read_only_copy(values, name: str) -> np.ndarray:
    out = np.array(values, dtype=np.float64).reshape(-1)
    if out.shape == (1,):
        out = np.full(3, out[0])
    if out.shape != (3,):
        raise ShapeError(f"{name} must be a scalar or 3 values (z, y, x); got {values!r}")
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Volume:
    """A 3-D scan: grey values on a regular grid with physical voxel size.

    Parameters
    ----------
    data : ndarray, shape (nz, ny, nx)
        Grey values in scikit-image order (plane, row, column) = (z, y, x). Stored as given (not
        copied, so a memory-mapped array stays on disk); treat it as read-only.
    spacing : float or sequence of 3 floats, optional
        Voxel size along (z, y, x), in ``meta["units"]`` (metres unless said otherwise). A scalar
        means isotropic voxels. Default 1.0.
    origin : sequence of 3 floats, optional
        Position of the centre of voxel (0, 0, 0) along (z, y, x), same units as `spacing`.
        Default (0, 0, 0).
    meta : dict, optional
        Free-form metadata: ``source`` (file), ``units`` (of spacing and origin), ``format``,
        ``spacing_source`` ("file", "argument" or "default"), ... Copied (shallowly).

    Raises
    ------
    lsdem.errors.ShapeError
        If `data` is not 3-D, or `spacing` is not finite and positive, or `origin` not finite.

    Notes
    -----
    ``spacing`` and ``origin`` are stored as read-only float64 arrays of shape (3,). Physical
    positions (x, y, z) of voxels come from :func:`lsdem.axes.image_index_to_physical`.
    """

    data: np.ndarray
    spacing: np.ndarray = 1.0
    origin: np.ndarray = (0.0, 0.0, 0.0)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        data = self.data if isinstance(self.data, np.ndarray) else np.asarray(self.data)
        if data.ndim != 3:
            raise ShapeError(f"Volume data must be 3-D (z, y, x); got shape {data.shape}")
        spacing = check_spacing(self.spacing, name="Volume spacing")
        spacing.flags.writeable = False
        origin = _read_only_copy(self.origin, "Volume origin")
        if not np.all(np.isfinite(origin)):
            raise ShapeError(f"Volume origin must be finite; got {self.origin!r}")
        meta = dict(self.meta) if self.meta is not None else {}
        meta.setdefault("units", "m")
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "meta", meta)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid size (nz, ny, nx)."""
        return tuple(self.data.shape)

    @property
    def dtype(self) -> np.dtype:
        """Data type of the grey values."""
        return self.data.dtype

    @property
    def units(self) -> str:
        """Length unit of `spacing` and `origin` (``"m"`` unless the source said otherwise)."""
        return str(self.meta.get("units", "m"))

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel, in units**3."""
        return float(np.prod(self.spacing))

    @property
    def extent(self) -> np.ndarray:
        """Physical size of the grid along (z, y, x): shape times spacing, shape (3,)."""
        return np.asarray(self.data.shape, dtype=np.float64) * self.spacing

    def replace(self, **changes) -> Volume:
        """A new Volume with some fields replaced (``data``, ``spacing``, ``origin``, ``meta``).

        ``meta`` given here replaces the old metadata entirely; use ``{**vol.meta, ...}`` to extend.
        """
        return dataclasses.replace(self, **changes)

    def __repr__(self) -> str:
        return (
            f"Volume(shape={self.shape}, dtype={self.dtype}, spacing={self.spacing.tolist()}, "
            f"origin={self.origin.tolist()}, units={self.units!r}, "
            f"source={self.meta.get('source')!r})"
        )
