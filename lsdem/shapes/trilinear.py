"""Numba kernels: trilinear phi and grad phi of a level-set grid stored in a flat buffer.

Grids are float32 arrays of shape (nx, ny, nz) in C order, flattened into one buffer (a single
grid, or every grid of a packed library at its offset). Node (i, j, k) sits at
``origin + (i, j, k) * h``. The engine calls :func:`phi_grad_at` directly; :func:`evaluate_points`
is the vectorised kernel behind :meth:`lsdem.LevelSet.evaluate`.

Outside the grid box the value is ``sqrt(phi_c**2 + d**2)``, with ``p_c`` the nearest point of
the box, ``phi_c = phi(p_c)`` and ``d = |p - p_c|``. Because the body lies inside the box and
``p_c`` is the projection of ``p`` onto a convex set, the true distance from ``p`` to the body is at
least ``sqrt(D_c**2 + d**2)`` with ``D_c`` the true distance at ``p_c``: outside the grid phi is a
lower bound of the distance up to the interpolation error of ``phi_c`` on the box face (below
0.03 h for the default padding of 3 nodes, and vanishing relative to ``d`` far away), so a
rejection test "phi > r + margin" remains a proof and a contact is never missed for lack of grid.
The gradient returned there is the exact gradient of that expression (length at most 1, unit
where ``phi_c`` varies slowly, always pointing away from the box).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..jit import variant


@nb.njit(cache=True, nogil=True)
def _inside(phi, off, nx, ny, nz, u, v, w):
    """Trilinear value and index-space gradient at grid coordinates (u, v, w) within the box."""
    # u, v, w >= 0 here, so truncation is the floor, and 1.5x cheaper than math.floor; the clamps
    # keep the cell index in the grid whatever the input (a NaN position included)
    i = min(max(int(u), 0), nx - 2)
    j = min(max(int(v), 0), ny - 2)
    k = min(max(int(w), 0), nz - 2)
    tx = u - i
    ty = v - j
    tz = w - k
    sy = nz
    sx = ny * nz
    b = off + i * sx + j * sy + k
    c000 = phi[b]
    c001 = phi[b + 1]
    c010 = phi[b + sy]
    c011 = phi[b + sy + 1]
    c100 = phi[b + sx]
    c101 = phi[b + sx + 1]
    c110 = phi[b + sx + sy]
    c111 = phi[b + sx + sy + 1]
    # interpolate along z first, then y, then x; reuse the partial sums for the gradient
    c00 = c000 + (c001 - c000) * tz
    c01 = c010 + (c011 - c010) * tz
    c10 = c100 + (c101 - c100) * tz
    c11 = c110 + (c111 - c110) * tz
    c0 = c00 + (c01 - c00) * ty
    c1 = c10 + (c11 - c10) * ty
    value = c0 + (c1 - c0) * tx
    du = c1 - c0
    dv = (c01 - c00) * (1.0 - tx) + (c11 - c10) * tx
    d00 = c001 - c000
    d01 = c011 - c010
    d10 = c101 - c100
    d11 = c111 - c110
    d0 = d00 + (d01 - d00) * ty
    d1 = d10 + (d11 - d10) * ty
    dw = d0 + (d1 - d0) * tx
    return value, du, dv, dw


@nb.njit(cache=True, nogil=True)
def phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z):
    """phi and grad phi at one point (x, y, z) of a grid stored at ``phi[off:]``.

    Returns
    -------
    (phi, gx, gy, gz) : floats
        Signed distance (length units) and its gradient (dimensionless).
    """
    inv_h = 1.0 / h
    u = (x - ox) * inv_h
    v = (y - oy) * inv_h
    w = (z - oz) * inv_h
    ux = min(max(u, 0.0), nx - 1.0)
    vy = min(max(v, 0.0), ny - 1.0)
    wz = min(max(w, 0.0), nz - 1.0)
    value, du, dv, dw = _inside(phi, off, nx, ny, nz, ux, vy, wz)
    gx = du * inv_h
    gy = dv * inv_h
    gz = dw * inv_h
    if ux == u and vy == v and wz == w:
        return value, gx, gy, gz
    # outside the box: lower bound sqrt(phi_c^2 + d^2) and its exact gradient
    ex = (u - ux) * h
    ey = (v - vy) * h
    ez = (w - wz) * h
    pc = max(value, 0.0)
    out = math.sqrt(pc * pc + ex * ex + ey * ey + ez * ez)
    if out <= 0.0:
        return value, gx, gy, gz
    # along a clamped axis p_c does not move with p, so phi_c contributes nothing there
    tx = 0.0 if ex != 0.0 else gx
    ty = 0.0 if ey != 0.0 else gy
    tz = 0.0 if ez != 0.0 else gz
    inv = 1.0 / out
    return out, (pc * tx + ex) * inv, (pc * ty + ey) * inv, (pc * tz + ez) * inv


def _evaluate_points(phi, off, nx, ny, nz, ox, oy, oz, h, points, out_phi, out_grad):
    """Fill ``out_phi[n]`` and ``out_grad[n, 3]`` at ``points[n, 3]`` (preallocated outputs;
    each point independent, so the parallel variant has no races)."""
    for n in nb.prange(points.shape[0]):
        value, gx, gy, gz = phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, points[n, 0], points[n, 1], points[n, 2])
        out_phi[n] = value
        out_grad[n, 0] = gx
        out_grad[n, 1] = gy
        out_grad[n, 2] = gz


#: :func:`_evaluate_points` on the calling thread.
evaluate_points = nb.njit(cache=True, nogil=True)(variant(_evaluate_points, "evaluate_points"))
#: :func:`_evaluate_points` multi-threaded.
evaluate_points_parallel = nb.njit(cache=True, nogil=True, parallel=True)(
    variant(_evaluate_points, "evaluate_points_parallel")
)


def evaluate_flat(phi_flat, offset, dims, origin, spacing, points, parallel=False):
    """Python entry: evaluate one grid of a flat buffer at ``points`` (n, 3) float64."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    out_phi = np.empty(points.shape[0], dtype=np.float64)
    out_grad = np.empty((points.shape[0], 3), dtype=np.float64)
    kernel = evaluate_points_parallel if parallel else evaluate_points
    kernel(
        phi_flat,
        int(offset),
        int(dims[0]),
        int(dims[1]),
        int(dims[2]),
        float(origin[0]),
        float(origin[1]),
        float(origin[2]),
        float(spacing),
        points,
        out_phi,
        out_grad,
    )
    return out_phi, out_grad


@nb.njit(cache=True, nogil=True)
def phi_grad_central_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z):
    """Gradient of the interpolated phi at (x, y, z) by central differences over one grid spacing.

    ``(phi(p + h/2 e_a) - phi(p - h/2 e_a)) / h`` along each axis, from six evaluations of
    :func:`phi_grad_at`. Inside a cell the trilinear gradient of :func:`phi_grad_at` is one-sided
    (biased by about h / 2R next to grid lines on a sphere of radius R); the central difference
    is second order and continuous across cells, which suits a single contact normal.

    Returns
    -------
    (gx, gy, gz) : floats
        Unnormalised gradient times ``h`` (the raw differences; divide by ``h`` for the
        gradient, or normalise for a direction).
    """
    e = 0.5 * h
    gx = (
        phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x + e, y, z)[0]
        - phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x - e, y, z)[0]
    )
    gy = (
        phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y + e, z)[0]
        - phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y - e, z)[0]
    )
    gz = (
        phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z + e)[0]
        - phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z - e)[0]
    )
    return gx, gy, gz
