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

Resume: with a *partial* folder (``<output>.partial`` when the library is written to `output`),
every grain's task keeps its result in ``<partial>/<key>/<label>.pkl``, written atomically
(:func:`lsdem.atomic.atomic_path`), so that a file means the grain is built. The key is a digest
of the two stores (their paths and the times their metadata were written) and of the options a
grain depends on; a run finds the grains of its key done before and builds only the others, and
drops the results of other keys. The first pass (counts, boxes, grey levels) is recomputed. The
folder is removed once the library is written (atomically) to `output`.
"""

from __future__ import annotations

import hashlib
import pickle
import shutil
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi

from lsdem.atomic import atomic_path, write_bytes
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


def _grain_task(labels, grey, label, box, cut, shape, levels, origin, spacing, build_args, keep=None):
    """One grain: its crop read from the stores, its mask and crop origin as
    :func:`imaging.extract_library` makes them, then the per-grain build; its result saved
    atomically at `keep` (a path) when given."""
    crop = grain_crop(box, shape)
    labels_crop = np.asarray(_open_zarr(labels)[crop])
    grey_crop = np.asarray(_open_zarr(grey)[crop]) if levels else None
    job = grain_job(label, box, cut, crop, labels_crop, grey_crop, levels, origin, spacing)
    result = build_grain(job, spacing, *build_args)  # nodes seeded per grain, threads or not (surface_nodes)
    if keep is not None:
        with atomic_path(keep) as tmp:
            write_bytes(tmp, pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
    return result


def _store_identity(store) -> str:
    """A chunked store's path and the time its metadata (its ``complete`` mark last) was written."""
    path = Path(store).resolve()
    return f"{path} {(path / 'zarr.json').stat().st_mtime_ns}"


def _partial_folder(partial, key) -> Path:
    """``<partial>/<key>``, made, with the results of other keys removed (stale: other stores or
    options)."""
    partial = Path(partial)
    partial.mkdir(parents=True, exist_ok=True)
    for other in partial.iterdir():
        if other.name != key and other.is_dir():
            shutil.rmtree(other, ignore_errors=True)
    folder = partial / key
    folder.mkdir(exist_ok=True)
    return folder


def _kept(path):
    """The result a task saved at `path`, or None (none saved; unreadable: built again)."""
    try:
        with open(path, "rb") as fh:
            result = pickle.load(fh)
    except FileNotFoundError:
        return None
    except Exception:  # a result of another version of the code: built again
        return None
    return result if isinstance(result, tuple) and len(result) == 3 else None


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
    output=None,
    partial=None,
    resolution=None,
    on_grains=None,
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
    output : str or Path, optional
        Particle-library file (.h5) to write the library to (atomically); its partial folder
        defaults to ``<output>.partial`` and is removed once the library is written.
    partial : str or Path, optional
        Folder of the per-grain results of an interrupted run (see the module notes): the grains
        found there (for the same stores and options) are not built again. Kept when there is
        no `output` (the caller removes it).
    resolution : callable, optional
        ``resolution(counts) -> (grid_spacing, n_nodes)``, called with the voxel count of every
        label (int64, index = label) after the first pass; its values replace `grid_spacing`
        and `n_nodes` (a choice that depends on the grain sizes, made without a pass of its own).
    on_grains : callable, optional
        ``on_grains(n_kept, n_grains)`` before the grains are built: how many were found built.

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
    lsdem.errors.OutputError
        When `output` cannot be written (checked before any work).
    imaging.chunked.WorkerLostError
        As :func:`imaging.chunked_segment.segment_chunked`; the grains built are kept in `partial`.
    """
    if output is not None:
        from lsdem.shapes.library_io import check_library_path

        output = Path(output)
        check_library_path(output)
        if partial is None:
            partial = output.with_name(output.name + ".partial")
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
        if resolution is not None:
            grid_spacing, n_nodes = resolution(counts)
        build_args = (grid_spacing, n_nodes, node_spacing, seed)
        results, keep = {}, {}
        if partial is not None:
            # the levels and boxes follow from the stores; the rest of what a grain depends on is here
            identity = (
                1,
                _store_identity(scan),
                _store_identity(labels),
                use_grey,
                min_voxels,
                exclude_cut,
                build_args,
            )
            key = hashlib.blake2b(repr(identity).encode(), digest_size=8).hexdigest()
            folder = _partial_folder(partial, key)
            for label, _, _ in grains:
                keep[label] = str(folder / f"{label}.pkl")
                kept = _kept(keep[label])
                if kept is not None and kept[0] == label:
                    results[label] = kept
        todo = [g for g in grains if g[0] not in results]
        if on_grains is not None:
            on_grains(len(grains) - len(todo), len(grains))
        data = (str(labels), str(scan))
        built = run(
            [
                _task(_grain_task)(*data, label, box, cut, shape, levels, origin, spacing, build_args, keep.get(label))
                for label, box, cut in todo
            ]
        )
        results.update(zip((g[0] for g in todo), built))

    source = {"source": str(grey_attrs["provenance"].get("source", "")), "units": grey_attrs.get("units", "m")}
    library = assemble_library(
        [results[label] for label, _, _ in grains], grains, counts, skipped, source, spacing, origin, levels
    )
    if output is not None:
        library.save(output)  # atomically: the partial results go only once the library is there
        shutil.rmtree(partial, ignore_errors=True)
    return library
