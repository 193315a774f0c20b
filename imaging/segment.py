"""Segmentation of a grey-value scan into individual grains.

Two paths, one result type (:class:`Segmentation`):

*Classical* (no classifier): binarise (ISO-50 between the pore and grain grey-value peaks, Otsu,
three-phase multi-Otsu or a given threshold), remove specks and fill small holes, Euclidean
distance transform, markers at the h-maxima of the distance transform, marker-controlled
watershed of the inverted distance, then two repairs on the region adjacency graph:

- *merge* fragments of one grain: two neighbours whose shared interface is large compared with
  the smaller one's size and whose junction has no groove (their joint convex hull is no larger
  than their two hulls) are one grain split by spurious markers (elongated and flat grains
  have ridges of near-equal distance);
- *split* under-segmented grains: a region much less convex (voxel count over convex hull
  volume) than a grain is re-flooded from finer markers, and the split kept when the pieces
  meet in a groove.

*Classifier*: an object with ``predict_proba(volume) -> (3, z, y, x)`` probabilities of
background, grain interior and grain boundary. The grain mask is where background is not the
most likely class; the *cores* are where interior is more likely than boundary, so the boundary
class has already cut touching grains apart; markers are the h-maxima of the distance transform
of the cores, the watershed floods the inverted distance within the grain mask, and fragments
are merged as on the classical path. When the classifier is not confident on the scan (mean
normalised entropy above ``max_entropy``, default :data:`MAX_ENTROPY`, judged by
:func:`classifier_confident`) the classical path runs instead, and the result says why.

*Probabilities* (``probabilities=``): a grain probability map made elsewhere (ilastik, Weka, a
network of one's own; an array (z, y, x) in [0, 1] or a file, :func:`imaging.read_probabilities`)
takes the place of the grey-value threshold: the grain mask is where the probability exceeds
``probability_threshold`` (default 0.5, more likely grain than not), and the classical path runs
from there (specks and holes, distance transform, markers, watershed, merge and split). A map
trained to give low probability at grain contacts thus separates touching grains before any
marker is placed, as the classifier's boundary class does.

*More than two phases* (grains in a matrix, a specimen in its container or membrane, air around
it): ``phase=`` chooses the phase holding the grains (a multi-Otsu class of ``classes=`` classes,
or a grey range) in place of the two-phase threshold, and ``mask=`` restricts every path to the
specimen, given or found (``"auto"``: :func:`specimen_mask` peels the container wall or membrane).
A classifier of more classes names its grain classes (``grain_classes=``).

Grains cut by the volume border are flagged (and removed on request).

Memory: the classical path works in a few bytes per voxel (peak under 8 times a 16-bit scan, see
BENCHMARKS.md). The distance transform is the ``edt`` package's (float32, no feature transform);
the smoothed distance is then held as uint16 levels of a power-of-two quantum (1/256 voxel for
distances up to 256 voxels, :func:`imaging.flood.quantum_for`), on which h-maxima and the
watershed run as integer kernels (:mod:`imaging.flood`). The rounding moves the distance by at
most half a quantum, so a maximum's depth, compared with `h`, is off by at most one quantum, and
the watershed breaks ties among distances closer than a quantum first in, first out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import edt
import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError
from skimage.filters import threshold_multiotsu, threshold_otsu

from lsdem.values import integer, number

from . import flood
from .errors import SegmentationError
from .probabilities import check_probabilities, read_probabilities
from .volume import Volume

__all__ = [
    "Segmentation",
    "segment",
    "binarize",
    "solidity",
    "groove",
    "merge_fragments",
    "split_nonconvex",
    "MAX_ENTROPY",
    "classifier_entropy",
    "classifier_confident",
    "specimen_mask",
    "phase_range",
]

#: Largest mean normalised class entropy (:func:`classifier_entropy`) at which a classifier is
#: trusted on a scan. The default model scores about 0.07 on scans like its training phantoms;
#: 0.25 leaves room for real scans while catching scans it does not know.
MAX_ENTROPY = 0.25


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Result of :func:`segment`.

    Attributes
    ----------
    labels : ndarray of uint32, shape (nz, ny, nx)
        0 = pore / background, 1..n = grains (consecutive ids).
    path_used : str
        ``"classical"``, ``"classifier"`` or ``"probabilities"`` (a given probability map).
    reason : str
        Why that path was taken.
    border_flags : ndarray of bool, shape (n + 1,)
        ``border_flags[i]`` is True when grain i touches a face of the volume (cut by the field
        of view); index 0 (background) is False.
    info : dict
        What was done: threshold, number of markers, merges, splits, removed grains, options.
    """

    labels: np.ndarray
    path_used: str
    reason: str
    border_flags: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_grains(self) -> int:
        """Number of grains (highest label)."""
        return int(self.border_flags.size - 1)

    @property
    def cut_ids(self) -> np.ndarray:
        """Ids (uint32) of the grains cut by the volume border."""
        return np.flatnonzero(self.border_flags).astype(np.uint32)


# ---------------------------------------------------------------------------------------------
# Input checks


def _scan(volume) -> tuple[np.ndarray, np.ndarray]:
    """Grey values as given (no copy) and the voxel spacing relative to its smallest entry."""
    if isinstance(volume, Volume):
        data, spacing = volume.data, np.asarray(volume.spacing)
        source = volume.meta.get("source")
    else:
        data = np.asarray(volume)
        spacing, source = np.ones(3), None
        if data.ndim != 3:
            raise SegmentationError(f"volume must be 3-D (z, y, x); got shape {data.shape}")
    where = f" ({source})" if source else ""
    if data.size == 0:
        raise SegmentationError(f"volume{where} is empty (shape {data.shape})")
    if data.dtype.kind not in "uif":
        raise SegmentationError(f"volume{where} must hold numbers; got dtype {data.dtype}")
    if data.dtype.kind == "f":
        n_bad = sum(int(np.count_nonzero(~np.isfinite(plane))) for plane in data)
        if n_bad:
            raise SegmentationError(f"volume{where} holds {n_bad} NaN or infinite voxels")
    lo, hi = float(data.min()), float(data.max())
    if lo == hi:
        raise SegmentationError(f"volume{where} is constant (every voxel {lo}); nothing to segment")
    return data, spacing / spacing.min()


# ---------------------------------------------------------------------------------------------
# Binarisation


def _class_peak(values: np.ndarray) -> float:
    """Grey value of the highest histogram peak of `values` (smoothed 256-bin histogram)."""
    hist, edges = np.histogram(values, bins=256)
    hist = ndimage.gaussian_filter1d(hist.astype(np.float64), 2.0)
    i = int(np.argmax(hist))
    return float(0.5 * (edges[i] + edges[i + 1]))


#: Voxels of the histogram sample of a threshold (every k-th voxel beyond it).
_SAMPLE = 2_000_000


