"""Scores of a label volume against ground truth: grain matching, segmentation errors, sizes.

:func:`compare_labels` is the one entry point. Both label volumes are relabelled to consecutive
ids first (:func:`skimage.segmentation.relabel_sequential`), so gaps in the ids are harmless;
the ids reported per grain are the *original* ones.

Definitions
-----------
IoU
    ``|P & T| / |P | T|`` of a predicted grain P and a true grain T (voxel counts).
Matching at threshold tau >= 0.5
    P and T match when IoU > tau. Because ``IoU > 0.5`` implies that P and T share more than
    half of each, every grain has at most one match: the matching is one-to-one without any
    assignment step. Precision = matches / predicted grains, recall = matches / true grains,
    F1 = 2 matches / (predicted + true grains).
Over-segmentation
    A true grain is over-segmented when at least two predicted grains each lie mostly (more than
    half of their voxels) inside it and each covers at least `significant` of it.
Under-segmentation
    A predicted grain is under-segmented when at least two true grains each lie mostly inside it
    and each makes up at least `significant` of it. ``undersegmented_truth`` counts the true
    grains so swallowed.
Size distribution
    Volume-equivalent diameter ``d = (6 V / pi)^(1/3)``; D10, D50, D60 are the diameters below
    which 10, 50, 60 % of the *mass* (volume, constant density) lies, interpolated linearly in the
    cumulative mass fraction. ``size_area_metric`` is the area between the two mass-weighted CDFs
    of d, i.e. the 1-Wasserstein distance (:func:`scipy.stats.wasserstein_distance`), in length
    units.
Shape of a grain (per matched grain)
    From its voxels: ``elongation = sqrt(l2 / l1)`` and ``flatness = sqrt(l3 / l2)`` with
    ``l1 >= l2 >= l3`` the eigenvalues of the covariance of its voxel positions (the axes of its
    equivalent ellipsoid), and Wadell's ``sphericity = pi^(1/3) (6 V)^(2/3) / A`` with ``A`` the
    area of the 0.5 iso-surface of the mask smoothed by a Gaussian of 0.7 voxel. The same
    estimator runs on both label volumes, so its own bias largely cancels in the errors
    ``*_error = predicted - true``.
Adapted Rand error and variation of information
    From :func:`skimage.metrics.adapted_rand_error` and
    :func:`skimage.metrics.variation_of_information`, ignoring the background of the truth.
    ``vi_merge = H(truth | pred)`` measures under-segmentation, ``vi_split = H(pred | truth)``
    over-segmentation (bits).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from skimage.measure import marching_cubes, mesh_surface_area
from skimage.metrics import adapted_rand_error, variation_of_information
from skimage.segmentation import relabel_sequential

from lsdem.axes import check_spacing
from lsdem.errors import ShapeError

__all__ = ["compare_labels", "match_labels", "equivalent_diameter", "mass_percentiles", "grain_shape_measures"]

IOU_THRESHOLDS = (0.5, 0.75, 0.9)


def _as_labels(array, name: str) -> np.ndarray:
    a = np.asarray(array)
    if a.ndim == 0 or a.size == 0:
        raise ShapeError(f"{name} must be a non-empty label array; got shape {a.shape}")
    if a.dtype.kind not in "iub":
        raise ShapeError(f"{name} must hold integer labels; got dtype {a.dtype}")
    if a.dtype.kind == "i" and a.min() < 0:
        raise ShapeError(f"{name} holds negative labels (min {a.min()})")
    return a


def _sequential(labels):
    """Consecutive ids 1..n (background 0) and the original id of each new id (index 0 unused)."""
    relabelled, _, inverse = relabel_sequential(labels.astype(np.int64, copy=False))
    n = int(relabelled.max())
    original = np.asarray(inverse[np.arange(n + 1)], dtype=np.int64)
    return relabelled, n, original


def _contingency(pred, truth, n_pred, n_truth):
    """Overlap counts of every (pred id, truth id) pair, as a CSR matrix (n_pred+1, n_truth+1)."""
    p = pred.ravel()
    t = truth.ravel()
    ones = np.ones(p.size, dtype=np.int64)
    return sparse.coo_matrix((ones, (p, t)), shape=(n_pred + 1, n_truth + 1)).tocsr()


def _same_shape(pred: np.ndarray, truth: np.ndarray, names) -> None:
    if pred.shape != truth.shape:
        a, b = ("pred", "truth") if names is None else (str(n) for n in names)
        raise ShapeError(f"label volumes of different shapes: {a} is {pred.shape}, {b} is {truth.shape}")


def match_labels(pred, truth, threshold: float = 0.5, *, names=None):
    """One-to-one matches of predicted and true grains with IoU above `threshold` (>= 0.5).

    Parameters
    ----------
    pred, truth : ndarray of int, same shape
        Label volumes, 0 = background; ids need not be consecutive.
    threshold : float
        IoU threshold, at least 0.5 (which makes matches unique).
    names : (str, str), optional
        What `pred` and `truth` are (their files), for the message of a shape mismatch.

    Returns
    -------
    dict
        ``pred_ids``, ``truth_ids`` (original ids of the matched pairs, int64 (m,)), ``iou``
        (float64 (m,)), ``n_pred``, ``n_truth``.
    """
    if not 0.5 <= threshold < 1:
        raise ShapeError(f"IoU threshold must lie in [0.5, 1); got {threshold!r}")
    pred = _as_labels(pred, "pred")
    truth = _as_labels(truth, "truth")
    _same_shape(pred, truth, names)
    p, n_p, p_orig = _sequential(pred)
    t, n_t, t_orig = _sequential(truth)
    pairs = _pairs(_contingency(p, t, n_p, n_t))
    keep = pairs["iou"] > threshold
    return {
        "pred_ids": p_orig[pairs["pred"][keep]],
        "truth_ids": t_orig[pairs["truth"][keep]],
        "iou": pairs["iou"][keep],
        "n_pred": n_p,
        "n_truth": n_t,
    }


def _pairs(table):
    """Every overlapping (pred, truth) pair of grains with its overlap and IoU."""
    size_p = np.asarray(table.sum(axis=1)).ravel()
    size_t = np.asarray(table.sum(axis=0)).ravel()
    coo = table.tocoo()
    fg = (coo.row > 0) & (coo.col > 0)
    rows, cols, inter = coo.row[fg], coo.col[fg], coo.data[fg].astype(np.float64)
    iou = inter / (size_p[rows] + size_t[cols] - inter)
    return {"pred": rows, "truth": cols, "overlap": inter, "iou": iou, "size_pred": size_p, "size_truth": size_t}


def equivalent_diameter(volumes) -> np.ndarray:
    """Volume-equivalent sphere diameter ``(6 V / pi)^(1/3)`` (same length unit as ``V^(1/3)``)."""
    return np.cbrt(6.0 * np.asarray(volumes, dtype=np.float64) / np.pi)


def mass_percentiles(diameters, masses, percents=(10, 50, 60)) -> np.ndarray:
    """Diameters below which the given percentages of the total mass lie.

    Parameters
    ----------
    diameters, masses : array_like, shape (n,)
        Grain sizes and masses (or volumes).
    percents : sequence of float
        Percentages in [0, 100].

    Returns
    -------
    ndarray, shape (len(percents),)
        Linear interpolation of the diameter in the cumulative mass fraction, which is
        ``sum(m_j for d_j <= d_i) / sum(m)`` at the sorted grain i (the sieve curve).
    """
    d = np.asarray(diameters, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)
    if d.size == 0:
        return np.full(len(percents), np.nan)
    order = np.argsort(d, kind="stable")
    d, m = d[order], m[order]
    cdf = np.cumsum(m) / m.sum()
    return np.interp(np.asarray(percents, dtype=np.float64) / 100.0, cdf, d)


def _counts_by_majority(table, sizes_a, sizes_b, significant):
    """For each id of axis b: how many ids of axis a lie mostly inside it and are significant.

    `table` is (a, b) overlap counts without background rows/columns. An id ``i`` of ``a`` lies
    mostly inside ``j`` of ``b`` when the overlap exceeds half of ``i``; it is significant when
    the overlap is at least `significant` times the size of ``j``.
    """
    coo = table.tocoo()
    inter = coo.data.astype(np.float64)
    keep = (inter > 0.5 * sizes_a[coo.row]) & (inter >= significant * sizes_b[coo.col])
    return np.bincount(coo.col[keep], minlength=table.shape[1])


def compare_labels(
    pred, truth, *, spacing=1.0, significant: float = 0.1, thresholds=IOU_THRESHOLDS, names=None
) -> dict:
    """Compare a predicted label volume with ground truth.

    Parameters
    ----------
    pred, truth : ndarray of int, shape (nz, ny, nx)
        Label volumes, 0 = background (pore). Ids need not be consecutive: both are relabelled
        to 1..n first; per-grain results report the original ids. Not modified.
    spacing : float or sequence of 3 floats, optional
        Voxel size (z, y, x); volumes, diameters and centroid errors are in these units.
        Default 1 (voxel units).
    significant : float, optional
        Smallest share of a grain that a piece must make up to count in over- and
        under-segmentation (see the module notes). Default 0.1.
    thresholds : sequence of float, optional
        IoU thresholds (each >= 0.5) for precision, recall and F1.
    names : (str, str), optional
        What `pred` and `truth` are (their files), for the message of a shape mismatch.

    Returns
    -------
    dict
        ``n_pred``, ``n_truth``;
        ``precision``, ``recall``, ``f1``: dicts keyed by IoU threshold;
        ``adapted_rand_error``, ``adapted_rand_precision``, ``adapted_rand_recall``;
        ``vi_split``, ``vi_merge`` (bits);
        ``oversegmented`` (true grains split), ``undersegmented`` (predicted grains spanning
        several true grains), ``undersegmented_truth`` (true grains swallowed by those), and the
        fractions ``oversegmented_fraction``, ``undersegmented_fraction`` (both over n_truth);
        ``d10``, ``d50``, ``d60``: dicts with ``pred``, ``truth`` and ``rel_error``
        (``pred / truth - 1``), mass-weighted volume-equivalent diameters;
        ``size_area_metric`` (length units);
        ``volume_rel_error_median`` (median of |V_pred / V_truth - 1| over matched grains),
        ``volume_rel_error_mean`` (signed mean), ``centroid_error_median`` (length units);
        ``matched``: per-grain arrays for the pairs with IoU > 0.5: ``truth_id``, ``pred_id``,
        ``iou``, ``volume_truth``, ``volume_pred``, ``volume_rel_error``, ``centroid_error``.

    ``elongation_error``, ``flatness_error``, ``sphericity_error`` per matched grain (predicted
    minus true, see the module notes) and the medians of their absolute values
    ``*_error_median``.

    Raises
    ------
    ShapeError
        Label volumes of different shapes (the message names both, by `names`, with their
        shapes), or not integer, or negative.
    """
    pred = _as_labels(pred, "pred")
    truth = _as_labels(truth, "truth")
    _same_shape(pred, truth, names)
    if pred.ndim != 3:
        raise ShapeError(f"label volumes must be 3-D (z, y, x); got shape {pred.shape}")
    spacing = check_spacing(spacing)
    thresholds = tuple(float(t) for t in thresholds)
    if any(not 0.5 <= t < 1 for t in thresholds):
        raise ShapeError(f"IoU thresholds must lie in [0.5, 1); got {thresholds!r}")
    voxel = float(np.prod(spacing))

    p, n_p, p_orig = _sequential(pred)
    t, n_t, t_orig = _sequential(truth)
    table = _contingency(p, t, n_p, n_t)
    pairs = _pairs(table)
    out: dict = {"n_pred": n_p, "n_truth": n_t}

    out["precision"], out["recall"], out["f1"] = {}, {}, {}
    for tau in thresholds:
        tp = int(np.count_nonzero(pairs["iou"] > tau))
        out["precision"][tau] = tp / n_p if n_p else 0.0
        out["recall"][tau] = tp / n_t if n_t else 0.0
        out["f1"][tau] = 2.0 * tp / (n_p + n_t) if n_p + n_t else 0.0

    are, arp, arr = adapted_rand_error(t, p, ignore_labels=(0,))
    out["adapted_rand_error"], out["adapted_rand_precision"], out["adapted_rand_recall"] = (
        float(are),
        float(arp),
        float(arr),
    )
    # variation_of_information returns (H(image1 | image0), H(image0 | image1)).
    split, merge = variation_of_information(t, p, ignore_labels=(0,))
    out["vi_split"], out["vi_merge"] = float(split), float(merge)

    fg = table[1:, 1:]
    size_p = pairs["size_pred"][1:].astype(np.float64)
    size_t = pairs["size_truth"][1:].astype(np.float64)
    pieces_per_truth = _counts_by_majority(fg, size_p, size_t, significant)
    parts_per_pred = _counts_by_majority(fg.T.tocsr(), size_t, size_p, significant)
    out["oversegmented"] = int(np.count_nonzero(pieces_per_truth >= 2))
    out["undersegmented"] = int(np.count_nonzero(parts_per_pred >= 2))
    out["undersegmented_truth"] = int(parts_per_pred[parts_per_pred >= 2].sum())
    out["oversegmented_fraction"] = out["oversegmented"] / n_t if n_t else 0.0
    out["undersegmented_fraction"] = out["undersegmented_truth"] / n_t if n_t else 0.0

    vol_p = size_p * voxel
    vol_t = size_t * voxel
    d_p, d_t = equivalent_diameter(vol_p), equivalent_diameter(vol_t)
    q_p, q_t = mass_percentiles(d_p, vol_p), mass_percentiles(d_t, vol_t)
    for key, a, b in zip(("d10", "d50", "d60"), q_p, q_t):
        out[key] = {"pred": float(a), "truth": float(b), "rel_error": float(a / b - 1.0)}
    if n_p and n_t:
        from scipy.stats import wasserstein_distance  # on use: scipy.stats is slow to load

        out["size_area_metric"] = float(wasserstein_distance(d_p, d_t, u_weights=vol_p, v_weights=vol_t))
    else:
        out["size_area_metric"] = float("nan")

    out["matched"] = _matched_grains(pairs, p, t, p_orig, t_orig, spacing, voxel)
    m = out["matched"]
    if m["truth_id"].size:
        out["volume_rel_error_median"] = float(np.median(np.abs(m["volume_rel_error"])))
        out["volume_rel_error_mean"] = float(np.mean(m["volume_rel_error"]))
        out["centroid_error_median"] = float(np.median(m["centroid_error"]))
        for k in ("elongation", "flatness", "sphericity"):
            err = np.abs(m[f"{k}_error"])
            err = err[np.isfinite(err)]  # grains too small to measure are left out
            out[f"{k}_error_median"] = float(np.median(err)) if err.size else float("nan")
    else:
        out["volume_rel_error_median"] = out["volume_rel_error_mean"] = float("nan")
        out["centroid_error_median"] = float("nan")
        for k in ("elongation", "flatness", "sphericity"):
            out[f"{k}_error_median"] = float("nan")
    return out


def _matched_grains(pairs, p, t, p_orig, t_orig, spacing, voxel):
    keep = pairs["iou"] > 0.5
    rows, cols = pairs["pred"][keep], pairs["truth"][keep]
    order = np.argsort(cols)
    rows, cols = rows[order], cols[order]
    if rows.size:
        c_p = np.asarray(ndimage.center_of_mass(np.ones(p.shape, np.uint8), p, rows))
        c_t = np.asarray(ndimage.center_of_mass(np.ones(t.shape, np.uint8), t, cols))
        centroid_error = np.linalg.norm((c_p - c_t) * spacing, axis=1)
    else:
        centroid_error = np.zeros(0)
    v_p = pairs["size_pred"][rows] * voxel
    v_t = pairs["size_truth"][cols] * voxel
    return {
        "truth_id": t_orig[cols],
        "pred_id": p_orig[rows],
        "iou": pairs["iou"][keep][order],
        "volume_truth": v_t.astype(np.float64),
        "volume_pred": v_p.astype(np.float64),
        "volume_rel_error": (v_p / v_t - 1.0) if rows.size else np.zeros(0),
        "centroid_error": centroid_error,
        **_shape_errors(p, t, rows, cols, spacing),
    }


def grain_shape_measures(labels, ids, spacing=1.0) -> dict:
    """Elongation, flatness and sphericity of the grains ``ids`` of a label volume (module notes).

    Returns
    -------
    dict of str -> ndarray, shape (len(ids),)
    """
    labels = np.asarray(labels)
    spacing = check_spacing(spacing)
    boxes = ndimage.find_objects(labels)
    out = {k: np.full(len(ids), np.nan) for k in ("elongation", "flatness", "sphericity")}
    for n, i in enumerate(ids):
        box = boxes[int(i) - 1] if int(i) - 1 < len(boxes) else None
        if box is None:
            continue
        mask = np.pad(labels[box] == i, 2)
        idx = np.argwhere(mask) * spacing
        if len(idx) < 4:
            continue
        cov = np.cov(idx.T, bias=True) + np.diag(spacing**2 / 12.0)
        l1, l2, l3 = np.sort(np.linalg.eigvalsh(cov))[::-1]
        out["elongation"][n] = np.sqrt(l2 / l1)
        out["flatness"][n] = np.sqrt(l3 / l2)
        smooth = ndimage.gaussian_filter(mask.astype(np.float64), 0.7)
        if smooth.max() <= 0.5:  # a grain of a few voxels has no resolvable surface
            continue
        verts, faces, _, _ = marching_cubes(smooth, 0.5, spacing=tuple(spacing))
        volume = mask.sum() * float(np.prod(spacing))
        out["sphericity"][n] = np.pi ** (1 / 3) * (6 * volume) ** (2 / 3) / mesh_surface_area(verts, faces)
    return out


def _shape_errors(p, t, rows, cols, spacing) -> dict:
    sp, st = grain_shape_measures(p, rows, spacing), grain_shape_measures(t, cols, spacing)
    return {f"{k}_error": sp[k] - st[k] for k in sp}
