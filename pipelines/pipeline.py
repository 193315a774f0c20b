"""The end-to-end pipeline: scan -> labels -> particle library -> simulation -> report.

Stages and their outputs in the run folder (each written atomically, then recorded in
``manifest.json``; an interrupted run resumes from the first unfinished stage):

=============  ===========================================================
stage          outputs
=============  ===========================================================
segment        ``labels.h5`` (dataset ``labels``), ``segmentation.json``
extract        ``library.h5``, ``resolution.json``
simulate       ``sim/`` (see :mod:`pipelines.simulate`)
report         ``report.html``
=============  ===========================================================

The segment and extract stages are :func:`pipelines.stages.segment_stage` and
:func:`pipelines.stages.extract_stage`, which ``lsdem segment`` and ``lsdem extract`` run alone.

With ``chunked=True`` (``lsdem pipeline --chunked``) they run block-wise on dask
(:mod:`pipelines.chunked_stages`): the scan is written to ``<scan name>.zarr`` in the run folder
(a zarr store given as the scan is used as it is), the segment stage writes ``labels.zarr``
instead of ``labels.h5``, and the extract stage builds the grains from the two stores, resuming
from the grains built when it was interrupted. The library is the in-memory one.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

import imaging
import lsdem
from imaging.extract import check_grid_memory

from .console import Reporter
from .errors import PipelineError
from .manifest import Manifest, input_fingerprints, write_json
from .resolution import ELEMENT_TEST_KINDS
from .scene_spec import load_scene_file, read_scene_table, resolve_scene_argument, spec_from_dict
from .segmentation import read_inputs
from .stages import extract_stage, report_voxel_size, segment_stage

STAGES = ("segment", "extract", "simulate", "report")

#: Edge (voxels) of the smallest grain whose grid is checked before the segmentation: if even its
#: grid would not fit in memory, the voxel size (or grid spacing) is absurd.
SMALLEST_GRAIN = 4
SMALLEST_GRAIN_TEXT = f"a grain of {SMALLEST_GRAIN} voxels across"


def _scene_kind(path) -> str | None:
    """The ``kind`` a scene file declares (None if it declares none or cannot be read here; the
    simulation stage reads it in full)."""
    import tomllib

    try:
        return tomllib.loads(Path(path).read_text()).get("kind")
    except (OSError, tomllib.TOMLDecodeError):
        return None


def segmentation_summary(seg, volume, note: str, truth=None) -> dict:
    """What ``segmentation.json`` holds: path, reason, counts, metrics against ``truth``."""
    out = {
        "path_used": seg.path_used,
        "reason": seg.info.get("choice", {}).get("reason", seg.reason),
        "engine_reason": seg.reason,
        "n_grains": seg.n_grains,
        "n_border": int(np.sum(seg.border_flags)),
        "voxel_size": [float(v) for v in volume.spacing],
        "voxel_size_note": note,
        "shape": list(volume.shape),
        "info": {k: v for k, v in seg.info.items() if k != "options"},
    }
    if truth is not None:
        out["metrics"] = imaging.compare_labels(seg.labels, truth, spacing=volume.spacing)
    return out


def run_pipeline(
    scan,
    out_dir,
    *,
    scene: str = "deposit",
    voxel_size: float | None = None,
    segmentation: str = "auto",
    model: str | None = None,
    classifier_budget: float = math.inf,
    threshold="iso50",
    crop=None,
    truth=None,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    restart: bool = False,
    reporter: Reporter | None = None,
    workers: int | None = None,
    phase=None,
    classes: int = 3,
    mask=None,
    mask_margin: int | None = None,
    chunked: bool = False,
    chunks: int | None = None,
    halo: int | None = None,
    scheduler: str | None = None,
) -> dict:
    """Run every stage on one scan.

    Parameters
    ----------
    scan : str or Path
        Scan file or folder (any format :func:`imaging.read_volume` reads).
    out_dir : str or Path
        Run folder.
    scene : str
        "deposit", "replay", "oedometer" or a scene file (its ``library`` entry is replaced by the
        run's library).
    voxel_size : float, optional
        Metres; default from the file, else :data:`pipelines.scan.DEFAULT_VOXEL_SIZE`.
    segmentation : {"auto", "classifier", "classical"}
    model : str, optional
        Classifier model file (default the shipped one).
    classifier_budget : float
        Seconds the classifier may take on the whole scan in "auto" mode (default no limit).
    threshold : str or float
        Classical-path threshold.
    crop : 3 (start, stop) pairs, optional
    truth : str or Path, optional
        Ground-truth labels to score the segmentation against: of the scan's shape, or of the
        cropped scan's (checked before any work).
    grid_spacing, n_nodes : optional
        Resolution of the shapes (default chosen from the grain size).
    restart : bool
        Ignore finished stages of an earlier run in the folder.
    reporter : Reporter, optional
    workers : int, optional
        Processes for the grain extraction (with `chunked`: the threads or processes of the
        block-wise stages, default one per core).
    phase, classes : optional
        The grain phase of a scan of more than two phases (:func:`imaging.segment`); a phase
        implies the classical path.
    mask : str or Path or "auto", optional
        Specimen mask file of the scan's shape, or "auto" to find it (:func:`imaging.segment`).
    mask_margin : int, optional
        Voxels peeled off the mask's rim (default found for "auto", 0 for a file).
    chunked : bool
        Segment and extract block-wise (the classical path; a scan file or a chunked store), for
        scans larger than memory; not with a classifier, `crop`, `truth`, `phase` or `mask`.
    chunks, halo : int, optional
        Block edge of the store written from a scan file (default 128) and halo of the
        block-wise steps (default 32), as ``lsdem segment --chunked``.
    scheduler : None, "local" or str
        Where the block-wise stages run: dask's threads, a ``LocalCluster`` of `workers`
        processes, or a scheduler address.

    Returns
    -------
    dict
        ``report`` (path), ``manifest`` (path), ``stages`` (wall time per stage run now or before).
    """
    reporter = reporter or Reporter()
    out = Path(out_dir)
    scene_path = resolve_scene_argument(scene)
    # the scene file checked before any work; its library is the one this run makes (a stand-in here)
    spec_from_dict(read_scene_table(scene_path), scene_path, library=scene_path)
    options = {
        "scan": str(Path(scan).resolve()),
        "scene": str(scene_path.resolve()),
        "inputs": input_fingerprints([scan, scene_path, truth, model, None if mask in (None, "auto") else mask]),
        "voxel_size": voxel_size,
        "segmentation": segmentation,
        "model": model,
        "threshold": threshold,
        "crop": [list(c) for c in crop] if crop else None,
        "truth": str(truth) if truth else None,
        "grid_spacing": grid_spacing,
        "n_nodes": n_nodes,
    }
    if phase is not None or mask is not None:  # options of older runs stay as they were
        options.update(
            phase=list(phase) if isinstance(phase, tuple) else phase,
            classes=classes,
            mask=None if mask is None else str(mask),
            mask_margin=mask_margin,
        )
    if chunked:
        from . import chunked_stages

        _refuse_with_chunked(crop, truth, phase, mask)
        options["chunked"] = True  # the block sizes and the halo change no result: not options
        chunks, halo = 128 if chunks is None else chunks, 32 if halo is None else halo
        chunked_stages.check_scheduler(scheduler)
        volume, note = chunked_stages.scan_header(scan, voxel_size)
        truth_labels = None
    else:
        if (chunks, halo, scheduler) != (None, None, None):
            raise PipelineError("chunks, halo and scheduler (--chunks, --halo, --scheduler) are options of chunked")
        inputs = read_inputs(scan, voxel_size, crop, mask=mask, truth=truth)
        volume, note, truth_labels = inputs.volume, inputs.note, inputs.truth
    # an absurd voxel size (or grid spacing) is refused now, not after the segmentation
    check_grid_memory(volume, [(slice(0, SMALLEST_GRAIN),) * 3], grid_spacing, grain=SMALLEST_GRAIN_TEXT)
    out.mkdir(parents=True, exist_ok=True)
    with Manifest(out, options, restart=restart) as manifest:
        if manifest.swept:
            reporter.info(f"removed {len(manifest.swept)} temporary files an interrupted run left in {out}")
        reporter.info(f"scan {scan}: {volume.shape[0]} x {volume.shape[1]} x {volume.shape[2]} voxels, {volume.dtype}")
        report_voxel_size(reporter, volume, note)

        # a stage redone makes every later one stale: they are redone too
        redo = not manifest.done("segment")
        if chunked:
            labels = out / "labels.zarr"
            store = Path(scan) if chunked_stages.is_store(scan) else chunked_stages.scan_store_for(scan, labels)
        if not redo:
            reporter.info("segment: done before, skipped")
            if not chunked:
                labels = imaging.read_labels(out / "labels.h5")
        else:
            t0 = time.perf_counter()
            if chunked:
                seg = chunked_stages.segment_scan_chunked(
                    scan, labels, threshold=threshold, chunks=chunks, halo=halo, scheduler=scheduler,
                    workers=workers, reporter=reporter, volume=volume, mode=segmentation, model=model,
                )  # fmt: skip
                outputs = ["labels.zarr"] + ([store.name] if store.parent == out else [])
            else:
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
                labels = seg.labels
                imaging.write_labels(out / "labels.h5", labels, spacing=volume.spacing)
                outputs = ["labels.h5"]
            summary = segmentation_summary(seg, volume, note, truth_labels)
            write_json(out / "segmentation.json", summary)
            manifest.record(
                "segment",
                [*outputs, "segmentation.json"],
                time.perf_counter() - t0,
                {"n_grains": seg.n_grains, "path_used": seg.path_used},
            )
            reporter.info(f"segment: {seg.n_grains} grains ({seg.path_used}) in {time.perf_counter() - t0:.1f} s")

        redo = redo or not manifest.done("extract")
        if not redo:
            reporter.info("extract: done before, skipped")
            library = lsdem.ParticleLibrary.load(out / "library.h5")
        else:
            t0 = time.perf_counter()
            element_test = _scene_kind(scene_path) in ELEMENT_TEST_KINDS
            if chunked:  # saved by the stage, which keeps the grains built until then
                library, res = chunked_stages.extract_stage_chunked(
                    store, labels, out / "library.h5", grid_spacing=grid_spacing, n_nodes=n_nodes,
                    scheduler=scheduler, workers=workers, reporter=reporter, element_test=element_test,
                )  # fmt: skip
            else:
                library, res = extract_stage(volume, labels, grid_spacing, n_nodes, workers, reporter, element_test)
                library.save(out / "library.h5")
            write_json(out / "resolution.json", res.to_dict())
            manifest.record(
                "extract", ["library.h5", "resolution.json"], time.perf_counter() - t0, {"n_shapes": len(library)}
            )
            reporter.info(f"extract: {len(library)} shapes in {time.perf_counter() - t0:.1f} s")

        redo = redo or not manifest.done("simulate")
        if not redo:
            reporter.info("simulate: done before, skipped")
        else:
            t0 = time.perf_counter()
            spec = load_scene_file(scene_path, library=out / "library.h5")
            reporter.info(f"simulate: scene {spec.kind} ({scene_path.name})")
            summary = simulate_stage(spec, out / "sim", reporter, library)
            manifest.record(
                "simulate",
                ["sim/simulation.json", "sim/series.json", "sim/final.vtk"],
                time.perf_counter() - t0,
                {"energy_relative_error": summary["energy_relative_error"]},
            )
            reporter.info(
                f"simulate: {time.perf_counter() - t0:.1f} s, energy balance error "
                f"{100 * summary['energy_relative_error']:.2f} % ({summary['energy_phase']} phase)"
            )

        t0 = time.perf_counter()
        report = report_stage(out, reporter)
        manifest.record("report", ["report.html"], time.perf_counter() - t0)
        return {
            "report": str(report),
            "manifest": str(manifest.path),
            "stages": {k: v["wall_s"] for k, v in manifest.stages.items()},
        }


def _refuse_with_chunked(crop, truth, phase, mask) -> None:
    """The options of the in-memory stages that the block-wise ones do not take, refused in one
    line naming the first given."""
    given = [
        name
        for name, value in (
            ("crop (--crop)", crop is not None),
            ("truth (--truth)", truth is not None),
            ("phase (--phase)", phase is not None),
            ("mask (--mask)", mask is not None),
        )
        if value
    ]
    if given:
        raise PipelineError(
            f"{given[0]} is not available with chunked (--chunked): the block-wise path runs on the whole scan"
        )


def simulate_stage(spec, out_dir, reporter, library=None) -> dict:
    """The simulation stage (a seam for tests)."""
    from .simulate import simulate

    return simulate(spec, out_dir, reporter, library)


def report_stage(run_dir, reporter) -> Path:
    """The report stage."""
    from .report import write_report

    with reporter.progress("writing the report"):
        return write_report(run_dir)
