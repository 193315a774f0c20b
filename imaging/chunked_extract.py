"""A particle library from a chunked label store, one grain per task, each reading its own crop.

:func:`extract_library_chunked` does what :func:`imaging.extract_library` does, without holding the
scan or the labels in memory:

1. one pass over the chunks (one voxel of halo, for the erosions) sums the voxel count and the
   bounding box of every label, and the grey-value histograms of the eroded grain interiors and
   pore space, from which the two medians of :func:`imaging.extract.grey_levels` follow exactly
   (integer scans of up to 16 bits: one pass; other scans: two more passes narrow a histogram to
   the values of the median ranks);
2. every grain is a task that reads its crop (:func:`imaging.extract.grain_crop`)
   of the labels and the grey values from the stores, builds its partial-volume mask as
   ``extract_library`` does and hands it to the same per-grain function
   (:func:`imaging.extract.grain_job`, :func:`imaging.extract.build_grain`: level set, shape, nodes), on dask's threads or a
   ``dask.distributed`` cluster.

The library equals the in-memory one (same grains, order, columns and provenance; shapes to
round-off). Memory per task: one chunk plus halo in the first pass, one grain's crop in the second.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import ndimage as ndi

from lsdem.errors import ShapeError

from .chunked import BlockGrid, _open_zarr, compute, scheduler, store_attrs
from .errors import ScanFormatError
from .extract import assemble_library, build_grain, grain_crop, grain_job

__all__ = ["extract_library_chunked"]

#: Bins of the histogram that narrows the grey-value medians of non-integer scans.
_BINS = 4096


def _task(func):
    import dask

    return dask.delayed(func, pure=False)


def _classes(labels_box, inner):
    """Labels of the chunk, and its eroded grain interior and pore space (as
    ``extract.grey_levels`` erodes them in the whole volume)."""
    solid = labels_box > 0
    interior = ndi.binary_erosion(solid, iterations=1)[inner]
    pore = ndi.binary_erosion(~solid, iterations=1)[inner]
    return labels_box[inner], interior, pore


def _table_task(labels, grey, grid, index, histogram):
    """Counts and boxes of the chunk's labels; the grey values of its two eroded phases as
    histograms (integer scans) or their extremes."""
    box = grid.box(index, 1)
    lab, interior, pore = _classes(np.asarray(_open_zarr(labels)[box.outer]), box.inner)
    ids, local, counts = np.unique(lab, return_inverse=True, return_counts=True)
    local = local.reshape(lab.shape)
    if ids[0] != 0:
        local = local + 1
    else:
        ids, counts = ids[1:], counts[1:]
    start = np.array([s.start for s in box.chunk], dtype=np.int64)
    objects = ndi.find_objects(local)
    lo = np.array([[s.start for s in o] for o in objects], dtype=np.int64).reshape(-1, 3) + start
    hi = np.array([[s.stop for s in o] for o in objects], dtype=np.int64).reshape(-1, 3) + start
    out = {"ids": ids.astype(np.int64), "counts": counts, "lo": lo, "hi": hi}
    if grey is not None:
        data = np.asarray(_open_zarr(grey)[box.chunk])
        phases = (data[interior], data[pore])
        if histogram is not None:
            offset, size = histogram
            out["hist"] = [np.bincount(v.astype(np.int64) - offset, minlength=size) for v in phases]
        else:
            out["range"] = [(v.min(), v.max()) if v.size else None for v in phases]
    return out


def _narrow_task(labels, grey, grid, index, edges, keep):
    """Histograms of the two phases' grey values over `edges`; with `keep` (per phase, the
    [lo, hi] value range of the median's bins) the values in that range instead."""
    box = grid.box(index, 1)
    _, interior, pore = _classes(np.asarray(_open_zarr(labels)[box.outer]), box.inner)
    data = np.asarray(_open_zarr(grey)[box.chunk])
    out = []
    for v, e, k in zip((data[interior], data[pore]), edges, keep):
        if k is None:
            out.append(np.histogram(v, bins=e)[0])
        else:
            out.append(v[(v >= k[0]) & (v <= k[1])])
    return out


