"""From a label volume to a particle library: one level-set shape per grain, with its scan pose.

Each grain is cropped with a margin, turned into a partial-volume mask, and handed to
:meth:`lsdem.LevelSet.from_mask` with the crop's physical origin, so the resulting shape's pose
maps its body frame to the scan's physical frame. Where the grain meets the pore space, the grey
values give the sub-voxel position of the boundary (the fraction of grain in a voxel is linear in
its grey value between the pore and grain levels); where two grains touch, the grey value carries
no such information and the label boundary is used.

Grains are built in worker processes (``forkserver``), which import the caller's main script again
as ``__mp_main__``: a script that calls :func:`extract_library` at its top level, outside an
``if __name__ == "__main__":`` guard, would run again in every worker. Such a call is recognised
and runs in the calling process, with a warning; a pool whose workers end abruptly all the same
(killed, out of memory) hands its remaining grains to the calling process too. Warnings raised in
a worker are raised again in the calling process, so that its filters and handlers see them.
"""

from __future__ import annotations

import ast
import multiprocessing
import os
import sys
import warnings
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np
import scipy.ndimage as ndi

import lsdem
import lsdem.shapes.levelset
from lsdem.errors import ShapeError

from .allocation import check_allocation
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


def grain_crop(box, shape) -> tuple:
    """The crop of a grain: its bounding box (slices) with :data:`CROP_MARGIN` voxels around it,
    clipped to a volume of `shape`."""
    return tuple(slice(max(s.start - CROP_MARGIN, 0), min(s.stop + CROP_MARGIN, int(n))) for s, n in zip(box, shape))


def grain_job(label, box, cut, crop, labels_crop, grey_crop, levels, origin, spacing) -> _GrainJob:
    """What the per-grain build (:func:`build_grain`) gets for one grain.

    Parameters
    ----------
    label : int
    box : tuple of 3 slices
        The grain's bounding box in the volume.
    cut : bool
        Whether the grain touches a face of the volume.
    crop : tuple of 3 slices
        :func:`grain_crop` of `box`.
    labels_crop, grey_crop : ndarray
        The labels and grey values (None without sub-voxel boundaries) in `crop`.
    levels : (float, float) or None
        Grain and pore grey levels (:func:`grey_levels`).
    origin, spacing : ndarray (3,)
        Physical position of voxel (0, 0, 0) and voxel size, (z, y, x).

    Returns
    -------
    _GrainJob
        The partial-volume mask padded to :data:`CROP_MARGIN` voxels on every side (a grain at the
        border is closed by the padding: its cut face becomes a surface) and its physical origin.
    """
    mask = _partial_volume_mask(labels_crop, grey_crop, label, levels)
    pad = [(CROP_MARGIN - (s.start - c.start), CROP_MARGIN - (c.stop - s.stop)) for s, c in zip(box, crop)]
    mask = np.pad(mask, pad)
    crop_origin = origin + (np.array([c.start for c in crop]) - np.array([p[0] for p in pad])) * spacing
    return _GrainJob(label, mask, crop_origin, cut)


def build_grain(job: _GrainJob, spacing_zyx, grid_spacing, n_nodes, node_spacing, seed):
    """One grain's shape from its :func:`grain_job`: ``(label, shape, None)``, or
    ``(label, None, reason)`` when it cannot be made."""
    return _build(job, spacing_zyx, grid_spacing, n_nodes, node_spacing, seed)


def _build(job: _GrainJob, spacing_zyx, grid_spacing, n_nodes, node_spacing, seed):
    try:
        ls = lsdem.LevelSet.from_mask(job.mask, spacing_zyx, job.origin_zyx, spacing=grid_spacing)
        shape = lsdem.Shape.from_level_set(ls, n_nodes, node_spacing=node_spacing, seed=seed, name=f"label {job.label}")
        return job.label, shape, None
    except ShapeError as exc:
        return job.label, None, str(exc)


def _build_in_worker(job: _GrainJob, *args):
    """:func:`_build` in a worker process, with the warnings it raised (to raise them again in
    the calling process: a worker's own warnings would go to its standard error unfiltered)."""
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        # a dependency's deprecations are for its own maintainers, as Python's default filters
        # have it outside __main__ (raised again here they would lose the module they came from)
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        result = _build(job, *args)
    return result, [(str(w.message), w.category, w.filename, w.lineno) for w in seen]


