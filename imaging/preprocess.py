"""Preprocessing of scans: intensity normalisation, denoising, CLAHE, resampling, cropping, masks.

Every function takes a :class:`~imaging.volume.Volume`, leaves it untouched and returns a new
one (``meta["history"]`` lists the steps applied). Sizes given in voxels refer to the input grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage.restoration import denoise_nl_means

from lsdem.axes import check_spacing
from lsdem.errors import ShapeError

from .allocation import check_allocation
from .volume import Volume

__all__ = [
    "IntensityMapping",
    "normalize_intensity",
    "denoise",
    "clahe",
    "resample_isotropic",
    "crop",
    "cylinder_mask",
    "apply_mask",
    "crop_to_cylinder",
]

# Percentiles of volumes larger than this are taken on every k-th voxel (memory and time).
_SAMPLE = 10_000_000


def _check_volume(volume) -> Volume:
    if not isinstance(volume, Volume):
        raise ShapeError(f"expected an imaging.Volume; got {type(volume).__name__}")
    if volume.data.size == 0:
        raise ShapeError(f"volume is empty (shape {volume.shape})")
    return volume


def _derived(volume: Volume, data, step: str, **changes) -> Volume:
    meta = {**volume.meta, "history": [*volume.meta.get("history", []), step]}
    return volume.replace(data=data, meta=meta, **changes)


def _sample(data: np.ndarray, mask=None) -> np.ndarray:
    values = data[mask] if mask is not None else data.ravel()
    if values.size > _SAMPLE:
        values = values[:: values.size // _SAMPLE]
    return np.asarray(values, dtype=np.float64)


def _noise_sigma(grey: np.ndarray) -> float:
    """Standard deviation of white noise, from the MAD of neighbour differences along x."""
    d = np.diff(grey[:: max(1, grey.shape[0] // 16)], axis=2).ravel()
    if d.size > _SAMPLE:
        d = d[:: d.size // _SAMPLE]
    mad = np.median(np.abs(d - np.median(d)))
    return float(1.4826 * mad / np.sqrt(2.0))


@dataclass(frozen=True)
class IntensityMapping:
    """Linear grey-value map ``out = out_low + (v - in_low) * (out_high - out_low) / (in_high - in_low)``.

    Attributes
    ----------
    in_low, in_high : float
        Input grey values mapped to `out_low` and `out_high` (the chosen percentiles).
    out_low, out_high : float
    percentiles : (float, float)
        Percentiles of the input that gave `in_low`, `in_high`.
    clip : bool
        Whether results are clipped to [out_low, out_high].
    """

    in_low: float
    in_high: float
    out_low: float
    out_high: float
    percentiles: tuple
    clip: bool

    def __call__(self, values) -> np.ndarray:
        """Apply the map to grey values (any shape); returns float32."""
        v = np.asarray(values, dtype=np.float64)
        out = self.out_low + (v - self.in_low) * ((self.out_high - self.out_low) / (self.in_high - self.in_low))
        if self.clip:
            out = np.clip(out, min(self.out_low, self.out_high), max(self.out_low, self.out_high))
        return out.astype(np.float32)

    def inverse(self, values) -> np.ndarray:
        """Input grey values (float64) that map to `values` (ignoring clipping)."""
        v = np.asarray(values, dtype=np.float64)
        return self.in_low + (v - self.out_low) * ((self.in_high - self.in_low) / (self.out_high - self.out_low))


def normalize_intensity(
    volume: Volume, *, percentiles=(0.5, 99.5), out_range=(0.0, 1.0), clip: bool = True, mask=None
) -> tuple[Volume, IntensityMapping]:
    """Map grey values linearly so that two percentiles land on `out_range`.

    Parameters
    ----------
    volume : Volume
    percentiles : (float, float)
        Low and high percentiles in [0, 100], low < high.
    out_range : (float, float)
        Values the two percentiles map to.
    clip : bool
        Clip results to `out_range`.
    mask : ndarray of bool, optional
        Only voxels in the mask (e.g. the sample cylinder) set the percentiles.

    Returns
    -------
    Volume
        float32 grey values.
    IntensityMapping
        The map used (apply it to other scans of the same series for consistent values).
    """
    volume = _check_volume(volume)
    lo_p, hi_p = (float(p) for p in percentiles)
    if not 0 <= lo_p < hi_p <= 100:
        raise ShapeError(f"percentiles must satisfy 0 <= low < high <= 100; got {percentiles!r}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != volume.shape or not mask.any():
            raise ShapeError(f"mask must be a non-empty boolean array of shape {volume.shape}")
    lo, hi = np.percentile(_sample(volume.data, mask), [lo_p, hi_p])
    if not hi > lo:
        raise ShapeError(f"percentiles {lo_p} and {hi_p} give the same grey value {lo}; nothing to normalise")
    mapping = IntensityMapping(float(lo), float(hi), float(out_range[0]), float(out_range[1]), (lo_p, hi_p), bool(clip))
    return _derived(volume, mapping(volume.data), f"normalize_intensity{mapping.percentiles}"), mapping


def denoise(
    volume: Volume, method: str = "median", *, size: int = 3, sigma: float | None = None, strength: float | None = None
) -> Volume:
    """Reduce noise.

    Parameters
    ----------
    volume : Volume
    method : {"median", "gaussian", "bilateral", "nl_means"}
        ``median``: 3-D median of `size`^3 voxels (keeps the dtype).
        ``gaussian``: Gaussian of standard deviation `sigma` voxels (default 1).
        ``bilateral``: OpenCV bilateral filter per z-slice; spatial sigma `sigma` voxels
        (default 1.5), range sigma `strength` grey values (default twice the noise estimate).
        ``nl_means``: 3-D non-local means (scikit-image), 3^3 patches within 7^3; filter strength
        `strength` (default 0.8 times the noise estimate).
        The noise estimate is the median absolute deviation of differences between neighbouring
        voxels along x, divided by sqrt(2) (robust to the few differences across edges).
    size : int
        Median window size, voxels.
    sigma : float, optional
    strength : float, optional

    Returns
    -------
    Volume
        Median: input dtype; otherwise float32.
    """
    volume = _check_volume(volume)
    data = volume.data
    method = method.lower()
    if method == "median":
        if int(size) < 1:
            raise ShapeError(f"median size must be >= 1; got {size!r}")
        out = ndimage.median_filter(data, size=int(size))
    elif method == "gaussian":
        s = 1.0 if sigma is None else float(sigma)
        out = ndimage.gaussian_filter(np.asarray(data, dtype=np.float32), sigma=s)
    elif method in ("bilateral", "nl_means"):
        grey = np.asarray(data, dtype=np.float32)
        noise = _noise_sigma(grey)
        if method == "bilateral":
            s = 1.5 if sigma is None else float(sigma)
            rng = 2.0 * noise if strength is None else float(strength)
            out = np.empty_like(grey)
            for z in range(grey.shape[0]):
                out[z] = cv2.bilateralFilter(grey[z], d=-1, sigmaColor=max(rng, 1e-6), sigmaSpace=s)
        else:
            hval = 0.8 * noise if strength is None else float(strength)
            out = denoise_nl_means(
                grey, h=max(hval, 1e-6), sigma=noise, patch_size=3, patch_distance=3, fast_mode=True, channel_axis=None
            ).astype(np.float32)
    else:
        raise ShapeError(f"unknown denoising method {method!r}; use median, gaussian, bilateral or nl_means")
    return _derived(volume, out, f"denoise({method})")


def clahe(volume: Volume, *, clip_limit: float = 2.0, tile_grid=(8, 8)) -> Volume:
    """Contrast-limited adaptive histogram equalisation, slice by slice (OpenCV).

    The volume is first mapped to 16 bits with one global min/max map, so that all slices share
    the same grey scale.

    Parameters
    ----------
    volume : Volume
    clip_limit : float
        OpenCV clip limit (contrast amplification cap per tile).
    tile_grid : (int, int)
        Tiles per slice along (y, x).

    Returns
    -------
    Volume
        float32 in [0, 1].
    """
    volume = _check_volume(volume)
    data = np.asarray(volume.data, dtype=np.float64)
    lo, hi = float(data.min()), float(data.max())
    if hi <= lo:
        raise ShapeError("clahe needs a non-constant volume")
    u16 = np.rint((data - lo) * (65535.0 / (hi - lo))).astype(np.uint16)
    tool = cv2.createCLAHE(clipLimit=float(clip_limit), tileGridSize=(int(tile_grid[1]), int(tile_grid[0])))
    out = np.empty(u16.shape, dtype=np.float32)
    for z in range(u16.shape[0]):
        out[z] = tool.apply(np.ascontiguousarray(u16[z])) / 65535.0
    return _derived(volume, out, "clahe")


def resample_isotropic(
    volume: Volume, spacing: float | None = None, *, order: int = 1, max_bytes: float | None = None
) -> Volume:
    """Resample to cubic voxels.

    Parameters
    ----------
    volume : Volume
    spacing : float, optional
        New voxel size (volume units); default the smallest input spacing.
    order : int
        Spline order (0 nearest, for labels; 1 linear, default; 3 cubic).
    max_bytes : float, optional
        Largest memory the resampled grid (and the float32 copy of the input) may take; default
        the machine's physical memory (:func:`imaging.allocation.check_allocation`).

    Returns
    -------
    Volume
        Same origin (centre of voxel 0) and physical extent (up to one new voxel); grid
        ``floor((n - 1) * old / new) + 1`` per axis; float32 unless ``order == 0`` (input dtype).

    Raises
    ------
    ShapeError
        When the new grid would not fit in memory (an absurd voxel size in the file's metadata,
        or an axis far finer than the others): the message gives the bytes and the voxel size.
    """
    volume = _check_volume(volume)
    old = volume.spacing
    new = float(old.min()) if spacing is None else float(check_spacing(spacing)[0])
    shape = tuple(int(np.floor((n - 1) * s / new + 1e-9)) + 1 for n, s in zip(volume.shape, old))
    itemsize = volume.data.dtype.itemsize if order == 0 else 4
    need = float(np.prod(np.array(shape, dtype=np.float64))) * itemsize + (0 if order == 0 else 4.0 * volume.data.size)
    source = volume.meta.get("source")
    read = f" ({volume.meta.get('spacing_source', 'given')}{f', {source}' if source else ''})"
    given = "the smallest voxel edge" if spacing is None else "spacing="
    check_allocation(
        need,
        f"resample_isotropic to {new:g} ({given}): a grid of {shape} voxels",
        f"voxel size (z, y, x) {[float(s) for s in old]}{read}; the coarsest axis is "
        f"{float(old.max()) / new:.3g} times the new voxel: check the voxel size",
        limit=max_bytes,
    )
    data = volume.data if order == 0 else np.asarray(volume.data, dtype=np.float32)
    # Output voxel i sits at origin + i * new, i.e. at input index i * new / old.
    out = ndimage.affine_transform(data, np.full(3, new) / old, output_shape=shape, order=int(order), mode="nearest")
    return _derived(volume, out, f"resample_isotropic({new:g})", spacing=new)


def _roi_slices(roi, shape):
    if len(roi) != 3:
        raise ShapeError(f"roi needs one entry per axis (z, y, x); got {roi!r}")
    out = []
    for r, n in zip(roi, shape):
        if isinstance(r, slice):
            if r.step not in (None, 1):
                raise ShapeError(f"roi slices must have step 1; got {r}")
            # Unlike plain slicing, bounds outside the grid are an error rather than clipped.
            start = 0 if r.start is None else int(r.start)
            stop = n if r.stop is None else int(r.stop)
        else:
            start, stop = (int(v) for v in r)
        if not 0 <= start < stop <= n:
            raise ShapeError(f"roi {roi!r} is empty or outside the grid {shape}")
        out.append(slice(start, stop))
    return tuple(out)


def crop(volume: Volume, roi) -> Volume:
    """Crop to a box.

    Parameters
    ----------
    volume : Volume
    roi : 3 slices or 3 (start, stop) pairs, (z, y, x) voxel indices

    Returns
    -------
    Volume
        A view of the input data (no copy; memory maps stay mapped) with the origin moved to
        the first voxel kept.
    """
    volume = _check_volume(volume)
    box = _roi_slices(roi, volume.shape)
    start = np.array([s.start for s in box], dtype=np.float64)
    return _derived(
        volume,
        volume.data[box],
        f"crop{tuple((s.start, s.stop) for s in box)}",
        origin=volume.origin + start * volume.spacing,
    )


def cylinder_mask(shape, radius: float | None = None, centre_yx=None) -> np.ndarray:
    """Boolean mask of a cylinder along z (the rotation axis of the scan).

    Parameters
    ----------
    shape : (nz, ny, nx)
    radius : float, optional
        Voxels; default the largest circle inside the slice.
    centre_yx : (float, float), optional
        Axis position (row, column); default the slice centre.

    Returns
    -------
    ndarray of bool, shape `shape`
        True for voxels whose centre lies within `radius` of the axis.
    """
    nz, ny, nx = (int(n) for n in shape)
    cy, cx = ((ny - 1) / 2.0, (nx - 1) / 2.0) if centre_yx is None else (float(c) for c in centre_yx)
    r = min(ny, nx) / 2.0 if radius is None else float(radius)
    if r <= 0:
        raise ShapeError(f"cylinder radius must be positive; got {radius!r}")
    y, x = np.ogrid[:ny, :nx]
    disc = (y - cy) ** 2 + (x - cx) ** 2 <= r * r
    return np.broadcast_to(disc, (nz, ny, nx)).copy()


def apply_mask(volume: Volume, mask, fill: float | None = None) -> Volume:
    """Set the voxels outside `mask` to `fill` (default the lowest grey value inside the mask)."""
    volume = _check_volume(volume)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != volume.shape or not mask.any():
        raise ShapeError(f"mask must be a non-empty boolean array of shape {volume.shape}")
    value = volume.data[mask].min() if fill is None else fill
    out = np.where(mask, volume.data, np.asarray(value).astype(volume.dtype))
    return _derived(volume, out, "apply_mask")


def crop_to_cylinder(volume: Volume, radius: float | None = None, centre_yx=None, fill: float | None = None) -> Volume:
    """Crop to the bounding box of the sample cylinder and fill the voxels outside it.

    Parameters are those of :func:`cylinder_mask` and :func:`apply_mask`.
    """
    volume = _check_volume(volume)
    mask = cylinder_mask(volume.shape, radius, centre_yx)
    rows = np.flatnonzero(mask[0].any(axis=1))
    cols = np.flatnonzero(mask[0].any(axis=0))
    if rows.size == 0:
        raise ShapeError("the cylinder misses the grid")
    box = (slice(0, volume.shape[0]), slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    return apply_mask(crop(volume, box), mask[box], fill)
