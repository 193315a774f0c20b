"""Train a voxel classifier on phantoms rendered to look like a target scan.

    clf = train_matched_classifier(volume)          # a Volume read with imaging.read_volume
    seg = imaging.segment(volume, clf)

The shipped default model (:mod:`ml.train_default`) covers typical laboratory scans. A scan that
is noisier, blurrier or of other grain sizes is better served by a model trained on phantoms that
reproduce it, which needs no annotation at all:

1. :func:`ml.scan_match.estimate_scan_characteristics` measures the target's grey levels of pore
   and grain, its noise (fraction of the contrast) and its blur (point-spread sigma, voxels).
2. The grain size range is estimated from a quick classical segmentation of (a central crop of)
   the target, unless given: the thickness and length of each grain not cut by the crop are
   those of its equivalent ellipsoid (``2 sqrt(5 l)`` for each eigenvalue ``l`` of the covariance
   of its voxel positions, exact for ellipsoids); the range runs from the 5th percentile of the
   thicknesses to the 95th percentile of the lengths. The number of grains to pack follows from
   the target's solid fraction and mean grain volume, so the phantoms are about as dense.
3. ``n_phantoms`` phantoms of ``shape`` are rendered with those characteristics (each from its own
   seed, drawn from ``seed``), in the target's voxel type, and the classifier is trained on the
   dense :func:`~ml.classifier.boundary_annotations` of their ground-truth labels.

The model's ``meta["provenance"]`` records the target (source file, shape), the estimated
characteristics, the size range and how it was found, every phantom's parameters and seed, so a
model can be traced back and rebuilt: the same target and seed give the same weights.
"""

from __future__ import annotations

import numpy as np

from imaging.errors import SegmentationError
from imaging.features import FeatureConfig
from imaging.phantom import make_phantom
from imaging.segment import segment

from .classifier import ModelError, VoxelClassifier, boundary_annotations, train_classifier
from .scan_match import estimate_scan_characteristics

__all__ = ["train_matched_classifier", "estimate_size_range"]

#: Edge (voxels) of the central crop of the target segmented to estimate grain sizes.
SIZE_CROP = 128
#: Smallest grain thickness (voxels) a phantom is drawn with.
MIN_THICKNESS = 4.0
#: Grains (not cut by the crop) needed for a size estimate.
MIN_GRAINS = 5
#: Largest number of grains packed in one phantom.
MAX_PHANTOM_GRAINS = 3000
_PHANTOM_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))