def _unguarded_script_line() -> int | None:
    """The line of the main script running now, if worker processes would run it again.

    Workers started by ``spawn`` or ``forkserver`` import the main script again as
    ``__mp_main__``, which runs every top-level statement outside an ``if __name__ ==
    "__main__":`` block. Returns the line number of the top-level statement of ``__main__`` that
    is executing now (the call that led here) when that statement lies outside such a block;
    None when it is guarded, when there is no main script (a notebook, ``python -c``, an
    interactive session) or when its source cannot be read.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or not path:
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_globals is vars(main) and frame.f_code.co_name == "<module>"):
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), filename=path)
    except (OSError, SyntaxError, ValueError):
        return None
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and node.lineno <= line <= (node.end_lineno or node.lineno):
            names = {n.id for n in ast.walk(node.test) if isinstance(n, ast.Name)}
            strings = {n.value for n in ast.walk(node.test) if isinstance(n, ast.Constant)}
            if "__name__" in names and "__main__" in strings:
                return None
    return line


#: Bytes per node of a grain's grid while its level set is built (float64 node positions and
#: distances); the library keeps 4 (float32 distances).
GRID_WORK_BYTES = 32


def check_grid_memory(
    volume, boxes, grid_spacing=None, *, limit: float | None = None, grain: str = "the largest grain"
) -> None:
    """Refuse level-set grids that would not fit in memory, before any is built.

    Parameters
    ----------
    volume : imaging.Volume
        The scan (its spacing, source and where the spacing came from).
    boxes : list of tuple of 3 slices
        Bounding boxes (z, y, x voxel indices) of the grains.
    grid_spacing : float, optional
        Grid spacing of the shapes; default the smallest voxel edge (as :func:`extract_library`).
    limit : float, optional
        Largest bytes accepted; default the machine's physical memory.
    grain : str
        The grain of the largest box, as the message names it.

    Raises
    ------
    ShapeError
        When the largest grain's grid while it is built (:data:`GRID_WORK_BYTES` per node) or
        all grids of the library (float32) would need more: the message gives the bytes, the
        grid spacing and the voxel size at fault.
    """
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    h = float(spacing.min()) if grid_spacing is None else float(grid_spacing)
    if not boxes:
        return
    lengths = np.array([[s.stop - s.start + 2 * CROP_MARGIN for s in box] for box in boxes], dtype=np.float64)
    nodes = np.ceil(lengths * spacing / h) + 1 + 2 * lsdem.shapes.levelset.DEFAULT_PADDING
    per_grain = np.prod(nodes, axis=1)
    big = int(np.argmax(per_grain))
    source = volume.meta.get("source")
    read = f" ({volume.meta.get('spacing_source', 'given')}{f', {source}' if source else ''})"
    voxel = f"voxel size (z, y, x) {spacing.tolist()} m{read}"
    if grid_spacing is None:
        cause = f"the grid spacing is the smallest voxel edge of the {voxel}: check the voxel size"
    else:
        cause = (
            f"grid_spacing {h:g} m is {float(spacing.max()) / h:.3g} times finer than the coarsest voxel edge of the "
            f"{voxel}: choose a coarser grid spacing or check the voxel size"
        )
    dims = tuple(int(n) for n in nodes[big][::-1])
    check_allocation(
        float(per_grain[big]) * GRID_WORK_BYTES,
        f"the level-set grid of {grain} ({dims} nodes (x, y, z) at grid spacing {h:g} m)",
        cause,
        limit=limit,
    )
    check_allocation(
        float(per_grain.sum()) * 4.0,
        f"the level-set grids of {len(boxes)} grains ({float(per_grain.sum()):.3g} nodes at grid spacing {h:g} m)",
        cause,
        limit=limit,
    )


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
        Processes to use; default the number of cores. 1 for fewer than 8 grains, and (with a
        warning) for a call at the top level of a script outside an ``if __name__ ==
        "__main__":`` block, which the workers would run again (see the module notes).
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

    Raises
    ------
    ShapeError
        Also before any grain is built, when the grids would not fit in memory at this grid
        spacing and voxel size (:func:`check_grid_memory`).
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
    check_grid_memory(volume, [box for _, box, _ in grains], grid_spacing)

    def jobs():
        """The grains' crops, made one at a time as the workers need them (bounded memory)."""
        for label, box, cut in grains:
            crop = grain_crop(box, labels.shape)
            yield grain_job(
                label, box, cut, crop, labels[crop], data[crop] if levels else None, levels, origin, spacing
            )

    workers = (os.cpu_count() or 1) if workers is None else max(int(workers), 1)
    if len(grains) < 8:
        workers = 1
    if workers > 1:
        line = _unguarded_script_line()
        if line is not None:
            warnings.warn(
                f"extract_library: called at line {line} of {sys.modules['__main__'].__file__} outside an "
                f'`if __name__ == "__main__":` block, which every worker process would run again; extracting '
                f"in this process only (put the script's code under that block to use {workers} processes)",
                RuntimeWarning,
                stacklevel=2,
            )
            workers = 1
    results = _run(jobs(), len(grains), workers, progress, spacing, grid_spacing, n_nodes, node_spacing, seed)

    source = {"source": str(volume.meta.get("source", "")), "units": volume.meta.get("units", "m")}
    return assemble_library(results, grains, counts, skipped, source, spacing, origin, levels)


