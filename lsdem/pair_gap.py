"""Exact pair geometry: the minimum signed gap of two level-set particles, node-based both ways.

For particles A and B with poses ``(x, R)`` (body to world), the *minimum signed gap* is

    gap = min( min_{nodes a of A} phi_B(R_B^T (x_A + R_A a - x_B)),
               min_{nodes b of B} phi_A(R_A^T (x_B + R_B b - x_A)) )

with phi the trilinear interpolant of the grids (:func:`lsdem._trilinear.phi_grad_at`, the
engine's own), outside the grid box its lower-bound extension. ``gap < 0`` exactly when the
engine's narrow phase finds a penetrating node, and then ``-gap`` is the engine's contact depth
(``E_DEPTH``, the deepest penetrating node either way). Every node is tested (no culling), so
the value is the exact minimum of the discrete field, the oracle the learned surrogate is
trained on.

For a pair in contact the normal and the contact point follow the engine's definition for one
patch (:mod:`lsdem.contact`, linear law): the mean of the partner's unit normals (central
differences of phi over one grid spacing) at the deepest node on each side, pointing along the
force on A, and the mean of the points ``x_a + d_a n / 2`` and ``x_b - d_b n_b / 2`` in the middle
of the overlap at those nodes. A non-convex pair with several patches gets the values of the
patch holding the deepest node of each side (the engine resolves each patch separately).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ._trilinear import phi_grad_at, phi_grad_central_at
from .errors import ShapeError
from .packed import PackedLibrary


@dataclass(frozen=True, eq=False)
class PairGap:
    """Exact geometry of P pairs (A, B).

    Attributes
    ----------
    gap : ndarray, shape (P,)
        Minimum signed gap (m), negative when the bodies overlap.
    contact : ndarray, shape (P,), bool
        ``gap < 0``.
    overlap : ndarray, shape (P,)
        ``max(0, -gap)``: the engine's contact depth (m).
    normal : ndarray, shape (P, 3)
        Unit contact normal, world frame, along the force on A (from B towards A); NaN where
        not in contact.
    point : ndarray, shape (P, 3)
        Contact point, world frame (m); NaN where not in contact.
    """

    gap: np.ndarray
    contact: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    point: np.ndarray


@nb.njit(cache=True, inline="always")
def _phi_of(phi, off, dims, origin, h, s, x, y, z):
    return phi_grad_at(phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2],
                       origin[s, 0], origin[s, 1], origin[s, 2], h[s], x, y, z)[0]


@nb.njit(cache=True)
def _min_side(phi, off, dims, origin, h, nodes, node_start, src, dst, q, t):
    """Smallest phi of shape ``dst`` over the nodes of ``src`` mapped by ``y = q a + t``, and the
    index of that node. ``q`` is row-major (9,)."""
    best = np.inf
    arg = -1
    for k in range(node_start[src], node_start[src + 1]):
        px, py, pz = nodes[k, 0], nodes[k, 1], nodes[k, 2]
        yx = q[0] * px + q[1] * py + q[2] * pz + t[0]
        yy = q[3] * px + q[4] * py + q[5] * pz + t[1]
        yz = q[6] * px + q[7] * py + q[8] * pz + t[2]
        v = _phi_of(phi, off, dims, origin, h, dst, yx, yy, yz)
        if v < best:
            best = v
            arg = k
    return best, arg


@nb.njit(cache=True)
def _world_normal(phi, off, dims, origin, h, s, R, x, px, py, pz, sign, out):
    """Unit central-difference gradient of shape ``s`` (pose R, x) at world point p, times sign,
    in the world frame, into ``out`` (3,). Returns False where the gradient vanishes."""
    dx, dy, dz = px - x[0], py - x[1], pz - x[2]
    bx = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
    by = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
    bz = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
    gx, gy, gz = phi_grad_central_at(phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2],
                                     origin[s, 0], origin[s, 1], origin[s, 2], h[s], bx, by, bz)
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    if n <= 0.0:
        return False
    gx, gy, gz = sign * gx / n, sign * gy / n, sign * gz / n
    for a in range(3):
        out[a] = R[a, 0] * gx + R[a, 1] * gy + R[a, 2] * gz
    return True


@nb.njit(cache=True)
def pair_gap_kernel(phi, off, dims, origin, h, nodes, node_start,
                    shape_a, pos_a, rot_a, shape_b, pos_b, rot_b,
                    out_gap, out_normal, out_point):
    """Minimum signed gap of every pair, and normal and point of the pairs in contact.

    Parameters
    ----------
    phi .. node_start : packed library arrays.
    shape_a, shape_b : (P,) int64
    pos_a, pos_b : (P, 3) world positions of the centres of mass.
    rot_a, rot_b : (P, 3, 3) body-to-world rotation matrices.
    out_gap : (P,) written.
    out_normal, out_point : (P, 3) written (NaN where gap >= 0).
    """
    q = np.empty(9)
    t = np.empty(3)
    g = np.empty(3)
    for p in range(shape_a.shape[0]):
        sa = shape_a[p]
        sb = shape_b[p]
        Ra = rot_a[p]
        Rb = rot_b[p]
        dx = pos_a[p, 0] - pos_b[p, 0]
        dy = pos_a[p, 1] - pos_b[p, 1]
        dz = pos_a[p, 2] - pos_b[p, 2]
        # A body -> B body: q = Rb^T Ra, t = Rb^T (xa - xb)
        for r in range(3):
            for c in range(3):
                q[3 * r + c] = Rb[0, r] * Ra[0, c] + Rb[1, r] * Ra[1, c] + Rb[2, r] * Ra[2, c]
            t[r] = Rb[0, r] * dx + Rb[1, r] * dy + Rb[2, r] * dz
        min_a, ka = _min_side(phi, off, dims, origin, h, nodes, node_start, sa, sb, q, t)
        # B body -> A body: the transpose, t' = -q^T t
        t0 = -(q[0] * t[0] + q[3] * t[1] + q[6] * t[2])
        t1 = -(q[1] * t[0] + q[4] * t[1] + q[7] * t[2])
        t2 = -(q[2] * t[0] + q[5] * t[1] + q[8] * t[2])
        q[1], q[3] = q[3], q[1]
        q[2], q[6] = q[6], q[2]
        q[5], q[7] = q[7], q[5]
        t[0], t[1], t[2] = t0, t1, t2
        min_b, kb = _min_side(phi, off, dims, origin, h, nodes, node_start, sb, sa, q, t)
        gap = min(min_a, min_b)
        out_gap[p] = gap
        for a in range(3):
            out_normal[p, a] = np.nan
            out_point[p, a] = np.nan
        if not gap < 0.0:
            continue
        nx = ny = nz = 0.0
        cx = cy = cz = 0.0
        cnt = 0.0
        if min_a < 0.0:
            # deepest node of A inside B: B's outward normal pushes A
            wx = Ra[0, 0] * nodes[ka, 0] + Ra[0, 1] * nodes[ka, 1] + Ra[0, 2] * nodes[ka, 2] + pos_a[p, 0]
            wy = Ra[1, 0] * nodes[ka, 0] + Ra[1, 1] * nodes[ka, 1] + Ra[1, 2] * nodes[ka, 2] + pos_a[p, 1]
            wz = Ra[2, 0] * nodes[ka, 0] + Ra[2, 1] * nodes[ka, 1] + Ra[2, 2] * nodes[ka, 2] + pos_a[p, 2]
            if _world_normal(phi, off, dims, origin, h, sb, Rb, pos_b[p], wx, wy, wz, 1.0, g):
                d = -min_a
                nx += g[0]
                ny += g[1]
                nz += g[2]
                cx += wx + 0.5 * d * g[0]
                cy += wy + 0.5 * d * g[1]
                cz += wz + 0.5 * d * g[2]
                cnt += 1.0
        if min_b < 0.0:
            wx = Rb[0, 0] * nodes[kb, 0] + Rb[0, 1] * nodes[kb, 1] + Rb[0, 2] * nodes[kb, 2] + pos_b[p, 0]
            wy = Rb[1, 0] * nodes[kb, 0] + Rb[1, 1] * nodes[kb, 1] + Rb[1, 2] * nodes[kb, 2] + pos_b[p, 1]
            wz = Rb[2, 0] * nodes[kb, 0] + Rb[2, 1] * nodes[kb, 1] + Rb[2, 2] * nodes[kb, 2] + pos_b[p, 2]
            if _world_normal(phi, off, dims, origin, h, sa, Ra, pos_a[p], wx, wy, wz, -1.0, g):
                d = -min_b
                nx += g[0]
                ny += g[1]
                nz += g[2]
                cx += wx - 0.5 * d * g[0]
                cy += wy - 0.5 * d * g[1]
                cz += wz - 0.5 * d * g[2]
                cnt += 1.0
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if cnt == 0.0 or nn <= 0.0:
            continue
        out_normal[p, 0] = nx / nn
        out_normal[p, 1] = ny / nn
        out_normal[p, 2] = nz / nn
        out_point[p, 0] = cx / cnt
        out_point[p, 1] = cy / cnt
        out_point[p, 2] = cz / cnt


def _as(name, value, dtype, shape):
    a = np.ascontiguousarray(value, dtype=dtype)
    if a.shape != shape:
        raise ShapeError(f"pair_gap: {name} must have shape {shape}; got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ShapeError(f"pair_gap: {name} holds NaN or infinite values")
    return a


def pair_gap(packed: PackedLibrary, shape_a, pos_a, rot_a, shape_b, pos_b, rot_b) -> PairGap:
    """Exact minimum signed gap, overlap, normal and contact point of P pairs of particles.

    Parameters
    ----------
    packed : PackedLibrary
    shape_a, shape_b : array_like, shape (P,), int
        Shape ids in ``packed``.
    pos_a, pos_b : array_like, shape (P, 3)
        World positions of the centres of mass (m).
    rot_a, rot_b : array_like, shape (P, 3, 3)
        Body-to-world rotation matrices (as :meth:`lsdem.State.rotation_matrices`).

    Returns
    -------
    PairGap

    Raises
    ------
    ShapeError
        On arrays of the wrong shape, non-finite poses or shape ids outside the library.
    """
    if not isinstance(packed, PackedLibrary):
        raise ShapeError(f"pair_gap: packed must be a PackedLibrary; got {type(packed).__name__}")
    sa = np.ascontiguousarray(shape_a, dtype=np.int64).reshape(-1)
    n = sa.shape[0]
    sb = _as("shape_b", shape_b, np.int64, (n,))
    for name, s in (("shape_a", sa), ("shape_b", sb)):
        bad = np.nonzero((s < 0) | (s >= packed.n_shapes))[0]
        if len(bad):
            raise ShapeError(f"pair_gap: {name}[{int(bad[0])}] = {int(s[bad[0]])} is outside the library's "
                             f"shape ids [0, {packed.n_shapes})")
    xa = _as("pos_a", pos_a, np.float64, (n, 3))
    xb = _as("pos_b", pos_b, np.float64, (n, 3))
    ra = _as("rot_a", rot_a, np.float64, (n, 3, 3))
    rb = _as("rot_b", rot_b, np.float64, (n, 3, 3))
    gap = np.empty(n)
    normal = np.empty((n, 3))
    point = np.empty((n, 3))
    pk = packed
    pair_gap_kernel(pk.phi, pk.grid_offset, pk.grid_dims, pk.grid_origin, pk.grid_spacing, pk.nodes,
                    pk.node_start, sa, xa, ra, sb, xb, rb, gap, normal, point)
    contact = gap < 0.0
    return PairGap(gap=gap, contact=contact, overlap=np.maximum(-gap, 0.0), normal=normal, point=point)
