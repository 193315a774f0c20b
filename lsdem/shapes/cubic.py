"""Numba kernel: a smooth cubic phi and grad phi of a stored level-set grid, for contact points.

Trilinear interpolation (:mod:`lsdem.shapes.trilinear`) of the stored grids follows the signed
distance on average over a cell (the grids are compensated for its bias,
:mod:`lsdem.shapes.curvature`), but not within a cell: on a sphere of radius ``R`` its zero set
ripples by about ``h**2 / (8 R)`` along each axis (0.024 h peak to peak at ``R = 10 h``), and its
gradient jumps across cell faces. A contact point that slides over that surface as a grain rolls
feels the ripple as roughness. The nodes and the rejection tests keep the trilinear kernel (it is
cheap and a bound); the few points per contact that :mod:`lsdem.engine.refine` moves along the
surface take this one.

The kernel is the Mitchell-Netravali cubic with ``B = 1/2, C = 1/4`` (on the line ``B + 2 C = 1``
of second-order filters, halfway between the cubic B-spline, ``B = 1``, and Catmull-Rom, ``B =
0``), separable over the 4 x 4 x 4 nodes around the point. Its second moment is ``h**2 / 6`` at
every point, so, applied to samples of a smooth field, it returns the field plus ``h**2 / 12``
times its Laplacian, with no ripple at that order. The stored values are the field minus exactly
that term, so the kernel of the stored values returns the signed distance itself to third order:
on a sphere of radius ``10 h``, mean error below 1e-5 h and 0.0005 h peak to peak (against 0.024
h trilinear). It is C1: value and gradient are continuous everywhere, the gradient is the exact
derivative of the value.

Where the 4-node stencil leaves the grid (within one node of the box faces, or outside the box)
the trilinear kernel answers instead; a body's surface lies at least the padding (3 nodes) inside.
"""

from __future__ import annotations

import numba as nb

from .trilinear import phi_grad_at


@nb.njit(cache=True, nogil=True, inline="always")
def _weights(t):
    """Weights and their derivatives of the nodes at offsets -1, 0, 1, 2 from the cell's first
    node, at fraction ``t`` in [0, 1] of the cell (kernel ``x^3 - 7/4 x^2 + 5/6`` for ``|x| < 1``,
    ``-x^3/3 + 7/4 x^2 - 3 x + 5/3`` for ``1 <= |x| < 2``)."""
    a = t + 1.0  # distance to node -1, in [1, 2]
    b = t  # node 0, in [0, 1]
    c = 1.0 - t  # node 1, in [0, 1]
    d = 2.0 - t  # node 2, in [1, 2]
    w0 = ((-a / 3.0 + 1.75) * a - 3.0) * a + 5.0 / 3.0
    w1 = (b - 1.75) * b * b + 5.0 / 6.0
    w2 = (c - 1.75) * c * c + 5.0 / 6.0
    w3 = ((-d / 3.0 + 1.75) * d - 3.0) * d + 5.0 / 3.0
    # d/dt: the kernel's derivative, with the sign of d(distance)/dt
    g0 = (-a + 3.5) * a - 3.0
    g1 = (3.0 * b - 3.5) * b
    g2 = -(3.0 * c - 3.5) * c
    g3 = -((-d + 3.5) * d - 3.0)
    return w0, w1, w2, w3, g0, g1, g2, g3


@nb.njit(cache=True, nogil=True)
def phi_grad_cubic_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z):
    """phi and grad phi at one point (x, y, z) of a grid stored at ``phi[off:]``, by the cubic
    kernel (the arguments and the layout of :func:`lsdem.shapes.trilinear.phi_grad_at`).

    Returns
    -------
    (phi, gx, gy, gz) : floats
        Signed distance (length units) and its gradient (dimensionless).
    """
    inv_h = 1.0 / h
    u = (x - ox) * inv_h
    v = (y - oy) * inv_h
    w = (z - oz) * inv_h
    # the stencil of cell i reaches nodes i - 1 .. i + 2 (the comparisons are False for NaN)
    if not (1.0 <= u < nx - 2.0 and 1.0 <= v < ny - 2.0 and 1.0 <= w < nz - 2.0):
        return phi_grad_at(phi, off, nx, ny, nz, ox, oy, oz, h, x, y, z)
    i = int(u)
    j = int(v)
    k = int(w)
    ax0, ax1, ax2, ax3, dx0, dx1, dx2, dx3 = _weights(u - i)
    ay0, ay1, ay2, ay3, dy0, dy1, dy2, dy3 = _weights(v - j)
    az0, az1, az2, az3, dz0, dz1, dz2, dz3 = _weights(w - k)
    sy = nz
    sx = ny * nz
    value = 0.0
    gu = 0.0
    gv = 0.0
    gw = 0.0
    for a in range(4):
        wa = ax0 if a == 0 else ax1 if a == 1 else ax2 if a == 2 else ax3
        da = dx0 if a == 0 else dx1 if a == 1 else dx2 if a == 2 else dx3
        for b in range(4):
            wb = ay0 if b == 0 else ay1 if b == 1 else ay2 if b == 2 else ay3
            db = dy0 if b == 0 else dy1 if b == 1 else dy2 if b == 2 else dy3
            base = off + (i - 1 + a) * sx + (j - 1 + b) * sy + (k - 1)
            p0 = phi[base]
            p1 = phi[base + 1]
            p2 = phi[base + 2]
            p3 = phi[base + 3]
            line = az0 * p0 + az1 * p1 + az2 * p2 + az3 * p3  # along z
            dline = dz0 * p0 + dz1 * p1 + dz2 * p2 + dz3 * p3
            value += wa * wb * line
            gu += da * wb * line
            gv += wa * db * line
            gw += wa * wb * dline
    return value, gu * inv_h, gv * inv_h, gw * inv_h