def assemble_library(results, grains, counts, skipped, source, spacing, origin, levels):
    """The :class:`lsdem.ParticleLibrary` of the built grains (in-memory and chunked paths).

    Parameters
    ----------
    results : iterable of (label, Shape or None, error str or None)
        One per grain, in grain order.
    grains : list of (label, box, cut_by_border)
    counts : ndarray
        Voxels per label.
    skipped : list of (label, reason)
        Grains left out before building; those that failed to build are appended.
    source : dict
        ``source`` and ``units`` of the scan, for the provenance.
    spacing, origin : ndarray, shape (3,)
        Voxel size and origin, (z, y, x).
    levels : sequence or None
        Grey levels of the pore and grain phases used for partial volumes.
    """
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
        "source": source["source"],
        "voxel_size_zyx": spacing.tolist(),
        "units": source["units"],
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
    from rich.console import Console
    from rich.progress import Progress

    def collect(future):
        result, seen = future.result()
        for message, category, filename, lineno in seen:
            warnings.warn_explicit(message, category, filename, lineno)
        return result

    def items():
        jobs_left = iter(jobs)
        in_flight = deque()  # (job, future), in job order
        if workers > 1:
            if getattr(multiprocessing.current_process(), "_inheriting", False):
                # a worker importing the caller's main script again reached an unguarded call:
                # it can start no process; end it quietly (its pool hands the grains back)
                raise SystemExit("extract_library: called while a worker process imported the main script")
            try:
                # forkserver: the workers do not inherit (and hold on to) the caller's scan and labels
                context = multiprocessing.get_context("forkserver")
                with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                    for job in jobs_left:
                        in_flight.append((job, None))  # first: a broken pool refuses the submission
                        in_flight[-1] = (job, pool.submit(_build_in_worker, job, *args))
                        if len(in_flight) >= 4 * workers:
                            yield collect(in_flight[0][1])
                            in_flight.popleft()
                    while in_flight:
                        yield collect(in_flight[0][1])
                        in_flight.popleft()
            except BrokenProcessPool:
                warnings.warn(
                    "extract_library: a worker process ended abruptly (killed, out of memory, or a main script "
                    'without an `if __name__ == "__main__":` block); extracting the remaining grains in this process',
                    RuntimeWarning,
                    stacklevel=4,
                )
        for job, _ in in_flight:
            yield _build(job, *args)
        for job in jobs_left:
            yield _build(job, *args)

    out = []
    # on standard error, so that standard output holds only what the caller prints
    with Progress(console=Console(stderr=True), disable=not progress, transient=True) as bar:
        task = bar.add_task("extracting grains", total=n_jobs)
        for result in items():
            out.append(result)
            bar.advance(task)
    return out
