"""``lsdem segment --chunked``, ``lsdem extract`` of zarr stores and ``lsdem pipeline --chunked``:
the block-wise path of :mod:`imaging.chunked_segment` and :mod:`imaging.chunked_extract` on files,
with the console's progress, the choices of the in-memory stages (voxel size, grid spacing, surface
nodes) and one-line errors.

dask and zarr are imported by the functions that use them.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .console import Reporter
from .errors import PipelineError

#: The steps of :func:`imaging.chunked_segment.segment_chunked`, in order.
STEPS = ("prepare", "threshold", "distance", "markers", "watershed", "repairs", "finish")
#: The step a classifier adds (before "threshold", which it replaces where it is confident).
CLASSIFY_STEP = "classify"


def is_store(path) -> bool:
    """Whether `path` is a zarr store (a folder with ``zarr.json``)."""
    path = Path(path)
    return path.is_dir() and (path / "zarr.json").exists()


def scan_store_for(scan: Path, output: Path) -> Path:
    """The store a scan file is written to for ``--chunked``: ``<scan name>.zarr`` beside the
    output (``<scan name>.scan.zarr`` where that would be the output itself)."""
    name = Path(scan).name.split(".")[0] or "scan"
    store = Path(output).parent / f"{name}.zarr"
    return store if store.resolve() != Path(output).resolve() else store.with_name(f"{name}.scan.zarr")


def _written_from(store: Path, scan: Path, spacing) -> bool:
    """Whether `store` is a complete store written from the file `scan` as it is now, with the
    voxel size `spacing`."""
    from imaging.chunked import store_attrs
    from imaging.errors import ScanFormatError

    try:
        attrs = store_attrs(store)
    except ScanFormatError:
        return False
    provenance, stat = attrs["provenance"], Path(scan).stat()
    return (
        provenance.get("source_path") == str(Path(scan).resolve())
        and provenance.get("source_size") == stat.st_size
        and provenance.get("source_mtime_ns") == stat.st_mtime_ns
        and np.array_equal(attrs["spacing"], np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)))
    )


def scan_header(scan, voxel_size: float | None = None):
    """The scan of a block-wise stage as a :class:`imaging.Volume` for its geometry and checks,
    and where its voxel size came from, without reading its voxels.

    A scan file is read as :func:`pipelines.scan.load_scan` reads it (memory-mapped where the
    format allows; the voxel size the in-memory stages would take); a chunked store gives a
    volume of its shape, dtype and geometry whose data are one value repeated (no memory).

    Returns
    -------
    volume : imaging.Volume
    note : str

    Raises
    ------
    PipelineError
        A store given with `voxel_size`, a scan that does not exist.
    """
    import imaging
    from imaging.chunked import store_attrs

    from .scan import load_scan

    scan = Path(scan)
    if is_store(scan):
        if voxel_size is not None:
            raise PipelineError(f"{scan}: a chunked store keeps its own voxel size; --voxel-size is for scan files")
        attrs = store_attrs(scan)
        data = np.broadcast_to(np.zeros((), dtype=attrs["dtype"]), attrs["shape"])
        meta = {"source": str(scan), "units": attrs["units"], "spacing_source": "chunked store"}
        volume = imaging.Volume(data, spacing=attrs["spacing"], origin=attrs["origin"], meta=meta)
        return volume, f"voxel size {attrs['spacing'] * 1e6} um kept by the chunked store"
    if not scan.exists():
        raise PipelineError(f"{scan}: no such scan file or folder")
    return load_scan(scan, voxel_size)


def chunked_scan(scan, output, volume, *, chunks: int = 128, reporter: Reporter | None = None) -> Path:
    """The chunked grey store of a scan for the block-wise stages.

    Parameters
    ----------
    scan : str or Path
        A chunked grey store (used as it is), or a scan file, which is written to the store
        :func:`scan_store_for` names (reused when it was written from the same file, unchanged
        since, with the same voxel size).
    output : str or Path
        The label store of the stage (the scan's store is written beside it).
    volume : imaging.Volume
        The scan, from :func:`scan_header`.
    chunks : int
        Block edge of a store written from a scan file.
    reporter : Reporter, optional

    Returns
    -------
    Path
        The store.
    """
    from imaging.chunked import to_zarr

    reporter = reporter or Reporter(quiet=True)
    scan = Path(scan)
    if is_store(scan):
        return scan
    store = scan_store_for(scan, output)
    if _written_from(store, scan, volume.spacing):
        reporter.choice("chunked scan", store, f"written from {scan} before, unchanged since")
        return store
    with reporter.progress(f"writing {scan} to {store}"):
        stat = scan.stat()
        provenance = {
            "source_path": str(scan.resolve()),
            "source_size": stat.st_size,
            "source_mtime_ns": stat.st_mtime_ns,
        }
        to_zarr(volume, store, chunks=chunks, provenance=provenance)
    reporter.choice("chunked scan", store, f"{scan} in blocks of {chunks}^3 voxels")
    return store


def check_scheduler(address: str | None) -> None:
    """Refuse an address of a scheduler that does not answer, in one line naming it (before any
    work)."""
    if address is None or address == "local":
        return
    from distributed import Client

    try:
        Client(address, timeout="5s").close()
    except (OSError, TimeoutError) as exc:
        raise PipelineError(f"--scheduler {address}: no dask scheduler answers there ({exc})") from None


def segment_scan_chunked(
    scan,
    output,
    *,
    voxel_size: float | None = None,
    threshold="iso50",
    chunks: int = 128,
    halo: int = 32,
    scheduler: str | None = None,
    workers: int | None = None,
    reporter: Reporter | None = None,
    volume=None,
    mode: str = "auto",
    model: str | None = None,
):
    """``lsdem segment --chunked``: the segmentation block by block, into a label store.

    In "auto" mode the default classifier (or `model`) classifies the scan block by block and its
    path is taken where it is confident on the whole scan, the classical path otherwise, as
    :func:`imaging.segment` decides; "classifier" takes it whatever its confidence, "classical"
    loads none.

    Parameters
    ----------
    scan : str or Path
        A chunked grey store (:func:`imaging.chunked.to_zarr`), or a scan file (:func:`chunked_scan`).
    output : str or Path
        The label store to write (a folder ending in ``.zarr``).
    voxel_size : float, optional
        Voxel size of a scan file (:func:`scan_header`; a store keeps its own).
    threshold : str or float
        As :func:`imaging.segment`.
    chunks, halo : int
        Block edge of the store written from a scan file; halo of the block-wise steps.
    scheduler : None, "local" or str
        dask's threads (None), a ``LocalCluster`` of `workers` processes, or a scheduler address.
    workers : int, optional
        Threads or processes (default one per core).
    reporter : Reporter, optional
    volume : imaging.Volume, optional
        :func:`scan_header` of `scan`, where the caller has it (and has reported its voxel size).
    mode : {"auto", "classifier", "classical"}
    model : str, optional
        Classifier model file (default the shipped one).

    Returns
    -------
    imaging.chunked_segment.ChunkedSegmentation

    Raises
    ------
    PipelineError
        A store given as the scan with --voxel-size, an output not ending in ``.zarr``, a
        scheduler address that does not answer; "classifier" mode without a model.
    """
    from imaging.chunked_segment import segment_chunked
    from imaging.segment import MAX_ENTROPY

    from .segmentation import load_classifier
    from .stages import report_voxel_size

    reporter = reporter or Reporter(quiet=True)
    output = Path(output)
    if output.suffix != ".zarr":
        raise PipelineError(f"{output}: --chunked writes a zarr store; give -o a name ending in .zarr")
    if not output.parent.is_dir():
        raise PipelineError(f"{output}: the folder {output.parent} does not exist")
    check_scheduler(scheduler)
    if volume is None:
        volume, note = scan_header(scan, voxel_size)
        report_voxel_size(reporter, volume, note)
    store = chunked_scan(scan, output, volume, chunks=chunks, reporter=reporter)
    if mode not in ("auto", "classifier", "classical"):
        raise PipelineError(f"segmentation mode must be auto, classifier or classical; got {mode!r}")
    classifier, note = (None, "classical path requested") if mode == "classical" else load_classifier(model)
    if classifier is None and mode == "classifier":
        raise PipelineError(f"--classifier requested but {note}")
    where = "dask threads" if scheduler is None else "a local cluster" if scheduler == "local" else scheduler
    path = "classical" if classifier is None else f"classifier where confident ({note})"
    if mode == "classifier":
        path = f"classifier, requested ({note})"
    reporter.choice("segmentation", f"{path}, block-wise", f"--chunked, halo {halo} voxels, on {where}")
    started = {"t": time.perf_counter()}
    with reporter.progress("segmenting block by block", total=len(STEPS) + (classifier is not None)) as bar:

        def on_step(name):
            now = time.perf_counter()
            reporter.detail(f"  {name}: {now - started['t']:.1f} s")
            started["t"] = now
            bar.advance()

        seg = segment_chunked(
            store,
            output,
            halo=halo,
            threshold=threshold,
            client=scheduler,
            n_workers=workers,
            on_step=on_step,
            classifier=classifier,
            max_entropy=math.inf if mode == "classifier" else MAX_ENTROPY,
        )
    reporter.info(f"  {seg.path_used} path: {seg.reason}")
    resumed = seg.info.get("chunked", {}).get("resumed_blocks", 0)
    if resumed:
        reporter.info(f"  resumed: {resumed} blocks done by an earlier run were not computed again")
    return seg


def extract_stage_chunked(
    scan,
    labels,
    output,
    *,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    reporter: Reporter | None = None,
    element_test: bool = False,
):
    """The extract stage on chunked stores: the resolution chosen and reported as
    :func:`pipelines.stages.extract_stage` does, the grains built block-wise
    (:func:`imaging.chunked_extract.extract_library_chunked`) and the library saved; a run
    interrupted after some grains were built builds only the others when run again.

    Parameters
    ----------
    scan, labels : str or Path
        Chunked grey and label stores of one shape.
    output : str or Path
        Particle-library file (.h5), written atomically; the built grains are kept in
        ``<output>.partial`` until it is.
    grid_spacing, n_nodes : optional
        Kept as given; default chosen from the grain sizes.
    scheduler, workers
        As :func:`segment_scan_chunked`.
    reporter : Reporter, optional
    element_test : bool
        As :func:`pipelines.stages.extract_stage`.

    Returns
    -------
    library : lsdem.ParticleLibrary
    resolution : pipelines.resolution.Resolution
    """
    from imaging.chunked import store_attrs
    from imaging.chunked_extract import extract_library_chunked

    from .resolution import resolution_from_counts

    reporter = reporter or Reporter(quiet=True)
    voxel_size = float(store_attrs(scan)["spacing"].min())
    chosen = {}

    def resolution(counts):
        res = chosen["res"] = resolution_from_counts(counts, voxel_size, grid_spacing, n_nodes, element_test)
        reporter.choice("grid spacing", f"{res.grid_spacing * 1e6:.3g} um", res.reasons["grid_spacing"])
        reporter.choice("surface nodes", f"{res.n_nodes} per grain", res.reasons["n_nodes"])
        return res.grid_spacing, res.n_nodes

    def on_grains(kept, total):
        if kept:
            reporter.info(f"  resumed: {kept} of {total} grains built by an earlier run were not built again")

    with reporter.progress("extracting grains from the stores"):
        library = extract_library_chunked(
            scan,
            labels,
            client=scheduler,
            n_workers=workers,
            output=output,
            resolution=resolution,
            on_grains=on_grains,
        )
    return library, chosen["res"]


def extract_scan_chunked(
    scan,
    labels,
    output,
    *,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    reporter: Reporter | None = None,
):
    """``lsdem extract SCAN.zarr LABELS.zarr``: :func:`extract_stage_chunked` on two stores.

    Parameters
    ----------
    scan, labels : str or Path
        Chunked grey and label stores of one shape.
    output : str or Path
        Particle-library file (.h5).
    grid_spacing, n_nodes : optional
        As :func:`pipelines.stages.extract_stage`: kept as given, default chosen.
    scheduler, workers
        As :func:`segment_scan_chunked`.
    reporter : Reporter, optional

    Returns
    -------
    lsdem.ParticleLibrary

    Raises
    ------
    PipelineError
        A scan or labels that are not zarr stores, a scheduler address that does not answer.
    """
    from lsdem.shapes.library_io import check_library_path

    check_library_path(output)
    for path, what in ((scan, "scan"), (labels, "labels")):
        if not is_store(path):
            raise PipelineError(f"{path}: the {what} must be a chunked zarr store when the other one is")
    check_scheduler(scheduler)
    library, _ = extract_stage_chunked(
        scan,
        labels,
        output,
        grid_spacing=grid_spacing,
        n_nodes=n_nodes,
        scheduler=scheduler,
        workers=workers,
        reporter=reporter,
    )
    return library
