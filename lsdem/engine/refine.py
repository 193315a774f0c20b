"""Contact geometry between the nodes: the deepest point of a surface, refined on the level set.

A contact's depth taken at its deepest *node* jumps as a grain rolls over its nodes, like a
polygon over its corners: the node sampling acts as surface roughness (an artificial rolling
resistance, and restitution lost to spin). The surface is known between the nodes, as the zero
set of the grain's own level set. Starting from the deepest node, a few projected-gradient steps
move the point along that surface towards the partner's smallest phi (for a wall: the lowest
point along its normal):

1. the partner's gradient ``g`` (world frame) minus its component along the grain's own unit
   normal ``n`` gives the descent direction within the tangent plane, ``t = g - (g . n) n``;
2. the point moves by ``-step t``, then back onto the grain's zero set by one Newton step
   ``x -= phi x grad / |grad|^2``;
3. a move that does not lower the partner's phi is undone and the step halved; after an accepted
   move the next step is the secant (Barzilai-Borwein) one, ``s . s / s . y`` from the last move
   ``s`` and the change ``y`` of ``t``, the local radius of curvature of the pair.

A move that lands off the surface by more than :data:`LANDING` grid spacings (a long move next to
a corner) gets a second Newton step, and is refused if it would need a third: a point left off
the grain would carry another point's depth.

The contact loop (:mod:`lsdem.engine.contact`) searches each patch from several starts on both
sides: every node deeper than the nodes of its side linked to it, and every node whose depth plus
candidate band is largest so. The deeper result of either side sets the patch's depth, point and
normal, and the force is the law's ``f(depth)`` times the partner's gradient there, the exact
gradient of the law's energy ``u(depth)``. One start per patch on one side let the depth jump
where a corner meets a face (the two sides' depths differ there) and where the overlap lay
beyond one search's reach: the energy ledger of a consolidating cell of sample grains reached
30 %, where it is now below the sampled contact's (BENCHMARKS.md).

The first step is ``r_i r_j / (r_i + r_j)`` from the two bounding radii (a wall counts as flat),
the Newton step of two touching spheres. The point stays within ``reach`` (one node spacing) of
its start: the deepest point lies within about a node spacing of the deepest node, and a deep,
non-convex overlap must not pull it into another patch. The search starts from the node's Newton
projection onto the smooth surface (a node lies on the trilinear one), and the result is never
shallower than that start.

Both fields are read with the C1 cubic kernel of :mod:`lsdem.shapes.cubic`, not the trilinear
one of the node loop: on a trilinear field the refined point follows the cell-wise ripple of the
interpolated surface (a rolling sphere then still lost 1-3 % of its acceleration); the cubic
field is the signed distance to third order, so the depth of two spheres is their exact overlap
``R_i + R_j - |x_i - x_j|`` to about 1e-3 of a cell, whatever the orientation of their nodes.

A per-node law (volumetric) integrates over the overlap, not at its deepest point, and its
quadrature over the few nodes inside a small overlap ripples as they pass just as the deepest
node does. Refined, the patch's gap around the middle of the overlap is modelled as
``T(y) = depth - y.K.y / 2`` in the contact plane, ``K`` fitted to six samples of
``-(phi_i + phi_j)`` on a ring (:func:`overlap_curvature`); over that model the area where the gap
is between ``T`` and ``T + dT`` is ``2 pi / sqrt(det K) dT``, so a per-area law ``f`` gives the
force ``2 pi / sqrt(det K) u(depth)`` (``u`` the law's energy, ``f`` integrated) whatever the
nodes, ``kn pi R* depth^2`` for the volumetric law between spheres (their overlap volume to
first order). The model holds where the gap closes quadratically around the contact; a large
or conforming patch (flat faces, ``K`` singular), which its nodes resolve, keeps the node sum
(:func:`node_share`). The energy ``2 pi / sqrt(det K)`` times the integral of ``u`` depends on
the configuration through ``K`` too, a term the force leaves out: an ellipsoid bouncing as it
rolls closes its energy balance to 0.6 %, the sample deposit to 2.8 %, where the node sum, exactly
a potential, stays within 0.06 % and 0.01 % (BENCHMARKS.md).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..shapes.cubic import phi_grad_cubic_at
from .frames import body_point, world_vector

#: The candidate band of a node is this many times the sag of the surface it stands for: the sag
#: covers a flat partner, twice the sag a partner as curved as the grain (two spheres).
SAG_FACTOR = 2.0


#: A move is followed by a second Newton step back onto the grain's surface where the first one
#: corrects by more than this many grid spacings, and refused where the second would too.
LANDING = 0.05


@dataclass(frozen=True, eq=False)
class CandidateBands:
    """How far above a partner a node starts a refinement: the surface between the nodes may
    reach the partner before any node does, by the *sag* of the surface below the nodes.

    For every point ``p`` of a grain's smooth surface (unit normal ``n``) the node that stands for
    it is the one least far below its tangent plane, at ``n . (p - x_node)``: a partner whose
    surface touches ``p`` (locally flat, normal ``-n``) has its phi at that node larger by about
    that sag. A node's band is :data:`SAG_FACTOR` times the largest sag of the points it stands
    for, so that a node whose partner phi exceeds its band cannot have a penetrating surface
    point nearby. Flat faces get small bands and corners between nodes large ones; in a dense
    bed a band of half a node spacing for every node made most neighbours candidates.

    Attributes
    ----------
    shape : ndarray, shape (n_shapes,)
        Largest band of each shape's nodes (m).
    cluster : ndarray, shape (n_clusters,)
        Largest band of each node cluster (m), :class:`lsdem.engine.contact.ContactGeometry` order.
    node : ndarray, shape (total_nodes,)
        Band of each node (m), in the geometry's cluster order (``cluster_nodes``).
    """

    shape: np.ndarray
    cluster: np.ndarray
    node: np.ndarray

    def arrays(self) -> tuple:
        """``(shape, cluster, node)``, the contact loop's ``band, cl_band, nd_band``."""
        return self.shape, self.cluster, self.node

    @classmethod
    def zero(cls, geometry, n_shapes: int) -> CandidateBands:
        """No candidates: only nodes inside the partner are recorded."""
        return cls(np.zeros(n_shapes), np.zeros(len(geometry.cluster_radius)), np.zeros(len(geometry.cluster_nodes)))


