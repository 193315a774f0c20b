"""Estimate a scan's grey levels, noise and blur, to render training phantoms that look like it.

- Phases: Otsu's threshold of the scan smoothed by a Gaussian of one voxel splits pore and
  grain. The smoothing keeps the phase masks from following the noise: a mask thresholded on the
  raw grey values selects bright voxels as grain and dark ones as pore, which at 20 % noise
  steepens the measured edge profile and underestimates the blur by a third.
- Grey levels: the median of each phase (of the raw grey values) eroded by three voxels (away
  from partial volume and blur).
- Noise: the robust standard deviation (1.4826 x median absolute deviation) of the differences
  of neighbouring voxels inside the eroded grain phase, divided by sqrt(2) (differences cancel
  the slowly varying blurred structure, not the white noise), as a fraction of the contrast.
- Blur: the grey-value profile across the grain surface, binned by the signed distance to the
  thresholded surface, is fitted by an error function of width ``s``. That width holds the point
  spread function, the partial-volume box (variance 1/12 voxel^2) and the staircase of the
  thresholded surface (about 1/12 voxel^2 too), so the blur sigma is ``sqrt(s^2 - 1/6)``.
  Measured on phantoms: within 6 % for sigma 0.8 to 1.5 voxel at noise 5 % to 25 % with ring
  artefacts; sharper edges (sigma 0.5) come out about 20 % low.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.ndimage as ndi
from scipy.optimize import curve_fit
from scipy.special import erf
from skimage.filters import threshold_otsu

from imaging.errors import SegmentationError

#: Gaussian smoothing (voxels) of the scan before it is split into phases.
_MASK_SMOOTHING = 1.0
#: Variance (voxel^2) of the profile that is not point-spread: partial volume + surface staircase.
_INTRINSIC_VARIANCE = 1.0 / 6.0


@dataclass(frozen=True)
class ScanCharacteristics:
    """What a phantom must reproduce to look like a scan.

    Attributes
    ----------
    pore_value, grain_value : float
        Noise-free grey values of the two phases.
    noise : float
        Noise standard deviation as a fraction of the contrast.
    blur : float
        Gaussian point-spread sigma, voxels.
    solid_fraction : float
        Fraction of grain voxels (above the threshold of the smoothed scan).
    """

    pore_value: float
    grain_value: float
    noise: float
    blur: float
    solid_fraction: float

    def phantom_options(self) -> dict:
        """Keyword arguments of :func:`imaging.phantom.make_phantom` for a matching phantom."""
        return {"pore_value": self.pore_value, "grain_value": self.grain_value, "noise": self.noise, "blur": self.blur}

    def to_dict(self) -> dict:
        return asdict(self)


def _edge_profile(d, a, b, s):
    return a + b * 0.5 * (1.0 + erf(d / (np.sqrt(2.0) * s)))


def estimate_scan_characteristics(volume, max_voxels: int = 8_000_000, seed: int = 0) -> ScanCharacteristics:
    """Measure grey levels, noise and blur of a two-phase scan (see the module docstring).

    Parameters
    ----------
    volume : imaging.Volume or ndarray (z, y, x)
    max_voxels : int
        Larger volumes are measured on a central crop of about this size.
    """
    data = np.asarray(getattr(volume, "data", volume), dtype=np.float64)
    if data.ndim != 3 or min(data.shape) < 8:
        raise SegmentationError(f"need a 3-D scan of at least 8 voxels per axis; got shape {data.shape}")
    if data.size > max_voxels:
        edge = int(round(max_voxels ** (1 / 3)))
        sl = tuple(slice(max((n - edge) // 2, 0), max((n - edge) // 2, 0) + min(edge, n)) for n in data.shape)
        data = data[sl]
    if not np.all(np.isfinite(data)):
        raise SegmentationError("scan contains NaN or inf")
    if data.max() == data.min():
        raise SegmentationError("scan is constant: no grain-pore contrast to measure")
    smooth = ndi.gaussian_filter(data, _MASK_SMOOTHING)
    solid = smooth > threshold_otsu(smooth)
    inner = ndi.binary_erosion(solid, iterations=3)
    outer = ndi.binary_erosion(~solid, iterations=3)
    if inner.sum() < 100 or outer.sum() < 100:
        raise SegmentationError("scan has too little of one phase to measure grey levels")
    grain, pore = float(np.median(data[inner])), float(np.median(data[outer]))
    contrast = grain - pore
    pairs = inner[:, :, 1:] & inner[:, :, :-1]
    diff = (data[:, :, 1:] - data[:, :, :-1])[pairs]
    noise = 1.4826 * float(np.median(np.abs(diff - np.median(diff)))) / np.sqrt(2.0) / abs(contrast)

    # edge profile against the signed distance to the thresholded surface (voxel units)
    signed = ndi.distance_transform_edt(solid) - ndi.distance_transform_edt(~solid)
    signed = np.where(solid, signed - 0.5, signed + 0.5)
    band = np.abs(signed) <= 5
    d, g = signed[band], data[band]
    bins = np.arange(-5.0, 5.01, 0.5)
    which = np.digitize(d, bins)
    centres, means = [], []
    for k in range(1, len(bins)):
        sel = which == k
        if sel.sum() > 20:
            centres.append(float(d[sel].mean()))
            means.append(float(np.median(g[sel])))
    try:
        (a, b, s), _ = curve_fit(
            _edge_profile, np.array(centres), np.array(means), p0=(pore, contrast, 1.0), maxfev=5000
        )
    except RuntimeError as exc:
        raise SegmentationError(f"cannot fit the edge profile of the scan: {exc}") from exc
    blur = float(np.sqrt(max(s * s - _INTRINSIC_VARIANCE, 0.0)))
    return ScanCharacteristics(pore, grain, float(noise), blur, float(solid.mean()))
