"""``lsdem segment --chunked`` and ``lsdem extract`` of zarr stores: the block-wise path of
:mod:`imaging.chunked_segment` and :mod:`imaging.chunked_extract` on files, with the console's
progress and one-line errors.

dask and zarr are imported by the functions that use them.
"""

from __future__ import annotations

import time
from pathlib import Path

from .console import Reporter
from .errors import PipelineError

#: The steps of :func:`imaging.chunked_segment.segment_chunked`, in order.
STEPS = ("prepare", "threshold", "distance", "markers", "watershed", "repairs", "finish")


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


def _written_from(store: Path, scan: Path) -> bool:
    """Whether `store` is a complete store written from the file `scan` as it is now."""
    from imaging.chunked import store_attrs
    from imaging.errors import ScanFormatError

    try:
        provenance = store_attrs(store)["provenance"]
    except ScanFormatError:
        return False
    stat = Path(scan).stat()
    return (
        provenance.get("source_path") == str(Path(scan).resolve())
        and provenance.get("source_size") == stat.st_size
        and provenance.get("source_mtime_ns") == stat.st_mtime_ns
    )


def _check_scheduler(address: str | None) -> None:
    """Refuse an address of a scheduler that does not answer, in one line naming it."""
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
):
    """``lsdem segment --chunked``: the classical segmentation block by block, into a label store.

    Parameters
    ----------
    scan : str or Path
        A chunked grey store (:func:`imaging.chunked.to_zarr`), or a scan file, which is written
        first to the store :func:`scan_store_for` names (reused when it was written from the same
        file, unchanged since).
    output : str or Path
        The label store to write (a folder ending in ``.zarr``).
    voxel_size : float, optional
        Voxel size of a scan file (a store keeps its own).
    threshold : str or float
        As :func:`imaging.segment`.
    chunks, halo : int
        Block edge of the store written from a scan file; halo of the block-wise steps.
    scheduler : None, "local" or str
        dask's threads (None), a ``LocalCluster`` of `workers` processes, or a scheduler address.
    workers : int, optional
        Threads or processes (default one per core).
    reporter : Reporter, optional

    Returns
    -------
    imaging.chunked_segment.ChunkedSegmentation

    Raises
    ------
    PipelineError
        A store given as the scan with --voxel-size, an output not ending in ``.zarr``, a
        scheduler address that does not answer.
    """
    from imaging.chunked import to_zarr
    from imaging.chunked_segment import segment_chunked

    reporter = reporter or Reporter(quiet=True)
    scan, output = Path(scan), Path(output)
    if output.suffix != ".zarr":
        raise PipelineError(f"{output}: --chunked writes a zarr store; give -o a name ending in .zarr")
    if not output.parent.is_dir():
        raise PipelineError(f"{output}: the folder {output.parent} does not exist")
    _check_scheduler(scheduler)
    if is_store(scan):
        if voxel_size is not None:
            raise PipelineError(f"{scan}: a chunked store keeps its own voxel size; --voxel-size is for scan files")
        store = scan
    else:
        if not scan.exists():
            raise PipelineError(f"{scan}: no such scan file or folder")
        store = scan_store_for(scan, output)
        if _written_from(store, scan):
            reporter.choice("chunked scan", store, f"written from {scan} before, unchanged since")
        else:
            with reporter.progress(f"writing {scan} to {store}"):
                stat = scan.stat()
                provenance = {
                    "source_path": str(scan.resolve()),
                    "source_size": stat.st_size,
                    "source_mtime_ns": stat.st_mtime_ns,
                }
                to_zarr(scan, store, chunks=chunks, spacing=voxel_size, provenance=provenance)
            reporter.choice("chunked scan", store, f"{scan} in blocks of {chunks}^3 voxels")
    where = "dask threads" if scheduler is None else "a local cluster" if scheduler == "local" else scheduler
    reporter.choice("segmentation", "classical, block-wise", f"--chunked, halo {halo} voxels, on {where}")
    started = {"t": time.perf_counter()}
    with reporter.progress("segmenting block by block", total=len(STEPS)) as bar:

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
        )
    resumed = seg.info.get("chunked", {}).get("resumed_blocks", 0)
    if resumed:
        reporter.info(f"  resumed: {resumed} blocks done by an earlier run were not computed again")
    return seg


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
    """``lsdem extract SCAN.zarr LABELS.zarr``: :func:`imaging.chunked_extract.extract_library_chunked`
    and the library saved.

    Parameters
    ----------
    scan, labels : str or Path
        Chunked grey and label stores of one shape.
    output : str or Path
        Particle-library file (.h5).
    grid_spacing, n_nodes : optional
        As :func:`imaging.extract_library`.
    scheduler, workers
        As :func:`segment_scan_chunked`.
    reporter : Reporter, optional

    Returns
    -------
    lsdem.ParticleLibrary
    """
    from imaging.chunked_extract import extract_library_chunked
    from lsdem.shapes.library_io import check_library_path

    reporter = reporter or Reporter(quiet=True)
    check_library_path(output)
    for path, what in ((scan, "scan"), (labels, "labels")):
        if not is_store(path):
            raise PipelineError(f"{path}: the {what} must be a chunked zarr store when the other one is")
    _check_scheduler(scheduler)
    with reporter.progress("extracting grains from the stores"):
        library = extract_library_chunked(
            scan, labels, grid_spacing=grid_spacing, n_nodes=n_nodes, client=scheduler, n_workers=workers
        )
    library.save(output)
    return library