def sample_step(n_voxels: int) -> int:
    """Stride k of the threshold's sample: every k-th voxel in raster order, so that about
    :data:`_SAMPLE` voxels set the threshold (1 for volumes of at most that many voxels)."""
    return max(1, int(n_voxels) // _SAMPLE)


def _grey_sample(grey: np.ndarray, mask=None) -> np.ndarray:
    """Every k-th grey value (of the voxels in `mask`), at most about :data:`_SAMPLE` of them,
    as float32 for integer scans (thresholds between grey values)."""
    flat = grey.reshape(-1)
    step = sample_step(flat.size)
    sample = flat[::step]
    if mask is not None:
        sample = sample[np.asarray(mask).reshape(-1)[::step]]
    if sample.dtype.kind != "f" or sample.dtype.itemsize < 4:
        sample = sample.astype(np.float32)
    return sample


def _multiotsu(sample: np.ndarray, classes: int) -> np.ndarray:
    """Multi-Otsu thresholds of `classes` classes (ascending), or SegmentationError."""
    if classes == 2:
        return np.array([threshold_otsu(sample)])
    try:
        return np.asarray(threshold_multiotsu(sample, classes=classes), dtype=np.float64)
    except ValueError as exc:
        raise SegmentationError(f"cannot split the grey values into {classes} classes (classes=): {exc}") from None


def phase_range(grey: np.ndarray, phase, classes: int = 3, mask=None) -> tuple[float, float]:
    """Grey-value range (lo, hi] of the phase holding the grains.

    Parameters
    ----------
    grey : ndarray, shape (nz, ny, nx)
    phase : int or (float, float)
        Index of a multi-Otsu class (0 = darkest of `classes`), or a grey range (lo, hi).
    classes : int
        Number of multi-Otsu classes (at least 2).
    mask : ndarray of bool, optional
        Only its voxels set the thresholds.

    Returns
    -------
    (float, float)
        ``lo < grey <= hi`` is the phase; ``-inf`` and ``inf`` for the darkest and brightest class.
    """
    if isinstance(phase, (tuple, list)):
        if len(phase) != 2:
            raise SegmentationError(f"phase must be a class index or a grey range (lo, hi); got {phase!r}")
        lo, hi = (number(v, f"phase {name}", error=SegmentationError) for v, name in zip(phase, ("lo", "hi")))
        if not lo < hi:
            raise SegmentationError(f"phase grey range must have lo < hi; got {phase!r}")
        return lo, hi
    classes = integer(classes, "classes", minimum=2, error=SegmentationError)
    k = integer(phase, "phase", minimum=0, error=SegmentationError)
    if k >= classes:
        raise SegmentationError(f"phase {k} is not one of the {classes} classes (0 to {classes - 1}; classes=)")
    t = _multiotsu(_grey_sample(grey, mask), classes)
    return (float(t[k - 1]) if k > 0 else -math.inf), (float(t[k]) if k < classes - 1 else math.inf)


def threshold_value(sample: np.ndarray, threshold="iso50") -> float:
    """The grey-value threshold of :func:`binarize` from its sample of the grey values.

    Parameters
    ----------
    sample : ndarray
        Grey values (every k-th voxel of the volume in raster order, k = :func:`sample_step`);
        integer or float16 values are compared as float32.
    threshold : {"iso50", "otsu", "multiotsu"} or float
        As :func:`binarize`.

    Returns
    -------
    float

    Raises
    ------
    SegmentationError
        For an unknown method or a threshold that is not finite.
    """
    if isinstance(threshold, str):
        if sample.dtype.kind != "f" or sample.dtype.itemsize < 4:
            sample = sample.astype(np.float32)
        method = threshold.lower()
        if method == "otsu":
            return float(threshold_otsu(sample))
        if method == "iso50":
            t0 = float(threshold_otsu(sample))
            return 0.5 * (_class_peak(sample[sample <= t0]) + _class_peak(sample[sample > t0]))
        if method == "multiotsu":
            return float(_multiotsu(sample, 3)[-1])
        raise SegmentationError(f"unknown threshold method {threshold!r}; use iso50, otsu, multiotsu or a number")
    t = float(threshold)
    if not np.isfinite(t):
        raise SegmentationError(f"threshold must be finite; got {threshold!r}")
    return t


def binarize(grey: np.ndarray, threshold="iso50", *, phase=None, classes: int = 3, mask=None):
    """Grain mask of a grey-value volume.

    Parameters
    ----------
    grey : ndarray, shape (nz, ny, nx)
        Grey values; grains brighter than pores (unless `phase` says otherwise).
    threshold : {"iso50", "otsu", "multiotsu"} or float
        ``"iso50"`` (default): halfway between the grey-value peaks of pore and grain, found on
        either side of Otsu's threshold; the usual choice in CT metrology because the surface of a
        blurred edge lies at half its height, whatever the phase fractions. ``"otsu"``: Otsu's
        threshold. ``"multiotsu"``: three classes (pore, an intermediate phase, grain); grains
        are the brightest. A number is used as is.
    phase : int or (float, float), optional
        The phase holding the grains, in place of `threshold`, for scans of more than two phases:
        a multi-Otsu class index (0 = darkest of `classes` classes), or a grey range ``(lo, hi)``;
        grains are the voxels with ``lo < grey <= hi`` (:func:`phase_range`). Where a bright and a
        dark phase meet, their blurred edge passes through a middle class: choose a middle phase
        by its range and expect a thin shell there, which the speck removal drops where it is thin.
    classes : int
        Number of multi-Otsu classes of `phase` (default 3).
    mask : ndarray of bool, optional
        Only the voxels in it set the threshold and can be grain (a specimen mask).

    Returns
    -------
    mask : ndarray of bool
        True for grain voxels.
    threshold : float or (float, float)
        The threshold; with `phase`, the range (lo, hi).
    """
    where = " in the mask" if mask is not None else ""
    sample = _grey_sample(grey, mask)
    if sample.size == 0:
        raise SegmentationError("the mask holds no voxel: nothing to segment")
    if phase is not None:
        lo, hi = phase_range(grey, phase, classes, mask)
        binary = above(grey, lo) if math.isfinite(lo) else np.ones(grey.shape, dtype=bool)
        if math.isfinite(hi):
            binary &= ~above(grey, hi)
        if mask is not None:
            binary &= mask
        n = int(np.count_nonzero(binary))
        if n == 0:
            raise SegmentationError(f"no grain found: no voxel{where} in the phase's grey range ({lo:g}, {hi:g}]")
        if n == (binary.size if mask is None else int(np.count_nonzero(mask))):
            raise SegmentationError(f"every voxel{where} is in the phase's grey range ({lo:g}, {hi:g}]: no pore space")
        return binary, (lo, hi)
    t = threshold_value(sample, threshold)
    binary = above(grey, t)
    if mask is not None:
        binary &= mask
    n = int(np.count_nonzero(binary))
    if n == 0:
        raise SegmentationError(f"no grain found: no voxel{where} above the threshold {t:g} (max {grey.max():g})")
    if n == (binary.size if mask is None else int(np.count_nonzero(mask))):
        raise SegmentationError(
            f"every voxel{where} is grain: all above the threshold {t:g} (min {grey.min():g}); no pore space"
        )
    return binary, t


def above(grey: np.ndarray, t: float) -> np.ndarray:
    """``grey > t`` compared in float32 for integer and float32 grey values (as the thresholds
    are computed), plane by plane so that no float copy of the volume is made."""
    mask = np.empty(grey.shape, dtype=bool)
    if grey.dtype.kind == "f" and grey.dtype.itemsize >= 8:
        return np.greater(grey, t, out=mask)
    t32 = np.float32(t)
    for k in range(grey.shape[0]):
        np.greater(np.asarray(grey[k], dtype=np.float32), t32, out=mask[k])
    return mask


# ---------------------------------------------------------------------------------------------
# Specimen mask

#: Solid share of a layer of the specimen's rim above which the layer is taken as container
#: wall or membrane (and below one minus it, as the gap beside one), not as packed grains.
SHELL_SHARE = 0.9


def specimen_mask(volume, *, classes: int = 3, margin: int | None = None, max_margin: int | None = None):
    """The specimen of a scan: where its grains are, without the air around it or its container.

    The voxels above the lowest multi-Otsu threshold of `classes` classes are the non-background;
    its largest connected region is the specimen with its container or membrane, holes filled
    slice by slice (a cylinder is open at its ends) and in 3-D. Its rim is then peeled: layer by
    layer (by the distance to the outside within the volume), layers that are almost all solid
    (a wall, a membrane) or almost all empty (a gap beside one) are dropped, up to the first layer
    of packed grains, and one voxel more for the blurred edge of the wall. A specimen whose rim
    is already packed grains (a specimen in air, or cut by the field of view) or solid throughout
    (grains in a matrix) keeps its rim.

    Parameters
    ----------
    volume : Volume or ndarray, shape (nz, ny, nx)
    classes : int
        Multi-Otsu classes of the background split (at least 2; 2 is Otsu's threshold).
    margin : int, optional
        Voxels to peel off the specimen's rim instead of finding them.
    max_margin : int, optional
        Deepest rim searched for a wall, voxels; default half the specimen's largest depth.

    Returns
    -------
    mask : ndarray of bool, shape (nz, ny, nx)
    info : dict
        ``threshold`` (of the background), ``margin`` (voxels peeled), ``voxels`` (in the mask),
        ``rim_share`` (solid share of the rim layers, outermost first).
    """
    grey = volume.data if isinstance(volume, Volume) else np.asarray(volume)
    classes = integer(classes, "classes", minimum=2, error=SegmentationError)
    if margin is not None:
        margin = integer(margin, "mask_margin", minimum=0, error=SegmentationError)
    t = float(_multiotsu(_grey_sample(grey), classes)[0])
    solid = above(grey, t)
    lab = np.empty(grey.shape, dtype=np.uint32)
    ndimage.label(solid, output=lab)
    sizes = flood.label_sizes(lab)
    sizes[0] = 0
    if not sizes.any():
        raise SegmentationError(f"no specimen found: no voxel above the background threshold {t:g}")
    region = lab == int(np.argmax(sizes))
    del lab
    for k in range(region.shape[0]):
        region[k] = ndimage.binary_fill_holes(region[k])
    region = ndimage.binary_fill_holes(region)
    depth = edt.edt(region, black_border=False, parallel=1)
    deepest = float(depth.max())
    limit = max(1, int(0.5 * deepest)) if max_margin is None else int(max_margin)
    bins = limit + 2
    solid_n, all_n = np.zeros(bins), np.zeros(bins)
    for k in range(depth.shape[0]):  # rim layers 1, 2, ... (depth in (d - 1, d]), plane by plane
        d = np.ceil(depth[k]).astype(np.int64)
        inside = (d > 0) & (d < bins)
        all_n += np.bincount(d[inside], minlength=bins)
        solid_n += np.bincount(d[inside], weights=solid[k][inside], minlength=bins)
    share = np.divide(solid_n, all_n, out=np.full(bins, np.nan), where=all_n > 0)[1:]
    if margin is None:
        margin = 0
        for layer, value in enumerate(share[:limit], start=1):
            if not (value >= SHELL_SHARE or value <= 1.0 - SHELL_SHARE):
                margin = layer if layer > 1 else 0  # the first layer of grains, past the wall's blurred edge
                break
        else:
            margin = 0  # solid (or empty) throughout: no wall to peel
    mask = depth > margin
    if not mask.any():
        raise SegmentationError(f"the specimen mask is empty after peeling {margin} voxels (mask_margin=)")
    info = {
        "threshold": t,
        "margin": int(margin),
        "voxels": int(np.count_nonzero(mask)),
        "rim_share": [round(float(v), 3) for v in share[:limit] if np.isfinite(v)],
    }
    return mask, info


def clean_mask(mask: np.ndarray, min_size: int, hole_size: int) -> np.ndarray:
    """Drop grain specks of at most `min_size` voxels and fill holes of at most `hole_size`
    (face-connected regions), in place (one uint32 label buffer serves both steps); returns `mask`."""
    lab = np.empty(mask.shape, dtype=np.uint32)
    ndimage.label(mask, output=lab)
    small = flood.label_sizes(lab) <= min_size
    small[0] = False
    flood.clear_where(mask, lab, small, False)
    ndimage.label(~mask, output=lab)
    fill = flood.label_sizes(lab) <= hole_size
    fill[0] = False
    flood.clear_where(mask, lab, fill, True)
    return mask


# ---------------------------------------------------------------------------------------------
# Region geometry


def _shifted(axis: int):
    """Index pairs (lower, upper) that align each voxel with its neighbour along `axis`."""
    lo = [slice(None)] * 3
    hi = [slice(None)] * 3
    lo[axis] = slice(None, -1)
    hi[axis] = slice(1, None)
    return tuple(lo), tuple(hi)


def _surface_points(mask: np.ndarray) -> np.ndarray:
    """Voxel-index coordinates (n, 3) of the surface voxels of a region (the only hull candidates)."""
    m = np.pad(mask, 1)
    return np.argwhere(m & ~ndimage.binary_erosion(m)).astype(np.float64) - 1.0


def _convex_hull(points: np.ndarray, spacing):
    """scipy ConvexHull of voxel-index points scaled by the spacing; None when degenerate."""
    if len(points) < 5:
        return None
    try:
        return ConvexHull(points * np.asarray(spacing, dtype=np.float64))
    except QhullError:
        return None


def _hull_volume(mask: np.ndarray, spacing) -> float:
    """Convex hull volume of a voxel region: hull of the voxel centres inflated by a quarter
    voxel (volume + area / 4), calibrated so that digitised convex grains of 10 to 40 voxels
    have hull volume = voxel volume within +-4 %, independent of size. 0 for degenerate regions."""
    hull = _convex_hull(_surface_points(mask), spacing)
    if hull is None:
        return 0.0
    return float(hull.volume + 0.25 * float(np.min(spacing)) * hull.area)


def solidity(mask: np.ndarray, spacing=(1.0, 1.0, 1.0)) -> float:
    """Convexity of a voxel region: its volume over the volume of its convex hull.

    Parameters
    ----------
    mask : ndarray of bool, shape (nz, ny, nx)
    spacing : sequence of 3 floats
        Voxel size (z, y, x), any unit.

    Returns
    -------
    float
        In (0, 1], clipped at 1 (digitised convex grains score 1.00 +- 0.04, see
        ``_hull_volume``); 1 for regions too small or flat to have a hull.
    """
    hull = _hull_volume(mask, spacing)
    if hull <= 0:
        return 1.0
    volume = float(np.count_nonzero(mask)) * float(np.prod(spacing))
    return float(min(volume / hull, 1.0))


def _interface_points(mask_a: np.ndarray, mask_b: np.ndarray) -> np.ndarray:
    """Centres (n, 3) of the voxel faces shared by two disjoint regions, voxel-index coordinates."""
    points = []
    for axis in range(3):
        lo, hi = _shifted(axis)
        shared = (mask_a[lo] & mask_b[hi]) | (mask_b[lo] & mask_a[hi])
        p = np.argwhere(shared).astype(np.float64)
        p[:, axis] += 0.5
        points.append(p)
    return np.concatenate(points)


def _hull(points: np.ndarray, spacing) -> float:
    hull = _convex_hull(points, spacing)
    return 0.0 if hull is None else float(hull.volume)


def groove(mask_a: np.ndarray, mask_b: np.ndarray, spacing=(1.0, 1.0, 1.0)) -> float:
    """Concavity of the junction of two touching regions, relative to the smaller one.

    ``(H(A | B) - H(A+) - H(B+)) / min(H(A+), H(B+))``, with ``H`` the volume of the convex hull
    of voxel centres and ``A+``, ``B+`` each region extended by the centres of the voxel faces it
    shares with the other (so that the two part hulls meet at the interface). Two pieces of one
    convex grain fill their joint hull (about 0; -0.2 to 0.02 on phantom grains cut by random
    planes); two grains in contact leave a groove around the contact (0.3 or more on phantom
    contacts).

    Parameters
    ----------
    mask_a, mask_b : ndarray of bool, same shape
        The two regions (disjoint).
    spacing : sequence of 3 floats
        Voxel size (z, y, x).
    """
    faces = _interface_points(mask_a, mask_b)
    ha = _hull(np.concatenate([_surface_points(mask_a), faces]), spacing)
    hb = _hull(np.concatenate([_surface_points(mask_b), faces]), spacing)
    if min(ha, hb) <= 0:
        return 0.0
    return float((_hull(_surface_points(mask_a | mask_b), spacing) - ha - hb) / min(ha, hb))


def _adjacency(labels: np.ndarray):
    """Face-adjacent pairs (a < b) of grains and the number of voxel faces they share."""
    n = int(labels.max())
    codes = []
    for axis in range(3):
        lo, hi = _shifted(axis)
        x, y = labels[lo], labels[hi]
        m = (x != y) & (x > 0) & (y > 0)
        a, b = x[m].astype(np.int64), y[m].astype(np.int64)
        codes.append(np.minimum(a, b) * (n + 1) + np.maximum(a, b))
    codes = np.concatenate(codes)
    pairs, area = np.unique(codes, return_counts=True)
    return pairs // (n + 1), pairs % (n + 1), area


def _union_box(objects, ids):
    """Bounding box (slices) of several regions, from ``ndimage.find_objects`` boxes."""
    boxes = [objects[i - 1] for i in ids]
    return tuple(slice(min(b[k].start for b in boxes), max(b[k].stop for b in boxes)) for k in range(3))


def _interface_ratio(area, size_a, size_b):
    """Interface area over the cross-section of the smaller region's equivalent sphere."""
    small = np.minimum(size_a, size_b).astype(np.float64)
    return area / (np.pi * (3.0 * small / (4.0 * np.pi)) ** (2.0 / 3.0))


def merge_candidates(a, b, area, sizes, interface_ratio: float) -> list[int]:
    """Indices of the touching pairs ``(a[k], b[k])`` that one round of :func:`merge_fragments`
    tests, in the order it tests them (decreasing interface ratio, at least `interface_ratio`).

    Parameters
    ----------
    a, b, area : ndarray
        Touching pairs of region ids and the voxel faces they share (as the adjacency gives them).
    sizes : ndarray
        Voxel count of every region id.
    interface_ratio : float
        As :func:`merge_fragments`.
    """
    ratio = _interface_ratio(area, sizes[a], sizes[b])
    candidates = []
    for k in np.argsort(-ratio):
        if ratio[k] < interface_ratio:
            break
        candidates.append(int(k))
    return candidates


def merge_round(a, b, candidates, groove_of, max_groove: float) -> list[tuple[int, int]]:
    """The merges of one round of :func:`merge_fragments`: each region at most once, pairs in the
    order of `candidates`, a pair merged when its groove is below `max_groove`.

    Parameters
    ----------
    a, b : ndarray
        Touching pairs of region ids.
    candidates : list of int
        Pair indices in the order they are tested (:func:`merge_candidates`).
    groove_of : callable
        ``groove_of(k)``: the :func:`groove` of pair `k` (asked only for pairs whose regions are
        both untouched in this round).
    max_groove : float

    Returns
    -------
    list of (int, int)
        Pairs ``(i, j)``: region `j` joins region `i`, in order.
    """
    touched: set[int] = set()
    merges = []
    for k in candidates:
        i, j = int(a[k]), int(b[k])
        if i in touched or j in touched:
            continue
        if groove_of(k) >= max_groove:
            continue
        merges.append((i, j))
        touched.update((i, j))
    return merges


def merge_fragments(
    labels, spacing=(1.0, 1.0, 1.0), *, interface_ratio: float = 0.5, max_groove: float = 0.15, max_rounds: int = 4
):
    """Merge neighbouring regions that are pieces of one grain.

    Two face-adjacent regions merge when their interface is large (at least `interface_ratio`
    times the cross-section of the smaller region's volume-equivalent sphere; a true contact
    between grains is usually smaller) and their junction has no groove (:func:`groove` below
    `max_groove`). Pairs are merged in order of decreasing interface ratio, each region at most
    once per round, for up to `max_rounds` rounds.

    Parameters
    ----------
    labels : ndarray of int, shape (nz, ny, nx)
        Label volume, 0 = background. Not modified.
    spacing : sequence of 3 floats
        Voxel size (z, y, x).

    Returns
    -------
    labels : ndarray
        New label volume (same dtype; ids of merged regions disappear, leaving gaps).
    n_merged : int
    """
    return _merge_inplace(np.array(labels, copy=True), spacing, interface_ratio, max_groove, max_rounds)


def _sizes(labels: np.ndarray) -> np.ndarray:
    """Voxel count per label (no int64 copy of the volume, unlike ``np.bincount``)."""
    if labels.dtype == np.uint32 and labels.flags.c_contiguous:
        return flood.label_sizes(labels)
    return np.bincount(labels.ravel())


def _merge_inplace(labels, spacing, interface_ratio, max_groove, max_rounds):
    merged = 0
    for _ in range(max_rounds):
        a, b, area = _adjacency(labels)
        if a.size == 0:
            break
        objects = ndimage.find_objects(labels)

        def groove_of(k, a=a, b=b, objects=objects):
            sub = labels[_union_box(objects, (int(a[k]), int(b[k])))]
            return groove(sub == a[k], sub == b[k], spacing)

        # the regions of a round's merges are distinct, so a merge changes no other pair's groove
        merges = merge_round(a, b, merge_candidates(a, b, area, _sizes(labels), interface_ratio), groove_of, max_groove)
        for i, j in merges:
            sub = labels[_union_box(objects, (i, j))]
            sub[sub == j] = i
        merged += len(merges)
        if not merges:
            break
    return labels, merged


def split_nonconvex(
    labels,
    distance,
    spacing=(1.0, 1.0, 1.0),
    *,
    max_solidity: float = 0.9,
    h: float = 1.0,
    min_size: int = 30,
    min_groove: float = 0.15,
):
    """Split regions that are several grains, judged by convexity.

    A region with :func:`solidity` below `max_solidity` is re-flooded (watershed of the
    inverted `distance`) from the h-maxima of `distance` with h / 2, then h / 4 (both on the
    distance rounded to uint16 levels of at most 1/256 voxel, :mod:`imaging.flood`); the split is
    kept when every piece has more than `min_size` voxels and every pair of touching pieces
    meets in a groove (:func:`groove` at least `min_groove`), i.e. the pieces are separate grains
    by the same test that :func:`merge_fragments` uses.

    Parameters
    ----------
    labels : ndarray of int, shape (nz, ny, nx)
        Not modified.
    distance : ndarray of float, shape (nz, ny, nx)
        Distance transform of the grain mask (voxel units; uint16 values are taken as levels
        of 1 voxel).
    spacing : sequence of 3 floats

    Returns
    -------
    labels : ndarray
        New label volume; new pieces get ids above the old maximum.
    n_split : int
        Regions split.
    flagged : list of int
        Ids of the regions found non-convex (split or not).
    """
    return _split_inplace(np.array(labels, copy=True), distance, 1.0, spacing, max_solidity, h, min_size, min_groove)


def _split_inplace(labels, distance, scale, spacing, max_solidity, h, min_size, min_groove):
    """:func:`split_nonconvex` on `labels` in place; the distance is ``distance * scale`` (so
    that uint16 levels serve, cut out one region at a time)."""
    objects = ndimage.find_objects(labels)
    next_id = int(labels.max()) + 1
    n_split = 0
    flagged = []
    for i, box in enumerate(objects, start=1):
        if box is None:
            continue
        region = labels[box] == i
        if region.sum() <= 2 * min_size or solidity(region, spacing) >= max_solidity:
            continue
        flagged.append(i)
        if distance.dtype == np.uint16:  # levels of the quantum `scale`
            levels, quantum = np.where(region, distance[box], 0).astype(np.uint16), scale
        else:
            d = np.where(region, distance[box] * scale, 0.0).astype(np.float32)
            quantum = flood.quantum_for(float(d.max()))
            levels = flood.quantise(d, region, quantum)
        pieces, n = split_region(levels, quantum, spacing, h, min_size, min_groove)
        if pieces is not None:
            out = labels[box]
            for k in range(2, n + 1):
                out[pieces == k] = next_id
                next_id += 1
            n_split += 1
    return labels, n_split, flagged


def split_region(levels: np.ndarray, quantum: float, spacing, h: float, min_size: int, min_groove: float):
    """The split that :func:`split_nonconvex` makes of one non-convex region, if any.

    The region is flooded from the h-maxima of its levels with h / 2, then h / 4; the first
    flood whose pieces all have more than `min_size` voxels and all meet in grooves of at least
    `min_groove` is the split.

    Parameters
    ----------
    levels : ndarray of uint16, shape (nz, ny, nx)
        The region's distance levels (0 outside it), cropped to its bounding box.
    quantum : float
        Voxels per level.
    spacing : sequence of 3 floats
    h, min_size, min_groove : float, int, float
        As :func:`split_nonconvex`.

    Returns
    -------
    pieces : ndarray of uint32 or None
        Pieces 1..n (0 outside the region); None when the region is not split.
    n : int
        Number of pieces (0 when not split).
    """
    for h_try in (h / 2.0, h / 4.0):
        markers, n = flood.h_maxima_markers(levels, depth_in_levels(h_try, quantum))
        if n < 2:
            continue
        pieces = flood.watershed(levels, markers)
        if np.any(np.bincount(pieces.ravel())[1:] <= min_size):
            continue
        pa, pb, _ = _adjacency(pieces)
        if all(groove(pieces == x, pieces == y, spacing) >= min_groove for x, y in zip(pa, pb)):
            return pieces, n
    return None, 0


def _absorb_small(labels, min_size):
    """Give regions of at most `min_size` voxels to the neighbour they share most faces with,
    or to the background when they touch none. In place."""
    table, n = absorb_table(_sizes(labels), min_size, lambda: _adjacency(labels))
    if n == 0:
        return labels, 0
    return _relabel(labels, table.astype(labels.dtype)), n


def absorb_table(sizes: np.ndarray, min_size: int, adjacency) -> tuple[np.ndarray, int]:
    """Where the small regions go: each region of at most `min_size` voxels to the neighbour it
    shares most faces with (the first such pair on a tie), or to the background.

    Parameters
    ----------
    sizes : ndarray of int
        Voxel count of every region id (index 0 = background).
    min_size : int
    adjacency : callable
        ``adjacency()`` gives the touching pairs ``(a, b, area)`` (a < b, sorted), called only
        when some region is small.

    Returns
    -------
    table : ndarray of int64
        New id of every id (the identity for the regions kept).
    n : int
        Regions absorbed.
    """
    table = np.arange(sizes.size, dtype=np.int64)
    small = np.flatnonzero(sizes <= min_size)
    small = small[small > 0]
    if small.size == 0:
        return table, 0
    a, b, area = adjacency()
    target = np.zeros(sizes.size, dtype=np.int64)
    best = np.zeros(sizes.size)
    for x, y, n in zip(a, b, area):
        for s, o in ((x, y), (y, x)):
            if sizes[s] <= min_size and sizes[o] > min_size and n > best[s]:
                best[s], target[s] = n, o
    table[small] = target[small]
    return table, int(small.size)


def _relabel(labels, table):
    """``table[labels]`` in place for uint32 volumes (a new array otherwise)."""
    if labels.dtype == np.uint32 and labels.flags.c_contiguous:
        return flood.apply_table(labels, table)
    return table[labels].astype(labels.dtype)


def _border_flags(labels: np.ndarray) -> np.ndarray:
    n = int(labels.max())
    flags = np.zeros(n + 1, dtype=bool)
    for axis in range(3):
        for end in (0, -1):
            face = np.take(labels, end, axis=axis)
            flags[np.unique(face)] = True
    flags[0] = False
    return flags


def _finish(labels, remove_border):
    """Consecutive ids, border flags, optional removal of cut grains (in place for uint32)."""
    if labels.dtype != np.uint32 or not labels.flags.c_contiguous:
        labels = np.ascontiguousarray(labels, dtype=np.uint32)
    table, flags, removed = final_ids(_sizes(labels), _border_flags(labels), remove_border)
    return _relabel(labels, table.astype(np.uint32)), flags, removed


def final_ids(sizes: np.ndarray, border: np.ndarray, remove_border: bool):
    """The last step of :func:`segment`: consecutive ids in the order of the old ones, border
    flags, and the removal of the grains cut by the border when asked.

    Parameters
    ----------
    sizes : ndarray of int
        Voxel count of every id (index 0 = background).
    border : ndarray of bool
        Whether each id touches a face of the volume (at least as long as the ids present).
    remove_border : bool

    Returns
    -------
    table : ndarray of int64
        Final id of every id (0 for the background and the removed grains).
    flags : ndarray of bool, shape (n + 1,)
        Border flags of the final ids 0..n.
    removed : int
        Grains removed.
    """
    present = np.asarray(sizes) > 0
    present[0] = False
    table = np.zeros(present.size, dtype=np.int64)
    table[present] = np.arange(1, int(present.sum()) + 1)
    flags = np.zeros(int(present.sum()) + 1, dtype=bool)
    flags[table[present & np.asarray(border, dtype=bool)[: present.size]]] = True
    removed = 0
    if remove_border and flags.any():
        keep = np.arange(flags.size, dtype=np.int64)
        keep[flags] = 0
        kept = keep > 0
        again = np.zeros(flags.size, dtype=np.int64)
        again[kept] = np.arange(1, int(kept.sum()) + 1)
        table = again[keep[table]]
        removed = int(flags.sum())
        flags = np.zeros(int(kept.sum()) + 1, dtype=bool)
    return table, flags, removed


# ---------------------------------------------------------------------------------------------
# The two paths


def _classical(
    grey,
    spacing,
    threshold,
    smooth,
    h,
    min_size,
    hole_size,
    merge,
    interface_ratio,
    max_groove,
    split,
    split_solidity,
    mask,
    on_step=None,
    probabilities=None,
    phase=None,
    classes=3,
):
    """The classical path; `on_step(name)`, when given, is called after each step (for
    benchmarks/bench_imaging.py's per-step breakdown). With `probabilities` (a checked grain
    probability map) the grain mask is where it exceeds `threshold` instead of the grey values;
    with `phase`, the grains are that phase (:func:`binarize`)."""
    step = on_step if on_step is not None else (lambda name: None)
    info: dict[str, Any] = {}
    if probabilities is not None:
        grey = probabilities
    if smooth > 0:
        grey = ndimage.gaussian_filter(np.asarray(grey, dtype=np.float32), sigma=smooth / spacing)
    if probabilities is not None:
        binary, t = above(grey, threshold), float(threshold)
        if not binary.any():
            raise SegmentationError(f"no grain found: no probability above {t:g} (max {float(grey.max()):g})")
        if binary.all():
            raise SegmentationError(f"every voxel is grain: all probabilities above {t:g}; no pore space")
    else:
        binary, t = binarize(grey, threshold, phase=phase, classes=classes, mask=mask)
    del grey  # the smoothed copy, if any
    info["threshold"] = [None if not math.isfinite(v) else v for v in t] if isinstance(t, tuple) else t
    if mask is not None:
        binary &= mask
    clean_mask(binary, min_size, hole_size)
    if not binary.any():
        raise SegmentationError(f"no grain found: every region above the threshold {t:g} has at most {min_size} voxels")
    step("threshold")
    levels, quantum = _ridge_levels(binary, spacing)
    del binary  # the grain mask is now levels > 0
    info["distance_quantum"] = quantum
    step("distance")
    labels, info["n_markers"] = flood.h_maxima_markers(levels, depth_in_levels(h, quantum))
    step("markers")
    flood.watershed(levels, labels)
    step("watershed")
    labels, info["n_absorbed"] = _absorb_small(labels, min_size)
    info["n_merged"] = 0
    if merge:
        labels, info["n_merged"] = _merge_inplace(labels, spacing, interface_ratio, max_groove, 4)
    info["n_split"], info["nonconvex_ids"] = 0, []
    if split:
        labels, info["n_split"], info["nonconvex_ids"] = _split_inplace(
            labels, levels, quantum, spacing, split_solidity, h, min_size, max_groove
        )
    step("repairs")
    return labels, info


def _ridge_levels(binary, spacing):
    """Smoothed Euclidean distance transform of the grain mask (voxels of the smallest spacing),
    as uint16 levels (0 outside the mask) and their quantum."""
    distance = edt.edt(binary, anisotropy=tuple(float(s) for s in spacing), black_border=False, parallel=1)
    # A little smoothing removes the voxel-scale ripples of the distance along flat faces and
    # ridges, which would otherwise each become a marker. In place: one float32 volume.
    ndimage.gaussian_filter(distance, sigma=1.0 / spacing, output=distance)
    quantum = flood.quantum_for(float(distance.max()))
    return flood.quantise(distance, binary, quantum), quantum


def depth_in_levels(h: float, quantum: float) -> int:
    """Marker depth `h` (voxels) in whole levels of `quantum`, rounded up (at least 1)."""
    return max(1, int(np.ceil(h / quantum - 1e-6)))


#: Former private names, kept for existing callers.
_in_levels = depth_in_levels
_clean = clean_mask
_above = above


def _check_probabilities(proba, shape, grain_classes=None) -> np.ndarray:
    """Checked class probabilities as (3, z, y, x): background, grain interior, grain boundary.

    With `grain_classes` = (interior, boundary), `proba` may hold any number of classes (C, z, y,
    x); those two are the grains' and every other class counts as background (a matrix, a
    container, air)."""
    p = np.asarray(proba, dtype=np.float32)
    if grain_classes is None:
        if p.shape != (3,) + tuple(shape):
            raise SegmentationError(
                f"classifier.predict_proba must return shape (3, z, y, x) = {(3,) + tuple(shape)}; got {p.shape}"
            )
    elif p.ndim != 4 or p.shape[1:] != tuple(shape):
        raise SegmentationError(
            f"classifier.predict_proba must return shape (C, z, y, x) with (z, y, x) = {tuple(shape)}; got {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise SegmentationError("classifier probabilities hold NaN or infinite values")
    if p.min() < -1e-3 or p.max() > 1 + 1e-3:
        raise SegmentationError(f"classifier probabilities must lie in [0, 1]; got [{p.min():g}, {p.max():g}]")
    if grain_classes is None:
        return p
    interior, boundary = _grain_classes(grain_classes, p.shape[0])
    background = np.clip(1.0 - p[interior] - p[boundary], 0.0, 1.0)
    return np.stack([background, p[interior], p[boundary]])


def _grain_classes(grain_classes, n_classes: int) -> tuple[int, int]:
    """(interior, boundary) class indices among `n_classes`, checked."""
    if not isinstance(grain_classes, (tuple, list)) or len(grain_classes) != 2:
        raise SegmentationError(f"grain_classes must be (interior, boundary) class indices; got {grain_classes!r}")
    interior, boundary = (
        integer(v, f"grain_classes {name}", minimum=0, error=SegmentationError)
        for v, name in zip(grain_classes, ("interior", "boundary"))
    )
    if max(interior, boundary) >= n_classes or interior == boundary:
        raise SegmentationError(
            f"grain_classes {tuple(grain_classes)} must be two different classes of the classifier's {n_classes}"
        )
    return interior, boundary


def classifier_entropy(proba: np.ndarray) -> float:
    """Mean Shannon entropy of per-voxel class probabilities (3, z, y, x), normalised by log(3):
    0 when the classifier is certain everywhere, 1 when it cannot tell the classes apart."""
    p = np.clip(proba, 1e-7, 1.0)
    return float((-(p * np.log(p)).sum(axis=0)).mean() / np.log(p.shape[0]))


def classifier_confident(entropy: float, max_entropy: float = MAX_ENTROPY) -> bool:
    """Whether a classifier whose probabilities have the mean normalised ``entropy``
    (:func:`classifier_entropy`, 0 to 1) is trusted: ``entropy <= max_entropy``.

    The one judgement of a classifier's confidence: :func:`segment` falls back to the classical
    path when it is False, and whoever probes a classifier before segmenting asks it too.
    """
    return float(entropy) <= float(max_entropy)


def _classifier_probabilities(volume, classifier, shape, grain_classes=None):
    if not hasattr(classifier, "predict_proba"):
        raise SegmentationError(f"classifier {type(classifier).__name__} has no predict_proba(volume) method")
    return _check_probabilities(classifier.predict_proba(volume), shape, grain_classes)


def _with_classifier(p, spacing, h, min_size, mask, merge, interface_ratio, max_groove):
    """Classifier path: grains where background is not the most likely class; markers are the
    h-maxima of the distance transform of their *cores* (interior more likely than boundary), so
    the boundary class separates touching grains before any marker is placed; watershed on that
    distance within the grains, then the same fragment repair as the classical path. The same
    compiled distance, marker and watershed steps as the classical path (:mod:`imaging.flood`)."""
    background, interior, boundary = p
    grain = ~((background >= interior) & (background >= boundary))
    if mask is not None:
        grain &= mask
    if not grain.any():
        raise SegmentationError("no grain found: the classifier gives background as most likely everywhere")
    if grain.all():
        raise SegmentationError("every voxel is grain according to the classifier; no pore space")
    core = grain & (interior > boundary)
    if not core.any():
        raise SegmentationError(
            "no grain found: no voxel where the classifier finds interior more likely than boundary"
        )
    distance = edt.edt(core, anisotropy=tuple(float(s) for s in spacing), black_border=False, parallel=1)
    ndimage.gaussian_filter(distance, sigma=1.0 / spacing, output=distance)
    distance *= core
    quantum = flood.quantum_for(float(distance.max()))
    # grain voxels outside the cores get the lowest level: flooded last, from the nearest core
    levels = flood.quantise(distance, grain, quantum)
    del distance, grain
    labels, n_markers = flood.h_maxima_markers(np.where(core, levels, 0).astype(np.uint16), depth_in_levels(h, quantum))
    del core
    flood.watershed(levels, labels)
    del levels
    labels, n_absorbed = _absorb_small(labels, min_size)
    n_merged = 0
    if merge:
        labels, n_merged = _merge_inplace(labels, spacing, interface_ratio, max_groove, 4)
    info = {"distance_quantum": quantum, "n_markers": int(n_markers), "n_absorbed": n_absorbed, "n_merged": n_merged}
    return labels, info


def _specimen(grey, mask, margin, classes):
    """The specimen mask (bool, or None) and what it is, from the `mask` argument of :func:`segment`."""
    if mask is None:
        if margin is not None:
            raise SegmentationError("mask_margin peels a mask: give mask= (an array or 'auto') too")
        return None, None
    if isinstance(mask, str):
        if mask != "auto":
            raise SegmentationError(f"mask must be an array or 'auto'; got {mask!r}")
        mask, info = specimen_mask(grey, classes=classes, margin=margin)
        return mask, {"source": "auto", **info}
    mask = np.asarray(mask)
    if mask.shape != grey.shape:
        raise SegmentationError(f"mask shape {mask.shape} differs from the volume's {grey.shape}")
    mask = mask.astype(bool, copy=False) if mask.dtype == bool else mask != 0
    margin = 0 if margin is None else integer(margin, "mask_margin", minimum=0, error=SegmentationError)
    if margin:
        mask = edt.edt(mask, black_border=False, parallel=1) > margin
    n = int(np.count_nonzero(mask))
    if n == 0:
        raise SegmentationError(f"the mask holds no voxel{f' after peeling {margin}' if margin else ''}")
    return mask, {"source": "given", "margin": margin, "voxels": n}


def _phase_text(phase, classes, bounds) -> str:
    lo = "min" if bounds[0] is None else f"{bounds[0]:g}"
    hi = "max" if bounds[1] is None else f"{bounds[1]:g}"
    if isinstance(phase, (tuple, list)):
        return f"of grey values ({lo}, {hi}]"
    return f"{phase} of {classes} multi-Otsu classes, grey values ({lo}, {hi}]"


def _mask_text(info) -> str:
    what = "specimen found in the scan" if info["source"] == "auto" else "mask given"
    peeled = f", rim of {info['margin']} voxels peeled" if info.get("margin") else ""
    return f"{what} ({info['voxels']} voxels{peeled})"


def path_reason(classifier, entropy: float | None, max_entropy: float) -> tuple[str, str]:
    """The path a segmentation takes, "classifier" or "classical", and why: the classifier's when
    one is given (its mean class `entropy` measured) and :func:`classifier_confident`."""
    if entropy is None:
        return "classical", "no classifier given: threshold, distance transform, marker watershed"
    name = type(classifier).__name__
    if classifier_confident(entropy, max_entropy):
        return "classifier", (
            f"classifier {name} is confident on this scan (mean normalised entropy {entropy:.3f} <= "
            f"{max_entropy}): markers in the cores of its interior class, watershed within its grain class"
        )
    return "classical", (
        f"classifier {name} is not confident on this scan (mean normalised entropy {entropy:.3f} > "
        f"{max_entropy}): fell back to threshold, distance transform, marker watershed"
    )


def classifier_options(h, min_size, merge, interface_ratio, max_groove, remove_border, max_entropy) -> dict:
    """The options of the classifier path as :attr:`Segmentation.info` records them."""
    return {
        "h": h,
        "min_size": min_size,
        "merge": merge,
        "interface_ratio": interface_ratio,
        "max_groove": max_groove,
        "remove_border": remove_border,
        "max_entropy": max_entropy,
    }


def classical_options(
    threshold, smooth, h, min_size, hole_size, merge, interface_ratio, max_groove, split, split_solidity, remove_border
) -> dict:
    """The options of the classical path as :attr:`Segmentation.info` records them (one list for
    the in-memory and the chunked path)."""
    return {
        "threshold": threshold,
        "smooth": smooth,
        "h": h,
        "min_size": min_size,
        "hole_size": hole_size,
        "merge": merge,
        "interface_ratio": interface_ratio,
        "max_groove": max_groove,
        "split": split,
        "split_solidity": split_solidity,
        "remove_border": remove_border,
    }


def segment(
    volume,
    classifier=None,
    *,
    threshold="iso50",
    smooth: float = 0.0,
    h: float = 1.0,
    min_size: int = 30,
    hole_size: int = 30,
    merge: bool = True,
    interface_ratio: float = 0.5,
    max_groove: float = 0.15,
    split: bool = True,
    split_solidity: float = 0.9,
    max_entropy: float = MAX_ENTROPY,
    remove_border: bool = False,
    mask=None,
    on_step=None,
    probabilities=None,
    channel: int = 0,
    probability_threshold: float = 0.5,
    phase=None,
    classes: int = 3,
    mask_margin: int | None = None,
    grain_classes=None,
) -> Segmentation:
    """Segment a scan into grains.

    Parameters
    ----------
    volume : Volume or ndarray, shape (nz, ny, nx)
        Grey values, grains brighter than pores (preprocess first if needed). Not modified.
    classifier : object, optional
        Anything with ``predict_proba(volume) -> (3, nz, ny, nx)`` probabilities of background,
        grain interior, grain boundary. When given and confident (`max_entropy`), the classifier
        path is used: markers from the distance transform of the voxels it finds more likely
        interior than boundary (marker depth `h`), watershed within the voxels it does not find
        background, and the fragment repair of the classical path (`merge`).
    threshold : {"iso50", "otsu", "multiotsu"} or float
        Binarisation of the classical path, see :func:`binarize`.
    smooth : float
        Gaussian smoothing (voxels) of the grey values before binarisation; 0 (default) for
        none. Phantoms with noise of 10 % of the contrast segment as well without it, and
        smoothing shrinks convex grains a little (it moves their half-height surface inwards).
    h : float
        Marker depth, voxels: a maximum of the (lightly smoothed) distance transform becomes a
        marker when it rises at least `h` above the saddle joining it to a higher one. Larger
        values merge more (repaired by `split`), smaller ones split more (repaired by `merge`).
    min_size : int
        Grains of at most this many voxels are given to their main neighbour or dropped.
    hole_size : int
        Pore pockets of at most this many voxels enclosed in grains are filled (noise holes).
    merge : bool
        Merge fragments of one grain (see the module notes).
    interface_ratio, max_groove : float
        Merge criteria, see :func:`merge_fragments`; `max_groove` is also the smallest groove
        between the pieces of an accepted split (:func:`split_nonconvex`).
    split : bool
        Try to split regions of solidity below `split_solidity`.
    split_solidity : float
        Solidity below which a region is taken as possibly several grains.
    max_entropy : float
        Confidence criterion of the classifier path: when the mean per-voxel entropy of its
        probabilities, normalised to [0, 1] (:func:`classifier_entropy`), exceeds this value the
        classifier is taken as not confident on this scan (:func:`classifier_confident`) and the
        classical path runs instead; ``Segmentation.reason`` says so. Default
        :data:`MAX_ENTROPY`.
    remove_border : bool
        Remove the grains that touch a face of the volume.
    mask : ndarray or "auto", optional
        Specimen mask: grains are segmented only inside it, and only its voxels set the
        threshold. An array of the volume's shape (bool, or labels: non-zero is inside), or
        ``"auto"`` to find the specimen without the air around it and its container or membrane
        (:func:`specimen_mask`, with `classes` and `mask_margin`).
    mask_margin : int, optional
        Voxels peeled off the mask's rim (a membrane, a wall); default found for ``"auto"``
        (:func:`specimen_mask`) and 0 for a given mask.
    on_step : callable, optional
        ``on_step(name)`` after each step of the classical path and after the final relabelling
        ("finish"), e.g. to time them (benchmarks/bench_imaging.py).
    probabilities : ndarray or str or Path, optional
        A grain probability map in place of a classifier: an array (nz, ny, nx) of the
        probability in [0, 1] that each voxel is grain, or a file of one (an ilastik HDF5
        export, see :func:`imaging.read_probabilities`). The grain mask is then where it exceeds
        `probability_threshold` (instead of the grey-value `threshold`), smoothed first by
        `smooth` when given, and the classical path runs from there. Not with `classifier`.
    channel : int
        The grain channel of a probability map file with several (default 0, the first).
    probability_threshold : float
        Grain where the probability exceeds this value, in (0, 1) (default 0.5).
    phase : int or (float, float), optional
        The phase holding the grains, for scans of more than two phases (grains in a matrix, a
        specimen in its container): a multi-Otsu class index of `classes` classes (0 = darkest)
        or a grey range ``(lo, hi)``, in place of `threshold` (:func:`binarize`). Classical path.
    classes : int
        Multi-Otsu classes of `phase` and of the background split of ``mask="auto"`` (default 3).
    grain_classes : (int, int), optional
        For a classifier whose ``predict_proba`` returns more classes than background, interior
        and boundary: the indices of the grains' interior and boundary classes; every other class
        is background. Default: the classes are (background, interior, boundary).

    Returns
    -------
    Segmentation

    Raises
    ------
    SegmentationError
        On an empty, constant or non-finite volume, when no grain or no pore is found, when
        the classifier output is unusable, or when a probability map does not match the scan
        (shape) or holds values outside [0, 1].
    ScanFormatError
        When a probability map file cannot be read (missing dataset or channel).
    """
    grey, rel_spacing = _scan(volume)
    shape = grey.shape
    if probabilities is not None:
        if classifier is not None:
            raise SegmentationError("give a classifier or probabilities, not both")
        if not 0 < probability_threshold < 1:
            raise SegmentationError(f"probability_threshold must lie in (0, 1); got {probability_threshold!r}")
        source = "probabilities"
        if isinstance(probabilities, (str, Path)):
            source = str(probabilities)
            probabilities = read_probabilities(probabilities, channel)
        probabilities = check_probabilities(probabilities, shape, source)
    if min_size < 0 or hole_size < 0 or h <= 0:
        raise SegmentationError(f"min_size and hole_size must be >= 0 and h > 0; got {min_size}, {hole_size}, {h}")
    if phase is not None:
        if not (isinstance(threshold, str) and threshold.lower() == "iso50"):
            raise SegmentationError(f"give threshold or phase, not both; got threshold {threshold!r}, phase {phase!r}")
        if classifier is not None or probabilities is not None:
            raise SegmentationError(
                "phase chooses the grey values of the classical path; not with a classifier (see grain_classes) "
                "or probabilities"
            )
    mask, mask_info = _specimen(grey, mask, mask_margin, classes)
    options = classical_options(
        threshold,
        smooth,
        h,
        min_size,
        hole_size,
        merge,
        interface_ratio,
        max_groove,
        split,
        split_solidity,
        remove_border,
    )
    if phase is not None:
        options.update(phase=list(phase) if isinstance(phase, (tuple, list)) else phase, classes=classes)
    if mask_info is not None:
        options["mask"] = mask_info["source"]
    entropy = None
    if classifier is not None:
        vol = volume if isinstance(volume, Volume) else Volume(np.asarray(volume))
        proba = _classifier_probabilities(vol, classifier, shape, grain_classes)
        entropy = classifier_entropy(proba)

    def classical(source, level, **grain_map):
        return _classical(
            source,
            rel_spacing,
            level,
            smooth,
            h,
            min_size,
            hole_size,
            merge,
            interface_ratio,
            max_groove,
            split,
            split_solidity,
            mask,
            on_step,
            phase=phase,
            classes=classes,
            **grain_map,
        )

    if probabilities is not None:
        labels, info = classical(None, probability_threshold, probabilities=probabilities)
        path = "probabilities"
        reason = (
            f"probability map given ({source}): grain where the probability exceeds {probability_threshold:g}, "
            "then distance transform, marker watershed"
        )
        options = {**options, "threshold": probability_threshold, "probabilities": source}
        if source != "probabilities":
            options["channel"] = int(channel)
    else:
        path, reason = path_reason(classifier, entropy, max_entropy)
        if path == "classifier":
            labels, info = _with_classifier(proba, rel_spacing, h, min_size, mask, merge, interface_ratio, max_groove)
            options = classifier_options(h, min_size, merge, interface_ratio, max_groove, remove_border, max_entropy)
        else:
            labels, info = classical(grey, threshold)
    if entropy is not None:
        info["classifier_entropy"] = entropy
    if phase is not None and path == "classical":
        reason += f"; grains are the phase {_phase_text(phase, classes, info['threshold'])}"
    if mask_info is not None:
        info["mask"] = mask_info
        reason += f"; only within the {_mask_text(mask_info)}"
    labels, flags, removed = _finish(labels, remove_border)
    if on_step is not None:
        on_step("finish")
    if labels.max() == 0:
        raise SegmentationError("no grain left after removing the grains cut by the border")
    info.update(
        {"n_grains": int(labels.max()), "n_border": int(flags.sum()), "n_border_removed": removed, "options": options}
    )
    return Segmentation(labels=labels, path_used=path, reason=reason, border_flags=flags, info=info)
