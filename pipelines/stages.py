"""The scan stages of the pipeline, each usable alone: segment a scan, extract its grains.

:func:`segment_stage` and :func:`extract_stage` work on a loaded scan and are what
:func:`pipelines.run_pipeline` runs; :func:`segment_scan` and :func:`extract_scan` run them on
files (``lsdem segment``, ``lsdem extract``). Every choice is reported with its reason.
"""

from __future__ import annotations

import imaging
from imaging.extract import extract_library

from .console import Reporter
from .errors import PipelineError
from .resolution import choose_resolution
from .scan import load_scan
from .segmentation import (
    CLASSIFIER_BUDGET_S,
    choose_segmentation,
    implausible_segmentation,
    read_inputs,
    run_segmentation,
)


def report_voxel_size(reporter: Reporter, volume, note: str) -> None:
    """Say which voxel size a scan is read with, and where it came from."""
    reporter.choice("voxel size", f"{float(volume.spacing.min()) * 1e6:g} um", note)


def segment_stage(
    volume,
    mode: str = "auto",
    model: str | None = None,
    budget_s: float = CLASSIFIER_BUDGET_S,
    threshold="iso50",
    reporter: Reporter | None = None,
    *,
    phase=None,
    classes: int = 3,
    mask=None,
    mask_margin: int | None = None,
):
    """Choose the segmentation path (:func:`pipelines.segmentation.choose_segmentation`), report
    it, segment, and report the path again where the segmentation took the other one.

    Parameters
    ----------
    volume : imaging.Volume
    mode, model, budget_s
        As :func:`pipelines.segmentation.choose_segmentation` ("auto", "classifier" or
        "classical"; the model file; the seconds the classifier may take in "auto" mode).
    threshold : str or float
        Classical-path threshold (:func:`imaging.segment.binarize`).
    reporter : Reporter, optional
    phase, classes, mask, mask_margin
        The grain phase and the specimen mask (an array or "auto"), as :func:`imaging.segment`;
        a phase implies the classical path.

    Returns
    -------
    imaging.Segmentation
        ``info["choice"]`` holds the reason, which agrees with ``path_used``.
    """
    reporter = reporter or Reporter(quiet=True)
    with reporter.progress("choosing the segmentation path"):
        choice = choose_segmentation(volume, mode, model, budget_s, phase=phase)
    planned = "classifier" if choice.classifier is not None else "classical"
    reporter.choice("segmentation", planned, choice.reason)
    with reporter.progress("segmenting"):
        seg = run_segmentation(
            volume, choice, threshold, phase=phase, classes=classes, mask=mask, mask_margin=mask_margin
        )
    if seg.path_used != planned:  # confident on the probe, not on the whole scan
        reporter.choice("segmentation", seg.path_used, seg.info["choice"]["reason"])
    if "mask" in seg.info:
        m = seg.info["mask"]
        where = "found in the scan (--mask auto)" if m["source"] == "auto" else "given (--mask)"
        reporter.choice(
            "specimen mask",
            f"{m['voxels']} voxels",
            f"{where}, rim of {m['margin']} voxels peeled"
            + (" (a wall or membrane)" if m["source"] == "auto" and m["margin"] else ""),
        )
    doubt = implausible_segmentation(seg.labels)
    if doubt is not None:
        seg.info["implausible"] = doubt
        reporter.info(f"warning: {doubt}")
    return seg


