"""Curvature terms of a sampled signed distance: how smoothing moves its level sets, and the
compensation of the bias of trilinear interpolation.

Smoothing a field ``phi`` with a kernel of per-axis variances ``v_a`` changes it, to leading
order, by ``1/2 sum_a v_a d2phi/dx_a2`` (the heat equation). For a signed distance that term is
the normal displacement of its level sets: on a convex surface ``d2phi/dx_a2 >= 0``, so the
smoothed field is larger and the surface moves inward, by ``v kappa_mean`` for an isotropic
kernel (``kappa_mean`` the mean curvature, half the sum of the principal curvatures).

Trilinear interpolation acts on a smooth field, on average over a cell, like such a smoothing
with ``v_a = h**2 / 6``: along each axis the linear interpolant exceeds a convex function by
``h**2 t (1 - t) / 2`` times its second derivative, whose mean over the cell (``t`` uniform in
[0, 1]) is ``h**2 / 12``. The trilinear zero set of exact distance samples therefore lies inside
a convex surface by ``h**2 / 12`` times the Laplacian, ``h**2 / (6 R)`` on a sphere of radius R.
Storing ``phi - h**2 / 12 * laplacian(phi)`` instead (:func:`compensate_interpolation`) removes
that bias: the interpolant of the stored values then follows the distance with a residual of zero
mean over each cell (the stored values are, to this order, the L2 projection of the distance onto
the trilinear functions). :func:`smooth_samples` is the inverse, to the same order: the samples of
the smooth field whose trilinear interpolant the stored values are, which is what volume integrals
and refined meshes of a stored grid take.

The second differences are clipped at ``1 / h``: radii of curvature below the grid spacing are not
resolved, and on the medial surface of a body, or along a sharp edge, the distance has a kink whose
second difference is of order ``1 / h``. There the correction is still right on average over a
cell, but its residual is large: the trilinear surface of a sharp edge alternately lies inside and
up to about ``h / 6`` outside it. Inside the body the terms apply down to ``BAND`` spacings below
the surface and fade to zero over ``TAPER`` more, so that the deep interior, where the inscribed
radius is read and the medial surface has its kinks, keeps the plain distance; outside they apply
everywhere (there the correction of a convex body lowers the values, which keeps them a lower
bound of the distance).
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError

#: Per-axis variance, in squared grid spacings, of the smoothing that trilinear interpolation
#: applies on average over a cell.
TRILINEAR_VARIANCE = 1.0 / 6.0

#: Depth below the zero level, in grid spacings, down to which the terms apply in full.
BAND = 2.0

#: Depth range, in grid spacings, over which they then fade linearly to zero.
TAPER = 2.0


def second_differences(phi: np.ndarray, spacing: float) -> np.ndarray:
    """Central second differences of a grid along each axis, clipped at ``1 / spacing``.

    Parameters
    ----------
    phi : ndarray, shape (nx, ny, nz)
        Samples at the nodes of an isotropic grid (length units).
    spacing : float
        Grid spacing ``h`` (length units).

    Returns
    -------
    ndarray, shape (3, nx, ny, nz), float64
        ``(phi[i+1] - 2 phi[i] + phi[i-1]) / h**2`` along x, y, z (1 / length); 0 on the two
        faces of the grid normal to that axis.
    """
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim != 3:
        raise ShapeError(f"phi must be a 3-D grid; got shape {phi.shape}")
    out = np.zeros((3,) + phi.shape)
    inner = slice(1, -1)
    for a in range(3):
        centre = [slice(None)] * 3
        centre[a] = inner
        plus, minus = list(centre), list(centre)
        plus[a], minus[a] = slice(2, None), slice(None, -2)
        out[a][tuple(centre)] = phi[tuple(plus)] - 2.0 * phi[tuple(centre)] + phi[tuple(minus)]
    out /= spacing**2
    return np.clip(out, -1.0 / spacing, 1.0 / spacing, out=out)


def band_weight(phi: np.ndarray, spacing: float) -> np.ndarray:
    """Weight of the curvature terms at each node: 1 outside the body and down to ``BAND``
    spacings below its surface, falling linearly to 0 over the next ``TAPER`` spacings."""
    return np.clip((np.asarray(phi, dtype=np.float64) / spacing + BAND + TAPER) / TAPER, 0.0, 1.0)


def curvature_shift(phi: np.ndarray, spacing: float, variances) -> np.ndarray:
    """Change of a signed distance under a smoothing of per-axis ``variances``, near its surface.

    Parameters
    ----------
    phi : ndarray, shape (nx, ny, nz)
        Signed distance at the nodes of an isotropic grid (length units, negative inside).
    spacing : float
        Grid spacing (length units).
    variances : float or sequence of 3 floats
        Variance of the smoothing kernel along x, y, z (length^2).

    Returns
    -------
    ndarray, shape (nx, ny, nz), float64
        ``1/2 sum_a v_a d2phi/dx_a2`` (length) times :func:`band_weight`: the distance by which
        the smoothing moves the level sets inward (positive on convex surfaces).
    """
    v = np.broadcast_to(np.asarray(variances, dtype=np.float64), (3,))
    d2 = second_differences(phi, spacing)
    return 0.5 * np.tensordot(v, d2, axes=1) * band_weight(phi, spacing)


def compensate_interpolation(distance: np.ndarray, spacing: float) -> np.ndarray:
    """Grid values whose trilinear interpolant follows ``distance`` without curvature bias.

    ``distance - h**2 / 12 * laplacian(distance)`` near the surface (float64, same shape): the
    trilinear zero set of the result lies on the surface of ``distance`` up to a residual of zero
    mean over each cell, instead of ``h**2 / 12 * laplacian`` inside it.
    """
    return np.asarray(distance, dtype=np.float64) - curvature_shift(distance, spacing, TRILINEAR_VARIANCE * spacing**2)


def smooth_samples(stored: np.ndarray, spacing: float) -> np.ndarray:
    """Samples of the smooth field that the trilinear interpolant of ``stored`` follows.

    The inverse of :func:`compensate_interpolation` to leading order,
    ``stored + h**2 / 12 * laplacian(stored)`` near the surface (float64, same shape). For grids
    built by the :class:`lsdem.LevelSet` constructors this is the signed distance itself; for a
    grid of plain distance samples it is the distance of the body that trilinear interpolation
    actually represents (``h**2 / 12`` times the Laplacian inside a convex surface).
    """
    return np.asarray(stored, dtype=np.float64) + curvature_shift(stored, spacing, TRILINEAR_VARIANCE * spacing**2)