def node_sag(packed, s: int, neighbours: int = 8) -> np.ndarray:
    """The largest sag (m) of the surface points each node of shape ``s`` stands for, shape (n,).

    The surface points are the grid nodes within one spacing of the zero set, projected onto it
    along the grid's gradient (several per cell face of the surface); a point's node is the one
    of its ``neighbours`` nearest whose offset below the point's tangent plane is smallest.
    """
    from scipy.spatial import cKDTree

    lo, hi = int(packed.node_start[s]), int(packed.node_start[s + 1])
    nodes = packed.nodes[lo:hi]
    dims = tuple(int(d) for d in packed.grid_dims[s])
    h = float(packed.grid_spacing[s])
    start = int(packed.grid_offset[s])
    grid = packed.phi[start : start + int(np.prod(dims))].reshape(dims).astype(np.float64)
    near = np.abs(grid) < h
    grad = np.stack([g[near] for g in np.gradient(grid, h)], axis=1)
    norm = np.linalg.norm(grad, axis=1)
    ok = norm > 0.5  # away from the medial axis, where the gradient of a distance fades
    normal = grad[ok] / norm[ok, None]
    x = np.argwhere(near)[ok] * h + packed.grid_origin[s]
    p = x - (grid[near][ok] / norm[ok])[:, None] * normal
    _, idx = cKDTree(nodes).query(p, k=min(neighbours, len(nodes)))
    idx = idx.reshape(len(p), -1)
    below = np.einsum("pi,pki->pk", normal, p[:, None, :] - nodes[idx])
    best = below.argmin(axis=1)
    rows = np.arange(len(p))
    sag = np.zeros(hi - lo)
    np.maximum.at(sag, idx[rows, best], np.maximum(below[rows, best], 0.0))
    return sag


_BANDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def candidate_bands(packed, geometry, refinement: int = 1) -> CandidateBands:
    """The :class:`CandidateBands` a contact loop with ``refinement`` steps uses: none without
    refinement, else those of the packed library (its analytic spheres: none), built once per
    library object."""
    if refinement <= 0:
        return CandidateBands.zero(geometry, packed.n_shapes)
    bands = _BANDS.get(packed)
    if bands is not None:
        return bands
    sag = np.zeros(len(packed.nodes))
    for s in range(packed.n_shapes):
        if packed.sphere_radius[s] <= 0.0:
            sag[packed.node_start[s] : packed.node_start[s + 1]] = node_sag(packed, s)
    node = SAG_FACTOR * sag[geometry.cluster_nodes]
    cs, ns = geometry.cluster_start, geometry.cluster_node_start
    cluster = np.array([node[ns[c] : ns[c + 1]].max() for c in range(len(geometry.cluster_radius))])
    shape = np.array([cluster[cs[s] : cs[s + 1]].max() for s in range(packed.n_shapes)])
    bands = _BANDS[packed] = CandidateBands(shape, cluster, node)
    return bands