def _central_crop(data: np.ndarray, edge: int) -> np.ndarray:
    starts = [max((n - edge) // 2, 0) for n in data.shape]
    return data[tuple(slice(s, s + min(edge, n)) for s, n in zip(starts, data.shape))]


def estimate_size_range(volume, *, crop: int = SIZE_CROP) -> dict:
    """Grain sizes of a scan from a quick classical segmentation of a central crop.

    Parameters
    ----------
    volume : imaging.Volume or ndarray (z, y, x)
        Grey values, grains brighter than pores.
    crop : int
        Edge of the central crop segmented, voxels.

    Returns
    -------
    dict
        ``size_range`` (smallest thickness, largest length; voxels, as
        :func:`imaging.phantom.make_phantom` takes it), ``mean_grain_voxels``,
        ``n_grains_measured``, ``crop_shape``.

    Raises
    ------
    SegmentationError
        When the crop holds fewer than :data:`MIN_GRAINS` grains not cut by its border.
    """
    data = _central_crop(np.asarray(getattr(volume, "data", volume)), int(crop))
    seg = segment(np.asarray(data, dtype=np.float32))
    labels = seg.labels
    inside = np.flatnonzero(~seg.border_flags[1:]) + 1
    if inside.size < MIN_GRAINS:
        raise SegmentationError(
            f"cannot estimate grain sizes: the central {data.shape} crop holds {inside.size} grains not cut by its "
            f"border (need {MIN_GRAINS}); pass size_range=(smallest thickness, largest length) in voxels"
        )
    coords = np.indices(labels.shape).reshape(3, -1).T.astype(np.float64)
    flat = labels.ravel()
    keep = np.isin(flat, inside)
    ids, pts = flat[keep], coords[keep]
    order = np.argsort(ids, kind="stable")
    ids, pts = ids[order], pts[order]
    bounds = np.flatnonzero(np.diff(ids)) + 1
    thickness, length, voxels = [], [], []
    for p in np.split(pts, bounds):
        if len(p) < 4:
            continue
        eig = np.clip(np.linalg.eigvalsh(np.cov(p.T)), 0.0, None)
        thickness.append(2.0 * np.sqrt(5.0 * eig[0]))
        length.append(2.0 * np.sqrt(5.0 * eig[-1]))
        voxels.append(len(p))
    lo = max(float(np.percentile(thickness, 5)), MIN_THICKNESS)
    hi = max(float(np.percentile(length, 95)), lo)
    return {
        "size_range": (round(lo, 2), round(hi, 2)),
        "mean_grain_voxels": float(np.mean(voxels)),
        "n_grains_measured": len(voxels),
        "crop_shape": list(data.shape),
    }


def _phantom_seeds(seed: int, n: int) -> list[int]:
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(int(seed)).spawn(n)]


def train_matched_classifier(
    target_volume,
    *,
    n_phantoms: int = 2,
    shape=(96, 96, 96),
    size_range=None,
    seed: int = 0,
    progress: bool = False,
    phantom_options: dict | None = None,
    config: FeatureConfig = FeatureConfig(),
    **train_options,
) -> VoxelClassifier:
    """Train a voxel classifier on phantoms matched to a target scan (see the module notes).

    Parameters
    ----------
    target_volume : imaging.Volume or ndarray (z, y, x)
        The scan to be segmented (or a representative crop of it); grains brighter than pores.
        Not modified.
    n_phantoms : int
        Training phantoms to render.
    shape : tuple of 3 ints
        Grid of each phantom (z, y, x), voxels; it must hold a few of the largest grains.
    size_range : (float, float), optional
        Smallest grain thickness and largest grain length, voxels. Default: estimated from the
        target (:func:`estimate_size_range`).
    seed : int
        Seeds the phantoms and the training: the same target and seed give the same model.
    progress : bool
        Show progress bars (preparation, then training).
    phantom_options : dict, optional
        Further :func:`imaging.phantom.make_phantom` keywords for artefacts the estimate does not
        measure (``rings``, ``cupping``, ``kinds``, ``max_aspect``); they override the estimated
        ones where both are given.
    config : FeatureConfig
        Features of the model.
    **train_options
        Passed on to :func:`ml.classifier.train_classifier` (``hidden``, ``epochs``,
        ``per_class``).

    Returns
    -------
    VoxelClassifier
        With ``meta["provenance"]``: ``generator``, ``target`` (``source``, ``shape``,
        ``dtype``), ``characteristics``, ``size_range`` and ``size_source``, ``phantoms`` (the
        :func:`make_phantom` keywords and seed of each), ``seed``.

    Raises
    ------
    ModelError
        On a bad ``n_phantoms``, ``shape``, ``size_range`` or training option.
    SegmentationError
        When the target cannot be measured (constant, non-finite, too small, one phase only, or
        too few grains to estimate sizes).
    """
    from rich.progress import Progress

    if isinstance(n_phantoms, bool) or not isinstance(n_phantoms, (int, np.integer)) or n_phantoms < 1:
        raise ModelError(f"n_phantoms must be a positive integer; got {n_phantoms!r}")
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3 or min(shape) < 16:
        raise ModelError(f"phantom shape must be 3 axes of at least 16 voxels; got {shape}")
    for key in ("volumes", "annotations", "provenance"):
        if key in train_options:
            raise ModelError(f"{key!r} is set by train_matched_classifier and cannot be passed")
    phantom_options = dict(phantom_options or {})
    for key in ("shape", "seed", "grains", "size_range"):
        if key in phantom_options:
            raise ModelError(f"phantom_options must not set {key!r}; use the arguments of train_matched_classifier")
    data = np.asarray(getattr(target_volume, "data", target_volume))
    meta = getattr(target_volume, "meta", {}) or {}

    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("matching phantoms to the scan", total=2 + n_phantoms)
        chars = estimate_scan_characteristics(target_volume)
        bar.advance(task)
        if size_range is None:
            sizes = estimate_size_range(target_volume)
            size_range, size_source = sizes["size_range"], {"estimated": sizes}
            mean_voxels = sizes["mean_grain_voxels"]
        else:
            lo, hi = (float(v) for v in size_range)
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
                raise ModelError(f"size_range must be 0 < smallest thickness <= largest length; got {size_range!r}")
            size_range, size_source = (lo, hi), "given"
            mean_voxels = np.pi / 6.0 * (0.5 * (lo + hi)) ** 3 * 0.6  # a mid-sized, somewhat flat grain
        if size_range[1] > min(shape) / 1.5:
            raise ModelError(
                f"phantom shape {shape} is too small for grains up to {size_range[1]:g} voxels long; "
                f"use axes of at least {int(np.ceil(1.5 * size_range[1]))} voxels"
            )
        bar.advance(task)
        n_grains = int(
            np.clip(
                np.ceil(1.2 * chars.solid_fraction * np.prod(shape) / max(mean_voxels, 1.0)), 10, MAX_PHANTOM_GRAINS
            )
        )
        dtype = data.dtype if data.dtype in _PHANTOM_DTYPES else np.dtype(np.float32)
        options = {
            **chars.phantom_options(),
            "n_grains": n_grains,
            "size_range": tuple(size_range),
            "dtype": dtype,
            **phantom_options,
        }
        volumes, annotations, records = [], [], []
        for s in _phantom_seeds(seed, n_phantoms):
            ph = make_phantom(shape, seed=s, **options)
            volumes.append(ph.volume.data)
            annotations.append(boundary_annotations(ph.labels))
            records.append(
                {
                    "shape": list(shape),
                    "seed": s,
                    "n_grains_packed": len(ph.grains),
                    **{k: (str(v) if k == "dtype" else v) for k, v in options.items()},
                }
            )
            bar.advance(task)

    provenance = {
        "generator": "ml.train_matched.train_matched_classifier",
        "target": {"source": meta.get("source"), "shape": list(data.shape), "dtype": str(data.dtype)},
        "characteristics": chars.to_dict(),
        "size_range": list(size_range),
        "size_source": size_source,
        "phantoms": records,
        "seed": int(seed),
    }
    clf = train_classifier(
        volumes, annotations, config, seed=seed, progress=progress, provenance=provenance, **train_options
    )
    # Features are in voxels: the model fits scans of the target's voxel size.
    spacing = getattr(target_volume, "spacing", None)
    clf.meta["voxel_size"] = None if spacing is None else [float(v) for v in np.asarray(spacing)]
    return clf
