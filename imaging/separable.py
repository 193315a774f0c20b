"""Separable Gaussian-derivative filtering in *valid* mode, compiled, for the feature bank.

A 3-D Gaussian filter is three 1-D correlations, one per axis. Here each correlation returns only
the voxels whose whole kernel lies inside its input, so the output is shorter by ``2 r`` along
the filtered axis. A block padded by a halo therefore shrinks pass by pass to its inner region:
the second and third passes never filter halo voxels again, which is what keeps blockwise
features cheap, and one pass along an axis gives several derivative orders from one read of its
input (the Gaussian *jet*). Weights and sums are float32; the kernels are scipy's
(``scipy.ndimage.gaussian_filter1d``: radius ``int(truncate sigma + 0.5)``, normalised Gaussian,
derivatives by the polynomial rule), so results equal scipy's to float32 rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def gaussian_radius(sigma: float, truncate: float) -> int:
    """Kernel radius in voxels, as scipy computes it: ``int(truncate * sigma + 0.5)``."""
    return int(truncate * float(sigma) + 0.5)


def gaussian_kernels(sigma: float, orders, truncate: float) -> np.ndarray:
    """Correlation weights of the Gaussian and its derivatives, shape (len(orders), 2 r + 1), float32.

    Row ``i`` correlated with a signal gives its ``orders[i]``-th derivative smoothed at ``sigma``
    (derivative orders 0, 1, 2 only).
    """
    r = gaussian_radius(sigma, truncate)
    x = np.arange(-r, r + 1, dtype=np.float64)
    phi = np.exp(-0.5 * (x / sigma) ** 2)
    phi /= phi.sum()
    rows = {0: phi, 1: -x / sigma**2 * phi, 2: (x**2 / sigma**4 - 1.0 / sigma**2) * phi}
    if any(o not in rows for o in orders):
        raise ValueError(f"derivative orders must be 0, 1 or 2; got {tuple(orders)}")
    # scipy convolves with the derivative kernel: correlation with it reversed
    return np.stack([rows[o][::-1] for o in orders]).astype(np.float32)


@numba.njit(parallel=True, cache=True)
def _correlate_axis0(src, weights, out):
    m, k = weights.shape
    nz, ny, nx = out.shape[1:]
    for i in numba.prange(nz):
        for c in range(m):
            for j in range(ny):
                for x in range(nx):
                    out[c, i, j, x] = 0.0
            for t in range(k):
                w = weights[c, t]
                if w == 0.0:
                    continue
                for j in range(ny):
                    for x in range(nx):
                        out[c, i, j, x] += w * src[i + t, j, x]


@numba.njit(parallel=True, cache=True)
def _correlate_axis1(src, weights, out):
    m, k = weights.shape
    nz, ny, nx = out.shape[1:]
    for i in numba.prange(nz):
        for j in range(ny):
            for c in range(m):
                for x in range(nx):
                    out[c, i, j, x] = 0.0
                for t in range(k):
                    w = weights[c, t]
                    for x in range(nx):
                        out[c, i, j, x] += w * src[i, j + t, x]


@numba.njit(parallel=True, cache=True)
def _correlate_axis2(src, weights, out):
    m, k = weights.shape
    nz, ny, nx = out.shape[1:]
    for i in numba.prange(nz):
        for j in range(ny):
            for c in range(m):
                for x in range(nx):
                    out[c, i, j, x] = 0.0
                for t in range(k):
                    w = weights[c, t]
                    for x in range(nx):
                        out[c, i, j, x] += w * src[i, j, x + t]


_CORRELATE = (_correlate_axis0, _correlate_axis1, _correlate_axis2)


def correlate_valid(src: np.ndarray, weights: np.ndarray, axis: int) -> np.ndarray:
    """Correlate a volume with several 1-D kernels along one axis, keeping only full windows.

    Parameters
    ----------
    src : ndarray, shape (z, y, x), float32
    weights : ndarray, shape (m, k), float32
        ``m`` kernels of odd length ``k = 2 r + 1``.
    axis : int
        0, 1 or 2.

    Returns
    -------
    ndarray, shape (m, z', y', x'), float32
        ``out[c]`` at index ``i`` along ``axis`` is ``sum_t weights[c, t] * src[i + t]``; the axis is
        ``2 r`` shorter than in `src`.
    """
    src = np.ascontiguousarray(src, dtype=np.float32)
    weights = np.ascontiguousarray(weights, dtype=np.float32)
    k = weights.shape[1]
    if src.shape[axis] < k:
        raise ValueError(f"axis {axis} of length {src.shape[axis]} is shorter than the kernel ({k})")
    shape = list(src.shape)
    shape[axis] -= k - 1
    out = np.empty((weights.shape[0], *shape), dtype=np.float32)
    _CORRELATE[axis](src, weights, out)
    return out


def gaussian_valid(src: np.ndarray, sigma: float, truncate: float) -> np.ndarray:
    """Gaussian smoothing of `src` (z, y, x) in valid mode: every axis ``2 r`` shorter, float32."""
    w = gaussian_kernels(sigma, (0,), truncate)
    out = src
    for axis in range(3):
        out = correlate_valid(out, w, axis)[0]
    return out


#: The ten derivatives of the second-order jet, as orders along (z, y, x).
JET_ORDERS = (
    (0, 0, 0),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (2, 0, 0),
    (0, 2, 0),
    (0, 0, 2),
    (1, 1, 0),
    (1, 0, 1),
    (0, 1, 1),
)


def gaussian_jet(src: np.ndarray, sigma: float, truncate: float, max_order: int = 2) -> dict:
    """Gaussian derivatives of total order at most `max_order` (1 or 2) of `src` (z, y, x), valid mode.

    Returns a dict from orders along (z, y, x) (those of :data:`JET_ORDERS` up to `max_order`) to
    float32 volumes, each ``2 r`` shorter along every axis than `src`. For order 2, nineteen 1-D
    passes where ten separate 3-D filters take thirty: each pass gives every order that a later
    pass needs from one read of its input.
    """
    w = gaussian_kernels(sigma, range(max_order + 1), truncate)
    z = correlate_valid(src, w, 0)  # every order along z
    out = {}
    for oz in range(max_order + 1):
        ny = max_order + 1 - oz  # orders along y still allowed
        zy = correlate_valid(z[oz], w[:ny], 1)
        for oy in range(ny):
            nx = max_order + 1 - oz - oy
            zyx = correlate_valid(zy[oy], w[:nx], 2)
            for ox in range(nx):
                out[(oz, oy, ox)] = zyx[ox]
    return out


@numba.njit(parallel=True, cache=True)
def _eigenvalues_sym3(a11, a22, a33, a12, a13, a23, out):
    flat = a11.size
    third = 2.0 * math.pi / 3.0
    for n in numba.prange(flat):
        q = (a11[n] + a22[n] + a33[n]) / 3.0
        b11, b22, b33 = a11[n] - q, a22[n] - q, a33[n] - q
        x12, x13, x23 = a12[n], a13[n], a23[n]
        p1 = x12 * x12 + x13 * x13 + x23 * x23
        p = math.sqrt((b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1) / 6.0)
        if p > 0.0:
            det = b11 * (b22 * b33 - x23 * x23) - x12 * (x12 * b33 - x23 * x13) + x13 * (x12 * x23 - b22 * x13)
            r = min(max(det / (2.0 * p * p * p), -1.0), 1.0)
            phi = math.acos(r) / 3.0
            e1 = q + 2.0 * p * math.cos(phi)
            e3 = q + 2.0 * p * math.cos(phi + third)
        else:
            e1 = q
            e3 = q
        out[0, n] = e1
        out[1, n] = 3.0 * q - e1 - e3
        out[2, n] = e3


def eigenvalues_sym3(a11, a22, a33, a12, a13, a23) -> np.ndarray:
    """Eigenvalues, descending, of volumes of symmetric 3x3 matrices given by their six entries.

    The closed form of :func:`imaging.features.symmetric_eigenvalues`, compiled and fused (one
    pass, in float64 per voxel), for float32 volumes of one shape. Returns (3, *shape), float32.
    """
    shape = np.shape(a11)
    parts = [np.ascontiguousarray(a, dtype=np.float32).ravel() for a in (a11, a22, a33, a12, a13, a23)]
    out = np.empty((3, parts[0].size), dtype=np.float32)
    _eigenvalues_sym3(*parts, out)
    return out.reshape((3, *shape))