@nb.njit(cache=True, inline="always")
def _world_phi(phi, off, dims, origin, h, s, rot, pos, b, x, y, z):
    """phi of body ``b`` (shape ``s``) at world (x, y, z) and its world-frame gradient."""
    bx, by, bz = body_point(rot, pos, b, x, y, z)
    v, gx, gy, gz = phi_grad_cubic_at(
        phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2], origin[s, 0], origin[s, 1], origin[s, 2], h[s], bx, by, bz
    )
    wx, wy, wz = world_vector(rot, b, gx, gy, gz)
    return v, wx, wy, wz


@nb.njit(cache=True)
def deepest_point(
    phi,
    off,
    dims,
    origin,
    h,
    rot,
    pos,
    s_a,
    a,
    s_b,
    b,
    wall,
    wnx,
    wny,
    wnz,
    woff,
    x,
    y,
    z,
    step,
    reach,
    iterations,
    candidate=True,
):
    """The point of grain ``a``'s surface deepest in ``b`` (or below a wall plane), near (x, y, z).

    Parameters
    ----------
    phi, off, dims, origin, h : packed grid arrays.
    rot (N, 3, 3), pos (N, 3) : body-to-world rotations and centres.
    s_a, a : shape and index of the grain whose surface is searched.
    s_b, b : shape and index of the partner (unused for a wall).
    wall : bool
        The partner is the plane ``wn . x = woff`` (unit normal ``wn`` into the domain).
    x, y, z : float
        Start, a node of ``a`` inside the partner (world frame); it is first projected onto the
        smooth surface.
    step : float
        First step length (m): the move along the tangent is ``step`` times the tangential part
        of the partner's unit gradient.
    reach : float
        The point stays within ``reach`` (m) of the start.
    iterations : int
        At most this many moves; fewer once a move is below ``1e-4 reach``, or, for a
        ``candidate``, when its start cannot reach inside the partner: a move at four times the
        gain a quadratic model of the partner's phi along it predicts would not.
    candidate : bool
        The start node lies outside the partner (a candidate of the band), so the search may stop
        by the quadratic model. A node inside the partner is always searched in full: next to a
        corner the partner's phi is far from quadratic, and its smooth surface may reach deep
        inside where the projected start is just outside.

    Returns
    -------
    x, y, z, depth : float
        The point and its depth in the partner (``-phi_b``, or the distance below the plane),
        at least the projected start's depth.
    gx, gy, gz : float
        The partner's gradient of phi there (world frame; the wall's normal for a wall): the
        normal of the contact, the exact gradient of the field its depth is read from.
    reachable : float
        Where a search of a candidate ends outside the partner by the quadratic model of its phi
        after a secant step (the pair's measured curvature), the largest depth that model lets
        the surface reach near the start (four times its predicted gain; negative then: the
        surfaces are about ``-reachable`` apart there); ``inf`` otherwise (not known).
    """
    # the node lies on the trilinear surface, up to its ripple off the smooth one: start from
    # its Newton projection onto the smooth surface, so that every depth is one of that surface
    va, ax, ay, az = _world_phi(phi, off, dims, origin, h, s_a, rot, pos, a, x, y, z)
    g2 = ax * ax + ay * ay + az * az
    if g2 > 0.0:
        x -= va * ax / g2
        y -= va * ay / g2
        z -= va * az / g2
    if wall:
        best = woff - (wnx * x + wny * y + wnz * z)
        gx, gy, gz = wnx, wny, wnz  # the plane's phi is wn . x - woff
    else:
        vb, gx, gy, gz = _world_phi(phi, off, dims, origin, h, s_b, rot, pos, b, x, y, z)
        best = -vb
    x0, y0, z0 = x, y, z
    reach2 = reach * reach
    landing = LANDING * h[s_a]
    # the previous accepted point and its tangential residual, for the secant step
    px_ = py_ = pz_ = qx = qy = qz = 0.0
    secant = False
    reachable = np.inf
    # two evaluations per iteration: the grain's phi where a move lands (for the Newton step back
    # onto its surface) and the partner's phi where that step ends, whose gradient is the next
    # descent direction; the grain's own normal is taken where the move landed, off the new
    # point by the Newton correction only
    for _ in range(iterations):
        an = math.sqrt(ax * ax + ay * ay + az * az)
        if an <= 0.0:
            break
        nx, ny, nz = ax / an, ay / an, az / an
        d = gx * nx + gy * ny + gz * nz
        tx, ty, tz = gx - d * nx, gy - d * ny, gz - d * nz
        tn = math.sqrt(tx * tx + ty * ty + tz * tz)
        if tn <= 1e-12:
            break
        if secant:
            # Barzilai-Borwein: the step that the last move's change of the residual implies
            # (the local radius of curvature of the pair, where the sphere step assumed R)
            sx, sy, sz = x - px_, y - py_, z - pz_
            sr = sx * (tx - qx) + sy * (ty - qy) + sz * (tz - qz)
            if sr > 0.0:
                step = (sx * sx + sy * sy + sz * sz) / sr
        px_, py_, pz_, qx, qy, qz = x, y, z, tx, ty, tz
        move = min(step, reach / tn)
        if candidate and best + 2.0 * move * tn * tn < 0.0:
            if secant:
                reachable = best + 2.0 * move * tn * tn
            break  # the move gains at most tn^2 step / 2 on a quadratic model: it stays outside
        px, py, pz = x - move * tx, y - move * ty, z - move * tz
        va, cx, cy, cz = _world_phi(phi, off, dims, origin, h, s_a, rot, pos, a, px, py, pz)
        g2 = cx * cx + cy * cy + cz * cz
        if g2 <= 0.0:
            break
        px -= va * cx / g2
        py -= va * cy / g2
        pz -= va * cz / g2
        if abs(va) > landing * math.sqrt(g2):
            # a long move next to a corner lands far off the surface, where one Newton step may
            # miss it: step again, and refuse a point still off (its depth would be another
            # point's, off the grain)
            va, cx, cy, cz = _world_phi(phi, off, dims, origin, h, s_a, rot, pos, a, px, py, pz)
            g2 = cx * cx + cy * cy + cz * cz
            if g2 <= 0.0 or abs(va) > landing * math.sqrt(g2):
                step *= 0.5
                secant = False
                continue
            px -= va * cx / g2
            py -= va * cy / g2
            pz -= va * cz / g2
        if wall:
            depth = woff - (wnx * px + wny * py + wnz * pz)
            ex, ey, ez = wnx, wny, wnz
        else:
            vb, ex, ey, ez = _world_phi(phi, off, dims, origin, h, s_b, rot, pos, b, px, py, pz)
            depth = -vb
        if depth > best and (px - x0) ** 2 + (py - y0) ** 2 + (pz - z0) ** 2 <= reach2:
            best = depth
            x, y, z = px, py, pz
            gx, gy, gz = ex, ey, ez
            ax, ay, az = cx, cy, cz
            secant = True
            if move * tn < 1e-4 * reach:
                break  # converged: what is left moves the depth by (1e-4 reach)^2 / r
        else:
            step *= 0.5
            secant = False
    return x, y, z, best, gx, gy, gz, reachable


