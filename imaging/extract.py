"""From a label volume to a particle library: one level-set shape per grain, with its scan pose.

Each grain is cropped with a margin, turned into a partial-volume mask, and handed to
:meth:`lsdem.LevelSet.from_mask` with the crop's physical origin, so the resulting shape's pose
maps its body frame to the scan's physical frame. Where the grain meets the pore space, the grey
values give the sub-voxel position of the boundary (the fraction of grain in a voxel is linear in
its grey value between the pore and grain levels); where two grains touch, the grey value carries
no such information and the label boundary is used.
"""

from __future__ import annotations

import multiprocessing
import os
import warnings
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi

import lsdem
from lsdem.errors import ShapeError

from .errors import ScanFormatError

#: Voxels of background kept around each grain's bounding box.
CROP_MARGIN = 3


@dataclass(frozen=True)
class _GrainJob:
    label: int
    mask: np.ndarray  # partial-volume fractions, (z, y, x) crop
    origin_zyx: np.ndarray  # physical position of the crop's voxel [0, 0, 0]
    cut: bool


def grey_levels(data: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    """Median grey value of grain interiors and of the pore space (both eroded by one voxel so
    that boundary voxels with partial volume do not bias them)."""
    solid = labels > 0
    inner = ndi.binary_erosion(solid, iterations=1)
    outer = ndi.binary_erosion(~solid, iterations=1)
    if not inner.any() or not outer.any():
        raise ShapeError("cannot estimate grain and pore grey levels: one phase is missing")
    return float(np.median(data[inner])), float(np.median(data[outer]))


def _partial_volume_mask(labels_crop, grey_crop, label, levels):
    own = labels_crop == label
    if grey_crop is None:
        return own.astype(np.float32)
    grain_level, pore_level = levels
    fraction = np.clip((grey_crop.astype(np.float64) - pore_level) / (grain_level - pore_level), 0.0, 1.0)
    # sub-voxel information only on the grain/pore interface: voxels of this grain touching the pore
    # space, and pore voxels touching this grain
    pore = labels_crop == 0
    grown = ndi.binary_dilation(own)
    interface_in = own & ndi.binary_dilation(pore)
    interface_out = pore & grown
    mask = own.astype(np.float64)
    mask[interface_in] = np.maximum(fraction[interface_in], 0.5)
    mask[interface_out] = np.minimum(fraction[interface_out], 0.5)
    return mask.astype(np.float32)


def _build(job: _GrainJob, spacing_zyx, grid_spacing, n_nodes, node_spacing, seed):
    try:
        ls = lsdem.LevelSet.from_mask(job.mask, spacing_zyx, job.origin_zyx, spacing=grid_spacing)
        shape = lsdem.Shape.from_level_set(ls, n_nodes, node_spacing=node_spacing, seed=seed, name=f"label {job.label}")
        return job.label, shape, None
    except ShapeError as exc:
        return job.label, None, str(exc)


def extract_library(
    volume,
    labels: np.ndarray,
    *,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    node_spacing: float | None = None,
    use_grey: bool = True,
    min_voxels: int = 27,
    exclude_cut: bool = False,
    workers: int | None = None,
    seed: int = 0,
    progress: bool = False,
):
    """Turn every labelled grain into a level-set shape.

    Parameters
    ----------
    volume : imaging.Volume
        The scan the labels belong to (grey values, spacing, origin, source file).
    labels : ndarray, shape (nz, ny, nx), integer
        Grain labels, 0 = background. Ids need not be contiguous.
    grid_spacing : float, optional
        Spacing of the shapes' grids; default the smallest voxel size.
    n_nodes, node_spacing : optional
        Surface nodes per grain (see :meth:`lsdem.Shape.from_level_set`).
    use_grey : bool
        Place grain/pore boundaries with sub-voxel accuracy from the grey values.
    min_voxels : int
        Grains with fewer voxels are skipped (listed in ``provenance["skipped"]``).
    exclude_cut : bool
        Leave out grains cut by the volume border (they are kept and flagged by default).
    workers : int, optional
        Processes to use; default the number of cores, 1 for fewer than 8 grains.
    seed : int
        Seed of the node sampling.
    progress : bool
        Show a progress bar.

    Returns
    -------
    lsdem.ParticleLibrary
        Shapes with poses in the scan's physical frame (x, y, z); columns ``label_id``,
        ``voxel_count`` and ``cut_by_border``; provenance with the scan file, voxel size and the
        grains skipped and why.
    """
    labels = np.asarray(labels)
    data = np.asarray(volume.data)
    if labels.shape != data.shape:
        raise ScanFormatError(f"labels of shape {labels.shape} do not match the scan of shape {data.shape}")
    if not np.issubdtype(labels.dtype, np.integer):
        raise ScanFormatError(f"labels must be integers; got dtype {labels.dtype}")
    if labels.min() < 0:
        raise ScanFormatError("labels must be non-negative (0 = background)")
    if not labels.any():
        raise ShapeError("the label volume holds no grain")
    levels = grey_levels(data, labels) if use_grey else None
    if levels is not None and not levels[0] > levels[1]:
        warnings.warn("grains are not brighter than the pore space; sub-voxel boundaries disabled", stacklevel=2)
        levels = None
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    origin = np.asarray(volume.origin, dtype=np.float64)

    grains, skipped = [], []
    counts = np.bincount(labels.ravel())
    for index, box in enumerate(ndi.find_objects(labels)):
        label = index + 1
        if box is None:
            continue
        if counts[label] < min_voxels:
            skipped.append((label, f"{counts[label]} voxels < min_voxels {min_voxels}"))
            continue
        cut = any(s.start == 0 or s.stop == n for s, n in zip(box, labels.shape))
        if cut and exclude_cut:
            skipped.append((label, "cut by the volume border"))
            continue
        grains.append((label, box, cut))
    if not grains:
        raise ShapeError(f"no grain has at least {min_voxels} voxels")

    def jobs():
        """The grains' crops, made one at a time as the workers need them (bounded memory)."""
        for label, box, cut in grains:
            lo = [max(s.start - CROP_MARGIN, 0) for s in box]
            hi = [min(s.stop + CROP_MARGIN, n) for s, n in zip(box, labels.shape)]
            sl = tuple(slice(a, b) for a, b in zip(lo, hi))
            mask = _partial_volume_mask(labels[sl], data[sl] if levels else None, label, levels)
            # a grain at the border is closed by the padding: its cut face becomes a surface
            pad = [(CROP_MARGIN - (s.start - a), CROP_MARGIN - (b - s.stop)) for s, a, b in zip(box, lo, hi)]
            mask = np.pad(mask, pad)
            crop_origin = origin + (np.array(lo) - np.array([p[0] for p in pad])) * spacing
            yield _GrainJob(label, mask, crop_origin, cut)

    workers = (os.cpu_count() or 1) if workers is None else max(int(workers), 1)
    if len(grains) < 8:
        workers = 1
    results = _run(jobs(), len(grains), workers, progress, spacing, grid_spacing, n_nodes, node_spacing, seed)

    shapes, columns = [], {"label_id": [], "voxel_count": [], "cut_by_border": []}
    cut_of = {label: cut for label, _, cut in grains}
    for label, shape, error in results:
        if shape is None:
            skipped.append((label, error))
            continue
        shapes.append(shape)
        columns["label_id"].append(label)
        columns["voxel_count"].append(int(counts[label]))
        columns["cut_by_border"].append(cut_of[label])
    if not shapes:
        raise ShapeError(f"no grain could be turned into a shape; first reason: {skipped[0][1]}")
    provenance = {
        "source": str(volume.meta.get("source", "")),
        "voxel_size_zyx": spacing.tolist(),
        "units": volume.meta.get("units", "m"),
        "origin_zyx": origin.tolist(),
        "grey_levels": list(levels) if levels else None,
        "n_labels": int(np.count_nonzero(counts[1:])),
        "skipped": [[int(lab), reason] for lab, reason in skipped],
        "pose_frame": "scan, physical (x, y, z)",
    }
    return lsdem.ParticleLibrary(tuple(shapes), provenance, {k: np.asarray(v) for k, v in columns.items()})


def _run(jobs, n_jobs, workers, progress, *args):
    """``_build`` of every job, in job order; at most a few jobs per worker in flight, so the
    crops never pile up in memory (``Executor.map`` would make and queue them all at once)."""
    from rich.progress import Progress

    def items():
        if workers == 1:
            for job in jobs:
                yield _build(job, *args)
            return
        in_flight = deque()
        # forkserver: the workers do not inherit (and hold on to) the caller's scan and labels
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("forkserver")) as pool:
            for job in jobs:
                in_flight.append(pool.submit(_build, job, *args))
                if len(in_flight) >= 4 * workers:
                    yield in_flight.popleft().result()
            while in_flight:
                yield in_flight.popleft().result()

    out = []
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("extracting grains", total=n_jobs)
        for result in items():
            out.append(result)
            bar.advance(task)
    return out
