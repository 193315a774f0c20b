"""A learned contact-detection gate, evaluated by a Numba kernel from plain arrays (no torch).

A surrogate is a small MLP trained (by :mod:`ml.surrogate`) on one particle library to give, for
a candidate pair (A, B), the probability that the exact minimum signed gap
(:func:`lsdem.engine.pair_gap.pair_gap`) is below ``delta * min(R_A, R_B)``, R the bounding radii.
Pairs whose probability is below the calibrated ``threshold`` may skip the exact narrow phase.

Features of the ordered pair (A, B), A's body (principal) frame, ``F_in = 13 + 2 F_s``
(``s = R_A + R_B``, ``u = r / |r|`` the direction from A to B):

====== ===================================================================================
0-2    ``r = R_A^T (x_B - x_A) / s``: B's centre, scaled by the sum of the radii
3      ``|r|``
4-9    the 6-D rotation representation of ``Q = R_A^T R_B``: its first two columns,
       ``Q[0, 0], Q[1, 0], Q[2, 0], Q[0, 1], Q[1, 1], Q[2, 1]`` (continuous; built from the
       matrix, so the quaternion double cover never enters)
10     ``h_A(u) / s``: the reach of A towards B, ``h(u) = max_k p_k . u`` the support function
       of the shape's nodes (over the vertices of their convex hull, at most 256,
       ``support_points``)
11     ``h_B(-Q^T u) / s``: the reach of B towards A, in B's frame
12     ``(|r| s - h_A - h_B) / min(R_A, R_B)``: the gap of the projections of the two node sets
       on the line of centres (separating-axis estimate of the gap), in the units of ``delta``
13-    ``shape_table[s_A]`` then ``shape_table[s_B]`` (F_s columns each: per-shape descriptors and
       a learned embedding, already standardised)
====== ===================================================================================

The input is standardised, ``z = (x - feature_mean) / feature_std``, and passed through the
layers ``h_{k+1} = relu(W_k h_k + b_k)`` (no relu after the last layer, whose single output is a
logit). Symmetry in (A, B) is exact by construction: the logit of a pair is the mean of the
logits of (A, B) and (B, A), and the probability is its logistic sigmoid.

File layout (npz, ``layout_version`` 1; written by :func:`ml.surrogate.export_surrogate`):

``layout_version`` int; ``n_layers`` int L; ``W0 .. W{L-1}`` float64 (out, in); ``b0 .. b{L-1}``
float64 (out,); ``activation`` str ("relu"); ``shape_table`` float64 (n_shapes, F_s);
``bounding_radius`` float64 (n_shapes,); ``support_start`` int64 (n_shapes + 1,) and
``support_points`` float64 (M, 3): CSR convex-hull vertices of each shape's nodes (body frame, m);
``feature_mean``, ``feature_std`` float64 (F_in,);
``threshold`` float; ``delta`` float (fraction of the smaller bounding radius);
``library_fingerprint`` str; ``lsdem_version`` str; ``metadata`` str (JSON: training
provenance and validation metrics).
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np

from ..errors import SurrogateError
from ..npz import read_npz
from ..shapes.packed import PackedLibrary

#: Version of the npz layout this module reads.
LAYOUT_VERSION = 1
#: Pose features before the two shape-table rows.
N_POSE = 13
ACTIVATIONS = ("relu",)


def library_fingerprint(packed: PackedLibrary) -> str:
    """A stable hash (hex, 32 characters) of a packed library's shapes: count, grids, nodes.

    Two libraries with the same fingerprint give the surrogate the same geometry; any change of a
    grid value, grid placement, node or bounding radius changes it.
    """
    h = hashlib.sha256()
    h.update(np.int64(packed.n_shapes).tobytes())
    for name in ("grid_dims", "grid_origin", "grid_spacing", "phi", "node_start", "nodes", "bounding_radius"):
        a = np.ascontiguousarray(getattr(packed, name))
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(np.asarray(a.shape, dtype=np.int64).tobytes())
        h.update(a.tobytes())
    if np.any(packed.sphere_radius):  # analytic spheres (libraries without any hash as before)
        h.update(b"sphere_radius")
        h.update(np.ascontiguousarray(packed.sphere_radius).tobytes())
    return h.hexdigest()[:32]


def shape_support(packed: PackedLibrary, max_points: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Support points of every shape, in CSR form (body frame): the vertices of the convex hull of
    its nodes, thinned to ``max_points`` by farthest-point sampling.

    The support function ``max_k p_k . u`` of the hull vertices is that of all the nodes; a
    thinned set underestimates it by about ``d^2 / 2R``, d the spacing of the kept points (a
    feature of the surrogate, not a proof; thinning the 180 hull vertices of the sample grains to
    48 or 96 lowered the skipped fraction at zero calibration misses from 39 % to 31 % and 34 %).

    Returns
    -------
    support_start : ndarray, shape (n_shapes + 1,), int64
    support_points : ndarray, shape (M, 3)
    """
    from scipy.spatial import ConvexHull, QhullError

    start, points = [0], []
    for s in range(packed.n_shapes):
        p = packed.nodes_of(s)
        try:
            keep = np.sort(ConvexHull(p).vertices)
        except (QhullError, ValueError):  # flat or tiny node sets: keep them all
            keep = np.arange(len(p))
        q = p[keep]
        if len(q) > max_points:
            # farthest-point sampling from the point farthest from the centre (deterministic)
            chosen = [int(np.argmax((q**2).sum(axis=1)))]
            dist = ((q - q[chosen[0]]) ** 2).sum(axis=1)
            while len(chosen) < max_points:
                k = int(np.argmax(dist))
                chosen.append(k)
                dist = np.minimum(dist, ((q - q[k]) ** 2).sum(axis=1))
            q = q[np.sort(chosen)]
        points.append(q)
        start.append(start[-1] + len(q))
    return np.asarray(start, dtype=np.int64), np.ascontiguousarray(np.concatenate(points), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Surrogate:
    """A loaded surrogate: the MLP as plain arrays and what it was calibrated for.

    Attributes
    ----------
    weights : tuple of ndarray
        ``W_k`` (out, in), float64, k = 0 .. L-1.
    biases : tuple of ndarray
        ``b_k`` (out,), float64.
    shape_table : ndarray, shape (n_shapes, F_s)
    bounding_radius : ndarray, shape (n_shapes,)
        Bounding radii of the training library (m), for the position scaling.
    support_start : ndarray, shape (n_shapes + 1,), int64
    support_points : ndarray, shape (M, 3)
        :func:`shape_support` of the training library (m).
    feature_mean, feature_std : ndarray, shape (F_in,)
    threshold : float
        Pairs with probability below it are called safe.
    delta : float
        The margin, as a fraction of the smaller bounding radius of the pair.
    library_fingerprint : str
    lsdem_version : str
    metadata : dict
        Training provenance and validation metrics.
    """

    weights: tuple
    biases: tuple
    shape_table: np.ndarray
    bounding_radius: np.ndarray
    support_start: np.ndarray
    support_points: np.ndarray
    feature_mean: np.ndarray
    feature_std: np.ndarray
    threshold: float
    delta: float
    library_fingerprint: str
    lsdem_version: str
    metadata: dict = field(default_factory=dict)

    @property
    def n_inputs(self) -> int:
        return int(self.feature_mean.shape[0])

    @property
    def n_shapes(self) -> int:
        return int(self.shape_table.shape[0])


def gate_arrays(sur: Surrogate) -> tuple:
    """The arrays :func:`gate_kernel` takes before the pair data, in order.

    The first layer is split: its pose columns, with the standardisation folded in
    (``W0[:, :13] / std``, ``b0 - W0[:, :13] @ (mean / std)``), and per shape the products of its
    table columns with the standardised table rows of A and of B, computed once here instead of
    for every pair.

    Returns
    -------
    (radius (S,), support_start (S + 1,) int64, support_points (M, 3),
     w_pose (H_1, 13), b_pose (H_1,), proj_a (S, H_1), proj_b (S, H_1),
     weights (total,), w_offset (L,) int64, biases (total_b,), b_offset (L,) int64,
     sizes (L,) int64: the widths ``[H_1, ..., 1]`` after the first layer)
    """
    w0 = np.asarray(sur.weights[0], dtype=np.float64)
    b0 = np.asarray(sur.biases[0], dtype=np.float64)
    mean = np.asarray(sur.feature_mean, dtype=np.float64)
    std = np.asarray(sur.feature_std, dtype=np.float64)
    fs = sur.shape_table.shape[1]
    pose = slice(0, N_POSE)
    cols_a = slice(N_POSE, N_POSE + fs)
    cols_b = slice(N_POSE + fs, N_POSE + 2 * fs)
    w_pose = w0[:, pose] / std[pose]
    b_pose = b0 - w_pose @ mean[pose]
    table = np.asarray(sur.shape_table, dtype=np.float64)
    proj_a = ((table - mean[cols_a]) / std[cols_a]) @ w0[:, cols_a].T
    proj_b = ((table - mean[cols_b]) / std[cols_b]) @ w0[:, cols_b].T
    rest_w = sur.weights[1:]
    rest_b = sur.biases[1:]
    sizes = [w0.shape[0]] + [w.shape[0] for w in rest_w]
    w_off = np.concatenate([[0], np.cumsum([w.size for w in rest_w])]).astype(np.int64)[: len(sizes)]
    b_off = np.concatenate([[0], np.cumsum([b.size for b in rest_b])]).astype(np.int64)[: len(sizes)]
    weights = np.concatenate([np.ascontiguousarray(w, dtype=np.float64).ravel() for w in rest_w] + [np.zeros(0)])
    biases = np.concatenate([np.ascontiguousarray(b, dtype=np.float64) for b in rest_b] + [np.zeros(0)])
    c = np.ascontiguousarray
    return (
        c(sur.bounding_radius, dtype=np.float64),
        c(sur.support_start, dtype=np.int64),
        c(sur.support_points, dtype=np.float64),
        c(w_pose),
        c(b_pose),
        c(proj_a),
        c(proj_b),
        weights,
        w_off,
        biases,
        b_off,
        np.asarray(sizes, dtype=np.int64),
    )


@nb.njit(cache=True, inline="always")
def _reach(start, points, s, u0, u1, u2):
    """Support function of shape ``s`` along the body-frame direction u: ``max_k p_k . u``."""
    best = -np.inf
    for k in range(start[s], start[s + 1]):
        v = points[k, 0] * u0 + points[k, 1] * u1 + points[k, 2] * u2
        if v > best:
            best = v
    return best


@nb.njit(cache=True)
def _logit(w_pose, b_pose, proj_a, proj_b, weights, w_off, biases, b_off, sizes, x, sa, sb, h0, h1):
    """Logit of an ordered pair from its 13 raw pose features ``x``; ``h0``, ``h1`` scratch."""
    n_pose = x.shape[0]
    n1 = sizes[0]
    n_layers = sizes.shape[0]
    for o in range(n1):
        acc = b_pose[o] + proj_a[sa, o] + proj_b[sb, o]
        for i in range(n_pose):
            acc += w_pose[o, i] * x[i]
        if n_layers > 1 and acc < 0.0:
            acc = 0.0
        h0[o] = acc
    src = h0
    dst = h1
    for layer in range(1, n_layers):
        n_in = sizes[layer - 1]
        n_out = sizes[layer]
        w0 = w_off[layer - 1]
        bo = b_off[layer - 1]
        last = layer == n_layers - 1
        for o in range(n_out):
            acc = biases[bo + o]
            row = w0 + o * n_in
            for i in range(n_in):
                acc += weights[row + i] * src[i]
            if not last and acc < 0.0:
                acc = 0.0
            dst[o] = acc
        src, dst = dst, src
    return src[0]


@nb.njit(cache=True)
def _pose_pair(radius, sup_start, sup_points, xa, Ra, xb, Rb, sa, sb, fab, fba):
    """The 13 pose features of (a, b) into ``fab`` and of (b, a) into ``fba``.

    The support values are shared: the reach of a towards b is the same in both orders.
    """
    s = radius[sa] + radius[sb]
    inv = 1.0 / s
    rmin = min(radius[sa], radius[sb])
    dx, dy, dz = xb[0] - xa[0], xb[1] - xa[1], xb[2] - xa[2]
    # r = Ra^T (xb - xa) / s and r' = Rb^T (xa - xb) / s
    for k in range(3):
        fab[k] = (Ra[0, k] * dx + Ra[1, k] * dy + Ra[2, k] * dz) * inv
        fba[k] = -(Rb[0, k] * dx + Rb[1, k] * dy + Rb[2, k] * dz) * inv
    norm = math.sqrt(fab[0] * fab[0] + fab[1] * fab[1] + fab[2] * fab[2])
    fab[3] = norm
    fba[3] = norm
    # first two columns of Q = Ra^T Rb and of Q^T = Rb^T Ra
    for c in range(2):
        for r in range(3):
            fab[4 + 3 * c + r] = Ra[0, r] * Rb[0, c] + Ra[1, r] * Rb[1, c] + Ra[2, r] * Rb[2, c]
            fba[4 + 3 * c + r] = Rb[0, r] * Ra[0, c] + Rb[1, r] * Ra[1, c] + Rb[2, r] * Ra[2, c]
    if norm > 0.0:
        ua0, ua1, ua2 = fab[0] / norm, fab[1] / norm, fab[2] / norm
        ub0, ub1, ub2 = fba[0] / norm, fba[1] / norm, fba[2] / norm
    else:  # coincident centres: any direction, the same one seen from both bodies
        ua0, ua1, ua2 = 1.0, 0.0, 0.0
        ub0 = -(Rb[0, 0] * Ra[0, 0] + Rb[1, 0] * Ra[1, 0] + Rb[2, 0] * Ra[2, 0])
        ub1 = -(Rb[0, 1] * Ra[0, 0] + Rb[1, 1] * Ra[1, 0] + Rb[2, 1] * Ra[2, 0])
        ub2 = -(Rb[0, 2] * Ra[0, 0] + Rb[1, 2] * Ra[1, 0] + Rb[2, 2] * Ra[2, 0])
    ha = _reach(sup_start, sup_points, sa, ua0, ua1, ua2)
    hb = _reach(sup_start, sup_points, sb, ub0, ub1, ub2)
    sep = (norm * s - ha - hb) / rmin
    fab[10] = ha * inv
    fab[11] = hb * inv
    fab[12] = sep
    fba[10] = hb * inv
    fba[11] = ha * inv
    fba[12] = sep


@nb.njit(cache=True)
def gate_kernel(
    radius,
    sup_start,
    sup_points,
    w_pose,
    b_pose,
    proj_a,
    proj_b,
    weights,
    w_off,
    biases,
    b_off,
    sizes,
    position,
    rot,
    shape_id,
    pair_i,
    pair_j,
    exact,
    out,
):
    """P(gap < delta) of every candidate pair (the surrogate gate).

    Parameters
    ----------
    radius .. sizes : the arrays of :func:`gate_arrays`.
    position : (N, 3) centres of mass, world frame (m).
    rot : (N, 3, 3) body-to-world rotation matrices (``Simulation.rot``).
    shape_id : (N,) int64.
    pair_i, pair_j : (P,) int64; ``pair_j >= N`` is a wall.
    exact : (P,) bool: pairs forced to the exact check, not evaluated.
    out : (P,) float64, written: the probability, or 1.0 for walls, forced pairs and shapes
        outside the surrogate's table (so that they all go to the exact check).
    """
    n = position.shape[0]
    n_shapes = radius.shape[0]
    width = 1
    for k in range(sizes.shape[0]):
        width = max(width, sizes[k])
    h0 = np.empty(width)
    h1 = np.empty(width)
    fab = np.empty(N_POSE)
    fba = np.empty(N_POSE)
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        if exact[p] or j >= n:
            out[p] = 1.0
            continue
        si = shape_id[i]
        sj = shape_id[j]
        if si < 0 or sj < 0 or si >= n_shapes or sj >= n_shapes:
            out[p] = 1.0
            continue
        _pose_pair(radius, sup_start, sup_points, position[i], rot[i], position[j], rot[j], si, sj, fab, fba)
        lab = _logit(w_pose, b_pose, proj_a, proj_b, weights, w_off, biases, b_off, sizes, fab, si, sj, h0, h1)
        lba = _logit(w_pose, b_pose, proj_a, proj_b, weights, w_off, biases, b_off, sizes, fba, sj, si, h0, h1)
        z = 0.5 * (lab + lba)
        # logistic sigmoid, overflow-safe on both sides
        if z >= 0.0:
            out[p] = 1.0 / (1.0 + math.exp(-z))
        else:
            e = math.exp(z)
            out[p] = e / (1.0 + e)


def gate_probabilities(sur: Surrogate, position, rot, shape_id, pair_i, pair_j, exact=None) -> np.ndarray:
    """P(gap < delta) of candidate pairs (1.0 for walls and pairs in ``exact``).

    Parameters
    ----------
    sur : Surrogate
    position : array_like, shape (N, 3)
    rot : array_like, shape (N, 3, 3)
        Body-to-world rotation matrices.
    shape_id : array_like, shape (N,), int
    pair_i, pair_j : array_like, shape (P,), int
        ``pair_j >= N`` is a wall.
    exact : array_like, shape (P,), bool, optional
        Pairs forced to the exact check.

    Returns
    -------
    ndarray, shape (P,)
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    n = position.shape[0] if position.ndim == 2 else -1
    if position.shape != (n, 3):
        raise SurrogateError(f"position must have shape (N, 3); got {position.shape}")
    rot = np.ascontiguousarray(rot, dtype=np.float64)
    if rot.shape != (n, 3, 3):
        raise SurrogateError(f"rot must have shape ({n}, 3, 3); got {rot.shape}")
    shape_id = np.ascontiguousarray(shape_id, dtype=np.int64)
    if shape_id.shape != (n,):
        raise SurrogateError(f"shape_id must have shape ({n},); got {shape_id.shape}")
    pair_i = np.ascontiguousarray(pair_i, dtype=np.int64).reshape(-1)
    pair_j = np.ascontiguousarray(pair_j, dtype=np.int64).reshape(-1)
    if pair_j.shape != pair_i.shape:
        raise SurrogateError(f"pair_i and pair_j differ in length ({len(pair_i)}, {len(pair_j)})")
    if len(pair_i) and (pair_i.min() < 0 or pair_i.max() >= n or pair_j.min() < 0):
        raise SurrogateError(f"pair_i must index particles [0, {n}) and pair_j be >= 0")
    if exact is None:
        exact = np.zeros(len(pair_i), dtype=np.bool_)
    exact = np.ascontiguousarray(exact, dtype=np.bool_)
    if exact.shape != pair_i.shape:
        raise SurrogateError(f"exact must have shape {pair_i.shape}; got {exact.shape}")
    out = np.empty(len(pair_i))
    gate_kernel(*gate_arrays(sur), position, rot, shape_id, pair_i, pair_j, exact, out)
    return out


# ---------------------------------------------------------------------------- files


def save_surrogate(path, sur: Surrogate) -> Path:
    """Write ``sur`` in the npz layout of this module (atomically)."""
    from ..atomic import atomic_path

    path = Path(path)
    arrays = {
        "layout_version": np.int64(LAYOUT_VERSION),
        "n_layers": np.int64(len(sur.weights)),
        "activation": np.str_("relu"),
        "shape_table": np.asarray(sur.shape_table, np.float64),
        "bounding_radius": np.asarray(sur.bounding_radius, np.float64),
        "support_start": np.asarray(sur.support_start, np.int64),
        "support_points": np.asarray(sur.support_points, np.float64),
        "feature_mean": np.asarray(sur.feature_mean, np.float64),
        "feature_std": np.asarray(sur.feature_std, np.float64),
        "threshold": np.float64(sur.threshold),
        "delta": np.float64(sur.delta),
        "library_fingerprint": np.str_(sur.library_fingerprint),
        "lsdem_version": np.str_(sur.lsdem_version),
        "metadata": np.str_(json.dumps(sur.metadata, sort_keys=True)),
    }
    for k, (w, b) in enumerate(zip(sur.weights, sur.biases)):
        arrays[f"W{k}"] = np.asarray(w, np.float64)
        arrays[f"b{k}"] = np.asarray(b, np.float64)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def _field(path, data, name, kind="array"):
    if name not in data:
        raise SurrogateError(
            f"{path}: field '{name}' is missing (not a surrogate file of layout v{LAYOUT_VERSION}, or truncated)"
        )
    value = data[name]
    if kind == "str":
        if value.ndim != 0 or value.dtype.kind not in "US":
            raise SurrogateError(f"{path}: field '{name}' must be a string")
        return str(value)
    if kind in ("int", "float"):
        if value.ndim != 0 or value.dtype.kind not in "iuf":
            raise SurrogateError(f"{path}: field '{name}' must be a number; got an array of shape {value.shape}")
        v = float(value)
        if not math.isfinite(v):
            raise SurrogateError(f"{path}: field '{name}' is not finite")
        return int(v) if kind == "int" else v
    if value.dtype.kind not in "iuf":
        raise SurrogateError(f"{path}: field '{name}' must hold numbers; got dtype {value.dtype}")
    value = np.ascontiguousarray(value, dtype=np.float64)
    if not np.all(np.isfinite(value)):
        raise SurrogateError(f"{path}: field '{name}' holds NaN or infinite values")
    return value


def load_surrogate(path, packed: PackedLibrary) -> Surrogate:
    """Read a surrogate file and check it against the library it will gate.

    Parameters
    ----------
    path : str or Path
        npz written by :func:`ml.surrogate.export_surrogate`.
    packed : PackedLibrary
        The library of the simulation.

    Raises
    ------
    SurrogateError
        Naming the file and the field: missing or corrupt file, another layout version, array
        shapes that do not match the kernel's layout, a shape count or library fingerprint
        that differs from ``packed`` (trained on another library).

    Warns
    -----
    RuntimeWarning
        When the file was made by another lsdem version.
    """
    from .. import __version__

    path = Path(path)
    data = read_npz(path, SurrogateError, "surrogate file")
    version = _field(path, data, "layout_version", "int")
    if version != LAYOUT_VERSION:
        raise SurrogateError(
            f"{path}: field 'layout_version' is {version}; this lsdem reads layout "
            f"v{LAYOUT_VERSION}: re-export the surrogate"
        )
    activation = _field(path, data, "activation", "str")
    if activation not in ACTIVATIONS:
        raise SurrogateError(f"{path}: field 'activation' is {activation!r}; the kernel supports {ACTIVATIONS}")
    n_layers = _field(path, data, "n_layers", "int")
    if n_layers < 1:
        raise SurrogateError(f"{path}: field 'n_layers' must be >= 1; got {n_layers}")
    table = _field(path, data, "shape_table")
    if table.ndim != 2:
        raise SurrogateError(f"{path}: field 'shape_table' must be 2-D (n_shapes, F_s); got shape {table.shape}")
    n_in = N_POSE + 2 * table.shape[1]
    weights, biases = [], []
    width = n_in
    for k in range(n_layers):
        w = _field(path, data, f"W{k}")
        b = _field(path, data, f"b{k}")
        if w.ndim != 2 or w.shape[1] != width:
            raise SurrogateError(f"{path}: field 'W{k}' has shape {w.shape}; the layout needs (out, {width})")
        if b.shape != (w.shape[0],):
            raise SurrogateError(f"{path}: field 'b{k}' has shape {b.shape}; the layout needs ({w.shape[0]},)")
        weights.append(w)
        biases.append(b)
        width = w.shape[0]
    if width != 1:
        raise SurrogateError(f"{path}: field 'W{n_layers - 1}' has {width} outputs; the layout needs one logit")
    extra = sorted(k for k in data if k[:1] in "Wb" and k[1:].isdigit() and int(k[1:]) >= n_layers)
    if extra:
        raise SurrogateError(f"{path}: fields {extra} beyond 'n_layers' = {n_layers}")
    mean = _field(path, data, "feature_mean")
    std = _field(path, data, "feature_std")
    for name, a in (("feature_mean", mean), ("feature_std", std)):
        if a.shape != (n_in,):
            raise SurrogateError(f"{path}: field '{name}' has shape {a.shape}; the layout needs ({n_in},)")
    if np.any(std <= 0):
        raise SurrogateError(f"{path}: field 'feature_std' must be positive")
    radius = _field(path, data, "bounding_radius")
    if radius.shape != (table.shape[0],):
        raise SurrogateError(
            f"{path}: field 'bounding_radius' has shape {radius.shape}; the layout needs "
            f"({table.shape[0]},), one per row of 'shape_table'"
        )
    sup_start = _field(path, data, "support_start")
    sup_points = _field(path, data, "support_points")
    if (
        sup_start.shape != (table.shape[0] + 1,)
        or sup_start[0] != 0
        or np.any(np.diff(sup_start) < 1)
        or np.any(sup_start != np.round(sup_start))
    ):
        raise SurrogateError(
            f"{path}: field 'support_start' must be a CSR pointer of shape ({table.shape[0] + 1},) "
            "starting at 0 with at least one point per shape"
        )
    if sup_points.ndim != 2 or sup_points.shape != (int(sup_start[-1]), 3):
        raise SurrogateError(
            f"{path}: field 'support_points' has shape {sup_points.shape}; the layout needs "
            f"({int(sup_start[-1])}, 3) after 'support_start'"
        )
    sup_start = sup_start.astype(np.int64)
    threshold = _field(path, data, "threshold", "float")
    if not 0.0 <= threshold <= 1.0:
        raise SurrogateError(f"{path}: field 'threshold' = {threshold} is not a probability")
    delta = _field(path, data, "delta", "float")
    if not delta > 0.0:
        raise SurrogateError(f"{path}: field 'delta' = {delta} must be positive")
    fingerprint = _field(path, data, "library_fingerprint", "str")
    trained_version = _field(path, data, "lsdem_version", "str")
    try:
        metadata = json.loads(_field(path, data, "metadata", "str"))
    except json.JSONDecodeError as exc:
        raise SurrogateError(f"{path}: field 'metadata' is not JSON: {exc}") from exc
    if table.shape[0] != packed.n_shapes:
        raise SurrogateError(
            f"{path}: field 'shape_table' has {table.shape[0]} shapes; the simulation's library "
            f"has {packed.n_shapes}: the surrogate was trained on another library"
        )
    mine = library_fingerprint(packed)
    if fingerprint != mine:
        raise SurrogateError(
            f"{path}: field 'library_fingerprint' {fingerprint} differs from the simulation's "
            f"library ({mine}): the surrogate was trained on another library; retrain it"
        )
    if trained_version != __version__:
        warnings.warn(
            f"{path}: surrogate made with lsdem {trained_version}, this is lsdem {__version__}: the exact "
            "narrow phase it imitates may have changed; check it or retrain",
            RuntimeWarning,
            stacklevel=2,
        )
    return Surrogate(
        weights=tuple(weights),
        biases=tuple(biases),
        shape_table=table,
        bounding_radius=radius,
        support_start=sup_start,
        support_points=sup_points,
        feature_mean=mean,
        feature_std=std,
        threshold=threshold,
        delta=delta,
        library_fingerprint=fingerprint,
        lsdem_version=trained_version,
        metadata=metadata,
    )