#: The ring of :func:`overlap_curvature` samples the gap at this fraction of a node spacing: wide
#: enough that the gap's change across it stays well above the cubic field's error, and fixed, so
#: that the model's energy is a function of the depth alone along a normal approach (a ring at
#: the overlap's rim fits spheres better, 0.3 % instead of 1.2 % on a pair at 2 % D, but it left
#: the sample deposit's ledger at 4.9 % instead of 2.8 %).
RING = 0.5

#: A refined per-node patch takes its force from the overlap's quadratic model while the model's
#: overlap ellipse has a semi-major axis below this many node spacings, from its nodes above
#: :data:`NODES_ONLY` (a large, conforming patch, which the nodes resolve), blended in between.
NODES_FROM, NODES_ONLY = 3.0, 6.0


@nb.njit(cache=True)
def overlap_curvature(
    phi, off, dims, origin, h, rot, pos, s_i, i, s_j, j, wall, wnx, wny, wnz, woff, cx, cy, cz, nx, ny, nz, rho
):
    """Principal curvatures of the gap between two surfaces around a contact, from a ring.

    The overlap thickness along the contact normal ``n`` at a point ``y`` of the plane through
    ``c`` normal to ``n`` is ``T(y) = -(phi_i(y) + phi_j(y))`` (a wall's phi is ``wn . y - woff``),
    smooth where the two fields are: the cubic kernel reads both. Six samples on a ring of radius
    ``rho`` around ``c`` fit ``T(y) = T(c) - y^T K y / 2`` (a quadratic form in the plane, exact
    for quadrics: two spheres give ``K = (1/R_i + 1/R_j) I``).

    Parameters
    ----------
    phi .. pos : packed grid arrays, rotations (N, 3, 3) and centres (N, 3).
    s_i, i, s_j, j : shapes and bodies (``s_j, j`` unused for a wall).
    wall : bool; wnx .. woff : the wall's plane (unit normal into the domain, offset).
    cx, cy, cz : float
        Centre of the ring (m, world frame), the middle of the overlap.
    nx, ny, nz : float
        Unit contact normal.
    rho : float
        Radius of the ring (m).

    Returns
    -------
    k_min, k_max : float
        Eigenvalues of ``K`` (1/m); ``k_min <= 0`` where the gap does not close around the
        contact (flat or conforming surfaces).
    """
    # an orthonormal basis of the plane: e1 normal to n and to the axis where n is smallest
    if abs(nx) <= abs(ny) and abs(nx) <= abs(nz):
        e1x, e1y, e1z = 0.0, -nz, ny
    elif abs(ny) <= abs(nz):
        e1x, e1y, e1z = nz, 0.0, -nx
    else:
        e1x, e1y, e1z = -ny, nx, 0.0
    en = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x / en, e1y / en, e1z / en
    e2x, e2y, e2z = ny * e1z - nz * e1y, nz * e1x - nx * e1z, nx * e1y - ny * e1x
    t0 = _thickness(phi, off, dims, origin, h, rot, pos, s_i, i, s_j, j, wall, wnx, wny, wnz, woff, cx, cy, cz)
    mean = 0.0
    c2 = 0.0
    s2 = 0.0
    for q in range(6):
        th = q * (math.pi / 3.0)
        co, si = math.cos(th), math.sin(th)
        yx = cx + rho * (co * e1x + si * e2x)
        yy = cy + rho * (co * e1y + si * e2y)
        yz = cz + rho * (co * e1z + si * e2z)
        t = _thickness(phi, off, dims, origin, h, rot, pos, s_i, i, s_j, j, wall, wnx, wny, wnz, woff, yx, yy, yz)
        d = 2.0 * (t0 - t) / (rho * rho)  # = K11 cos^2 + 2 K12 cos sin + K22 sin^2
        mean += d / 6.0
        c2 += d * math.cos(2.0 * th) / 3.0
        s2 += d * math.sin(2.0 * th) / 3.0
    spread = math.sqrt(c2 * c2 + s2 * s2)
    return mean - spread, mean + spread