def _ranks(n):
    """Ranks (0-based) of the middle value(s) of n sorted values, as np.median takes them."""
    return (n // 2,) if n % 2 else (n // 2 - 1, n // 2)


def _median_from(values_at_ranks, dtype):
    """np.median of values given as the sorted middle value(s), in the scan's dtype."""
    return float(np.median(np.asarray(values_at_ranks, dtype=dtype)))


def _grey_levels(tables, labels, grey, grid, blocks, dtype, histogram, run):
    """:func:`imaging.extract.grey_levels` from the chunk tables (exact)."""
    if histogram is not None:
        levels = []
        for phase in range(2):
            hist = np.sum([t["hist"][phase] for t in tables], axis=0)
            n = int(hist.sum())
            if n == 0:
                raise ShapeError("cannot estimate grain and pore grey levels: one phase is missing")
            cum = np.cumsum(hist)
            values = [int(np.searchsorted(cum, r, side="right")) + histogram[0] for r in _ranks(n)]
            levels.append(_median_from(values, dtype))
        return levels[0], levels[1]
    ranges = []
    for phase in range(2):
        rs = [t["range"][phase] for t in tables if t["range"][phase] is not None]
        if not rs:
            raise ShapeError("cannot estimate grain and pore grey levels: one phase is missing")
        ranges.append((min(r[0] for r in rs), max(r[1] for r in rs)))
    edges = [np.linspace(float(lo), float(hi), _BINS + 1) for lo, hi in ranges]
    hists = run([_task(_narrow_task)(labels, grey, grid, b, edges, (None, None)) for b in blocks])
    keep, below = [], []
    for phase in range(2):
        hist = np.sum([h[phase] for h in hists], axis=0)
        cum = np.cumsum(hist)
        bins = [int(np.searchsorted(cum, r, side="right")) for r in _ranks(int(hist.sum()))]
        lo_bin, hi_bin = min(bins), max(bins)
        keep.append((edges[phase][lo_bin], edges[phase][hi_bin + 1]))
        below.append(int(cum[lo_bin - 1]) if lo_bin > 0 else 0)
    parts = run([_task(_narrow_task)(labels, grey, grid, b, edges, keep) for b in blocks])
    levels = []
    for phase in range(2):
        # the values of the median's bins (and those equal to the last bin's upper edge, which sort
        # after them), above the `below` values of the lower bins
        values = np.sort(np.concatenate([p[phase] for p in parts]))
        n = int(np.sum([h[phase] for h in hists]))
        levels.append(_median_from([values[r - below[phase]] for r in _ranks(n)], dtype))
    return levels[0], levels[1]


def _grain_task(labels, grey, label, box, cut, shape, levels, origin, spacing, build_args):
    """One grain: its crop read from the stores, its mask and crop origin as
    :func:`imaging.extract_library` makes them, then the per-grain build."""
    crop = grain_crop(box, shape)
    labels_crop = np.asarray(_open_zarr(labels)[crop])
    grey_crop = np.asarray(_open_zarr(grey)[crop]) if levels else None
    return build_grain(
        grain_job(label, box, cut, crop, labels_crop, grey_crop, levels, origin, spacing), spacing, *build_args
    )


def extract_library_chunked(
    scan,
    labels,
    *,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    node_spacing: float | None = None,
    use_grey: bool = True,
    min_voxels: int = 27,
    exclude_cut: bool = False,
    seed: int = 0,
    client=None,
    n_workers: int | None = None,
):
    """Turn every grain of a chunked label store into a level-set shape.

    Parameters
    ----------
    scan : str or Path
        Chunked grey store of the scan (:func:`imaging.chunked.to_zarr`); its spacing, origin
        and source are the library's.
    labels : str or Path
        Chunked label store of the same shape (e.g. :func:`imaging.chunked_segment.segment_chunked`).
    grid_spacing, n_nodes, node_spacing, use_grey, min_voxels, exclude_cut, seed
        As :func:`imaging.extract_library`.
    client, n_workers
        Where the tasks run, as :func:`imaging.chunked_segment.segment_chunked`.

    Returns
    -------
    lsdem.ParticleLibrary
        As :func:`imaging.extract_library` gives for the same scan and labels.

    Raises
    ------
    ScanFormatError
        When a store is missing, incomplete, or the two shapes differ, or the labels are not
        non-negative integers.
    lsdem.errors.ShapeError
        When no grain has `min_voxels` voxels or none can be turned into a shape.
    """
    grey_attrs, label_attrs = store_attrs(scan), store_attrs(labels)
    shape = grey_attrs["shape"]
    if label_attrs["shape"] != shape:
        raise ScanFormatError(f"labels of shape {label_attrs['shape']} do not match the scan of shape {shape}")
    kind = np.dtype(label_attrs["dtype"])
    if kind.kind not in "ui":
        raise ScanFormatError(f"labels must be integers; got dtype {kind}")
    dtype = np.dtype(grey_attrs["dtype"])
    spacing = np.asarray(grey_attrs["spacing"], dtype=np.float64)
    origin = np.asarray(grey_attrs["origin"], dtype=np.float64)
    grid = BlockGrid(shape, label_attrs["chunks"])
    blocks = list(grid.indices())
    histogram = None
    if dtype.kind in "ui" and dtype.itemsize <= 2:
        info = np.iinfo(dtype)
        histogram = (int(info.min), int(info.max) - int(info.min) + 1)
    with scheduler(client, n_workers=n_workers) as c:

        def run(tasks):
            return compute(tasks, c, n_workers=n_workers)

        tables = run(
            [_task(_table_task)(str(labels), str(scan) if use_grey else None, grid, b, histogram) for b in blocks]
        )
        ids = np.concatenate([t["ids"] for t in tables])
        if ids.size and ids.min() < 0:
            raise ScanFormatError("labels must be non-negative (0 = background)")
        if ids.size == 0:
            raise ShapeError("the label volume holds no grain")
        top = int(ids.max())
        counts = np.zeros(top + 1, dtype=np.int64)
        lo = np.full((top + 1, 3), np.iinfo(np.int64).max, dtype=np.int64)
        hi = np.full((top + 1, 3), -1, dtype=np.int64)
        for t in tables:
            np.add.at(counts, t["ids"], t["counts"])
            np.minimum.at(lo, t["ids"], t["lo"])
            np.maximum.at(hi, t["ids"], t["hi"])
        levels = _grey_levels(tables, str(labels), str(scan), grid, blocks, dtype, histogram, run) if use_grey else None
        del tables
        if levels is not None and not levels[0] > levels[1]:
            warnings.warn("grains are not brighter than the pore space; sub-voxel boundaries disabled", stacklevel=2)
            levels = None

        grains, skipped = [], []
        for label in np.flatnonzero(counts[1:]) + 1:
            label = int(label)
            box = tuple(slice(int(lo[label, k]), int(hi[label, k])) for k in range(3))
            if counts[label] < min_voxels:
                skipped.append((label, f"{counts[label]} voxels < min_voxels {min_voxels}"))
                continue
            cut = any(s.start == 0 or s.stop == n for s, n in zip(box, shape))
            if cut and exclude_cut:
                skipped.append((label, "cut by the volume border"))
                continue
            grains.append((label, box, cut))
        if not grains:
            raise ShapeError(f"no grain has at least {min_voxels} voxels")
        build_args = (grid_spacing, n_nodes, node_spacing, seed)
        results = run(
            [
                _task(_grain_task)(str(labels), str(scan), label, box, cut, shape, levels, origin, spacing, build_args)
                for label, box, cut in grains
            ]
        )

    source = {"source": str(grey_attrs["provenance"].get("source", "")), "units": grey_attrs.get("units", "m")}
    return assemble_library(results, grains, counts, skipped, source, spacing, origin, levels)