def extract_stage(
    volume,
    labels,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    workers: int | None = None,
    reporter: Reporter | None = None,
    element_test: bool = False,
):
    """Choose the resolution of the shapes (:func:`pipelines.resolution.choose_resolution`), report
    it, and turn every labelled grain into a level-set shape.

    Parameters
    ----------
    volume : imaging.Volume
    labels : ndarray of int, shape (nz, ny, nx)
        Of ``volume``.
    grid_spacing, n_nodes : optional
        Kept as given; default chosen from the grain size.
    workers : int, optional
        Processes (default all cores).
    reporter : Reporter, optional
    element_test : bool
        The grains are for an element test (more nodes by default).

    Returns
    -------
    library : lsdem.ParticleLibrary
    resolution : pipelines.resolution.Resolution
    """
    reporter = reporter or Reporter(quiet=True)
    res = choose_resolution(labels, float(volume.spacing.min()), grid_spacing, n_nodes, element_test)
    reporter.choice("grid spacing", f"{res.grid_spacing * 1e6:.3g} um", res.reasons["grid_spacing"])
    reporter.choice("surface nodes", f"{res.n_nodes} per grain", res.reasons["n_nodes"])
    library = extract_library(
        volume, labels, grid_spacing=res.grid_spacing, n_nodes=res.n_nodes, workers=workers, progress=not reporter.quiet
    )
    return library, res


def segment_scan(
    scan,
    output,
    *,
    voxel_size: float | None = None,
    crop=None,
    segmentation: str = "auto",
    model: str | None = None,
    classifier_budget: float = CLASSIFIER_BUDGET_S,
    threshold="iso50",
    reporter: Reporter | None = None,
    phase=None,
    classes: int = 3,
    mask=None,
    mask_margin: int | None = None,
):
    """``lsdem segment``: read a scan, :func:`segment_stage` it, write the labels.

    Parameters
    ----------
    scan : str or Path
        Any format :func:`imaging.read_volume` reads.
    output : str or Path
        Label file (.npy, .tif or .h5, :func:`imaging.write_labels`).
    voxel_size, crop
        As :func:`pipelines.scan.load_scan`.
    segmentation, model, classifier_budget, threshold, reporter
        As :func:`segment_stage` (``mode``, ``model``, ``budget_s``, ``threshold``).
    phase, classes, mask_margin
        As :func:`segment_stage`.
    mask : str or Path or "auto", optional
        Specimen mask file of the scan's shape, or "auto" (:func:`pipelines.segmentation.read_inputs`).

    Returns
    -------
    imaging.Segmentation
    """
    reporter = reporter or Reporter(quiet=True)
    imaging.io.check_writable(output)  # before the segmentation, not after it
    inputs = read_inputs(scan, voxel_size, crop, mask=mask)
    volume = inputs.volume
    report_voxel_size(reporter, volume, inputs.note)
    seg = segment_stage(
        volume,
        segmentation,
        model,
        classifier_budget,
        threshold,
        reporter,
        phase=phase,
        classes=classes,
        mask=inputs.mask,
        mask_margin=mask_margin,
    )
    imaging.write_labels(output, seg.labels, spacing=volume.spacing)
    return seg


def extract_scan(
    scan,
    labels,
    output,
    *,
    voxel_size: float | None = None,
    crop=None,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    workers: int | None = None,
    reporter: Reporter | None = None,
):
    """``lsdem extract``: read a scan and its labels, :func:`extract_stage` them, save the library.

    Parameters
    ----------
    scan : str or Path
    labels : str or Path
        Label file of the scan (or of its ``crop``).
    output : str or Path
        Particle-library file (.h5).
    voxel_size, crop
        As :func:`pipelines.scan.load_scan`; ``crop`` is the region the labels were made on.
    grid_spacing, n_nodes, workers, reporter
        As :func:`extract_stage`.

    Returns
    -------
    lsdem.ParticleLibrary

    Raises
    ------
    PipelineError
        The labels do not have the shape of the (cropped) scan.
    """
    from lsdem.shapes.library_io import check_library_path

    reporter = reporter or Reporter(quiet=True)
    check_library_path(output)  # before the extraction, not after it
    volume, note = load_scan(scan, voxel_size, crop)
    lab = imaging.read_labels(labels)
    if lab.shape != volume.shape:
        raise PipelineError(
            f"{labels}: labels of shape {lab.shape} do not match the scan {scan} of shape {volume.shape}"
        )
    report_voxel_size(reporter, volume, note)
    library, _ = extract_stage(volume, lab, grid_spacing, n_nodes, workers, reporter)
    library.save(output)
    return library