@nb.njit(cache=True, inline="always")
def _thickness(phi, off, dims, origin, h, rot, pos, s_i, i, s_j, j, wall, wnx, wny, wnz, woff, x, y, z):
    """``-(phi_i + phi_j)`` at world (x, y, z), the cubic kernel for grains."""
    vi, _, _, _ = _world_phi(phi, off, dims, origin, h, s_i, rot, pos, i, x, y, z)
    if wall:
        return -(vi + wnx * x + wny * y + wnz * z - woff)
    vj, _, _, _ = _world_phi(phi, off, dims, origin, h, s_j, rot, pos, j, x, y, z)
    return -(vi + vj)


@nb.njit(cache=True, inline="always")
def node_share(depth, k_min, spacing):
    """Weight of a patch's nodes in a refined per-node law (1 - weight: the quadratic model's),
    from the semi-major axis ``sqrt(2 depth / k_min)`` of the model's overlap in node spacings
    (smoothstep from :data:`NODES_FROM` to :data:`NODES_ONLY`; nodes alone where the gap does
    not close around the contact, ``k_min <= 0``)."""
    if k_min <= 0.0:
        return 1.0
    r = math.sqrt(2.0 * depth / k_min) / spacing
    if r <= NODES_FROM:
        return 0.0
    if r >= NODES_ONLY:
        return 1.0
    x = (r - NODES_FROM) / (NODES_ONLY - NODES_FROM)
    return x * x * (3.0 - 2.0 * x)
