"""Choosing the segmentation path and running it.

The pipelines use the default voxel classifier (``ml.train_default``) when it is available and
confident, and the classical path (threshold, distance transform, marker watershed) otherwise.
Whether it is confident is measured on a probe: a central block of :data:`PROBE_EDGE` voxels is
classified and its mean normalised class entropy (:func:`imaging.segment.classifier_entropy`,
0 = certain, 1 = uniform) judged by :func:`imaging.segment.classifier_confident` (threshold
:data:`imaging.segment.MAX_ENTROPY`, the one :func:`imaging.segment` falls back by). The whole
classifier path costs about twice the classical path (BENCHMARKS.md), so there is no time limit
by default; a budget (``budget_s``, ``--classifier-budget``) compares the probe's time, scaled to
the whole volume, with it.

The path a segmentation took is the one :func:`imaging.segment` reports (``path_used``): a
classifier confident on the probe but not on the whole scan falls back there, and the reason
recorded with the result says so. A classifier requested explicitly ("classifier" mode) is used
whatever its confidence. The choice and its reason travel with the result.

A grain probability map made elsewhere (ilastik, ``lsdem segment --probabilities``) replaces both:
:func:`segment_scan_with_probabilities` reads it beside the scan, crops it alike, and segments
with it (:func:`imaging.segment` with ``probabilities=``).

Scans of more than two phases (grains in a matrix, a specimen in its container or membrane, with
air around it) take the grain phase (``--phase``: a multi-Otsu class of ``--classes`` classes or
a grey range, which implies the classical path) and a specimen mask (``--mask auto`` or a mask
file, ``--mask-margin``): :func:`read_inputs` reads the scan with its mask and ground truth and
checks their shapes, :func:`imaging.segment` segments inside the mask.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

import imaging
from imaging.segment import MAX_ENTROPY, classifier_confident, classifier_entropy

from .errors import PipelineError

#: Edge (voxels) of the central block on which the classifier is probed: large enough that its
#: time per voxel (halo included) is within about 20 % of a whole scan's.
PROBE_EDGE = 48

#: Default budget (s) for classifying the whole volume: none.
CLASSIFIER_BUDGET_S = math.inf


@dataclass(frozen=True)
class SegmentationChoice:
    """Which path to take and why.

    Attributes
    ----------
    classifier : object or None
        The classifier to pass to :func:`imaging.segment` (None: classical path).
    reason : str
    probe : dict
        ``entropy``, ``probe_seconds``, ``estimated_seconds`` when a probe ran.
    max_entropy : float
        Confidence threshold :func:`imaging.segment` applies to the whole scan: the one the
        probe was judged by, or infinity for a classifier requested whatever its confidence.
    """

    classifier: object
    reason: str
    probe: dict
    max_entropy: float = MAX_ENTROPY


def _probe_block(volume):
    shape = np.array(volume.shape)
    edge = np.minimum(shape, PROBE_EDGE)
    start = (shape - edge) // 2
    roi = tuple((int(a), int(a + e)) for a, e in zip(start, edge))
    return imaging.preprocess.crop(volume, roi), float(np.prod(edge))


def probe_classifier(volume, classifier) -> dict:
    """Classify a central block; returns its mean entropy, time and the whole-volume estimate."""
    block, n_block = _probe_block(volume)
    t0 = time.perf_counter()
    proba = classifier.predict_proba(block)
    seconds = time.perf_counter() - t0
    total = float(np.prod(volume.shape))
    return {
        "entropy": classifier_entropy(proba),
        "probe_seconds": seconds,
        "estimated_seconds": seconds * total / n_block,
    }


def load_classifier(model: str | None):
    """The classifier named by ``model``: a file path, or "default" for the shipped model.

    Returns ``(classifier or None, note)``; a missing default model is not an error (the
    classical path is used), a missing named file is.
    """
    from ml.classifier import VoxelClassifier
    from ml.train_default import default_model_path

    if model is None or model == "default":
        path = default_model_path()
        if not path.is_file():
            return None, f"no default classifier model at {path}"
        return VoxelClassifier.load(path), f"default model {path.name}"
    return VoxelClassifier.load(model), f"model {model}"


def choose_segmentation(
    volume, mode: str = "auto", model: str | None = None, budget_s: float = CLASSIFIER_BUDGET_S, *, phase=None
) -> SegmentationChoice:
    """Decide between the classifier and the classical path.

    Parameters
    ----------
    volume : imaging.Volume
    mode : {"auto", "classifier", "classical"}
        "classifier" uses the model whatever the probe says; "classical" never loads one.
    model : str, optional
        Model file, default the shipped one.
    budget_s : float
        Largest estimated whole-volume classification time accepted in "auto" mode (default no
        limit).
    phase : int or (float, float), optional
        The grain phase (``--phase``): it chooses grey values, so the classical path ("auto"), and
        a PipelineError with "classifier".
    """
    if mode not in ("auto", "classifier", "classical"):
        raise PipelineError(f"segmentation mode must be auto, classifier or classical; got {mode!r}")
    if phase is not None:
        if mode == "classifier":
            raise PipelineError("--phase chooses the grey values of the classical path; not with --classifier")
        return SegmentationChoice(None, f"grain phase {_phase_option(phase)} given (--phase): classical path", {})
    if mode == "classical":
        return SegmentationChoice(None, "classical path requested (--classical)", {})
    classifier, note = load_classifier(model)
    if classifier is None:
        if mode == "classifier":
            raise PipelineError(f"--classifier requested but {note}")
        return SegmentationChoice(None, f"{note}: classical path", {})
    if mode == "classifier":
        return SegmentationChoice(classifier, f"classifier requested ({note})", {}, math.inf)
    probe = probe_classifier(volume, classifier)
    if not classifier_confident(probe["entropy"]):
        return SegmentationChoice(
            None,
            f"{note} is not confident on this scan (mean class entropy "
            f"{probe['entropy']:.2f} > {MAX_ENTROPY} on a {PROBE_EDGE}^3 probe): "
            "classical path",
            probe,
        )
    if probe["estimated_seconds"] > budget_s:
        return SegmentationChoice(
            None,
            f"{note} is confident (entropy {probe['entropy']:.2f}) but would take "
            f"about {probe['estimated_seconds']:.0f} s on this volume, over the budget of "
            f"{budget_s:.0f} s (--classifier-budget): classical path",
            probe,
        )
    return SegmentationChoice(
        classifier,
        f"{note} is confident (mean class entropy {probe['entropy']:.2f} "
        f"<= {MAX_ENTROPY}) and affordable (about {probe['estimated_seconds']:.0f} s)",
        probe,
    )


def run_segmentation(
    volume, choice: SegmentationChoice, threshold="iso50", *, phase=None, classes: int = 3, mask=None, mask_margin=None
):
    """Segment with the chosen path; the result's ``info["choice"]`` holds the reason.

    The reason agrees with ``path_used``: where the classifier, confident on the probe, is not on
    the whole scan (so :func:`imaging.segment` took the classical path), it says so. `phase`,
    `classes`, `mask` and `mask_margin` are those of :func:`imaging.segment`.
    """
    seg = imaging.segment(
        volume,
        classifier=choice.classifier,
        threshold=threshold,
        max_entropy=choice.max_entropy,
        phase=phase,
        classes=classes,
        mask=mask,
        mask_margin=mask_margin,
    )
    reason = choice.reason
    if choice.classifier is not None and seg.path_used != "classifier":
        reason = (
            f"the classifier is confident on the {PROBE_EDGE}^3 probe (mean class entropy "
            f"{choice.probe.get('entropy', float('nan')):.2f}) but not on the whole scan "
            f"({seg.info['classifier_entropy']:.2f} > {choice.max_entropy}): classical path"
        )
    seg.info["choice"] = {"reason": reason, **choice.probe}
    return seg


def segment_scan_with_probabilities(
    scan,
    output,
    probabilities,
    *,
    channel: int = 0,
    voxel_size: float | None = None,
    crop=None,
    reporter=None,
    mask=None,
    mask_margin: int | None = None,
):
    """``lsdem segment --probabilities``: read a scan and a grain probability map of it, crop both
    alike, segment with the map (:func:`imaging.segment`), write the labels.

    Parameters
    ----------
    scan : str or Path
        Any format :func:`imaging.read_volume` reads.
    output : str or Path
        Label file (.npy, .tif or .h5, :func:`imaging.write_labels`).
    probabilities : str or Path
        Grain probability map of the whole scan (an ilastik HDF5 export, .npy or .tif;
        :func:`imaging.read_probabilities`).
    channel : int
        Its grain channel (default 0, the first).
    voxel_size, crop
        As :func:`pipelines.scan.load_scan`; the crop applies to the scan and the map.
    reporter : Reporter, optional
    mask, mask_margin
        Specimen mask ("auto" or a mask file, :func:`read_inputs`) and its peeled rim.

    Returns
    -------
    imaging.Segmentation
        ``info["choice"]`` holds the reason.

    Raises
    ------
    PipelineError
        When the map's or the mask's shape differs from the scan's (before cropping).
    """
    from .console import Reporter
    from .stages import report_voxel_size

    reporter = reporter or Reporter(quiet=True)
    inputs = read_inputs(scan, voxel_size, None, mask=mask)
    volume = inputs.volume
    report_voxel_size(reporter, volume, inputs.note)
    p = imaging.read_probabilities(probabilities, channel)
    if p.shape != volume.shape:
        raise PipelineError(
            f"{probabilities}: probability map of shape {p.shape} does not match the scan's {volume.shape} ({scan})"
        )
    mask = inputs.mask
    if crop is not None:
        volume = imaging.preprocess.crop(volume, crop)
        p = imaging.preprocess.crop(imaging.Volume(p), crop).data
        if not isinstance(mask, (str, type(None))):
            mask = imaging.preprocess.crop(imaging.Volume(mask), crop).data
    reason = f"probability map {probabilities} (channel {channel}) given (--probabilities)"
    reporter.choice("segmentation", "probabilities", reason)
    with reporter.progress("segmenting"):
        seg = imaging.segment(volume, probabilities=p, mask=mask, mask_margin=mask_margin)
    seg.info["choice"] = {"reason": reason, "probabilities": str(probabilities), "channel": int(channel)}
    imaging.write_labels(output, seg.labels, spacing=volume.spacing)
    return seg


#: Share of all grain voxels above which one grain makes a segmentation implausible.
DOMINANT_GRAIN = 0.5


def implausible_segmentation(labels) -> str | None:
    """Why a label volume does not look like separate grains, or None.

    One grain holding more than :data:`DOMINANT_GRAIN` of all grain voxels (a specimen in its
    container or membrane, grains in a matrix, or a scan of noise, all come out so), or no grain
    at all. The message says what to do about it.
    """
    counts = np.bincount(np.asarray(labels).ravel())[1:]
    counts = counts[counts > 0]
    if len(counts) == 0:
        return "no grain found: the threshold leaves nothing (give --threshold a grey value, or check the scan)"
    share = float(counts.max() / counts.sum())
    if share <= DOMINANT_GRAIN:
        return None
    scan = 100.0 * counts.max() / np.asarray(labels).size
    return (
        f"one grain holds {100 * share:.0f} % of the grain voxels ({scan:.0f} % of the scan) among {len(counts)}: "
        "this is not a scan of separate grains in a void as segmented (a specimen in its container or membrane, "
        "grains in a matrix, or noise?); segment inside the specimen (--mask auto finds it and peels its wall or "
        "membrane, --mask FILE gives it, --mask-margin N peels N voxels), choose the grain phase (--phase 2 "
        "--classes 3: the brightest of three multi-Otsu classes; --phase LO:HI: a grey range), crop to the grains "
        "(--crop), or give a grey value (--threshold) or a probability map (--probabilities)"
    )


def parse_threshold(text: str | None):
    """A threshold option: "iso50", "otsu", "multiotsu" or a number."""
    if text is None:
        return "iso50"
    if text in ("iso50", "otsu", "multiotsu"):
        return text
    try:
        return float(text)
    except ValueError:
        raise PipelineError(f"--threshold {text!r}: expected iso50, otsu, multiotsu or a grey value") from None


def parse_phase(text: str | None):
    """A ``--phase`` option: a class index ("2") or a grey range ("1200:3000"); None stays None."""
    if text is None:
        return None
    try:
        if ":" in text:
            lo, hi = (float(v) for v in text.split(":"))
            if not lo < hi:
                raise ValueError
            return (lo, hi)
        k = int(text)
        if k < 0:
            raise ValueError
        return k
    except ValueError:
        raise PipelineError(
            f"--phase {text!r}: expected a class index (0 = darkest of --classes) or a grey range LO:HI with LO < HI"
        ) from None


def _phase_option(phase) -> str:
    return f"{phase[0]:g}:{phase[1]:g}" if isinstance(phase, (tuple, list)) else str(phase)


@dataclass(frozen=True)
class ScanInputs:
    """A scan with the files that go with it, read and checked by :func:`read_inputs`.

    Attributes
    ----------
    volume : imaging.Volume
        Cropped as asked.
    note : str
        Where the voxel size came from (:func:`pipelines.scan.load_scan`).
    mask : ndarray of bool or "auto" or None
        The specimen mask, cropped alike.
    truth : ndarray of uint32 or None
        Ground-truth labels of the cropped scan.
    """

    volume: object
    note: str
    mask: object = None
    truth: object = None


def _read_mask(path) -> np.ndarray:
    """A specimen mask file: a binary or label volume (non-zero is inside)."""
    from pathlib import Path

    path = Path(path)
    if path.suffix.lower() == ".npy" and path.is_file():
        try:
            data = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise PipelineError(f"{path}: not a readable mask file ({exc})") from exc
        if data.dtype == bool:
            return np.asarray(data)
    return imaging.read_labels(path) > 0


def read_inputs(scan, voxel_size=None, crop=None, *, mask=None, truth=None) -> ScanInputs:
    """Read a scan, its specimen mask file and its ground truth, check their shapes, crop all alike.

    Parameters
    ----------
    scan : str or Path
    voxel_size, crop
        As :func:`pipelines.scan.load_scan`.
    mask : str or Path or "auto", optional
        ``"auto"`` (found by :func:`imaging.segment`), or a binary or label volume of the scan's
        shape (non-zero is inside the specimen).
    truth : str or Path, optional
        Ground-truth labels of the scan's shape, or of the cropped scan's.

    Raises
    ------
    PipelineError
        A mask or ground truth of another shape: the message names both files and both shapes.
    """
    from .scan import load_scan

    volume, note = load_scan(scan, voxel_size, None)
    full = volume.shape
    if crop is not None:
        volume = imaging.preprocess.crop(volume, crop)
    region = f" (cropped to {volume.shape} by --crop)" if crop is not None else ""
    mask_array = mask
    if mask is not None and str(mask) != "auto":
        mask_array = _read_mask(mask)
        if mask_array.shape != full:
            raise PipelineError(
                f"{mask}: specimen mask of shape {mask_array.shape} does not match the scan {scan} of shape {full}"
            )
        if crop is not None:
            mask_array = imaging.preprocess.crop(imaging.Volume(mask_array), crop).data
    elif mask is not None:
        mask_array = "auto"
    truth_array = None
    if truth is not None:
        truth_array = imaging.read_labels(truth)
        if crop is not None and truth_array.shape == full and full != volume.shape:
            truth_array = imaging.preprocess.crop(imaging.Volume(truth_array), crop).data
        if truth_array.shape != volume.shape:
            raise PipelineError(
                f"{truth}: ground truth of shape {truth_array.shape} does not match the scan {scan} of shape "
                f"{full}{region}"
            )
    return ScanInputs(volume, note, mask_array, truth_array)
