"""Narrow phase: node-to-surface contact between level-set particles and with walls.

One loop over candidate pairs (from :mod:`lsdem.engine.broadphase`) computes, for every pair, the force
on the first particle, the torques on both, and the energy terms of the pair, into per-pair
buffers; :func:`reduce_pairs` then adds them to the particles in pair order. The per-pair work is
independent, so the pair loop runs in parallel, and the fixed-order reduction makes the result
identical for any number of threads.

Geometry of one pair (i, j):

1. Bounding spheres apart by more than ``margin``: no contact.
2. Nodes of i are moved into j's body frame with one rigid transform and tested against j's grid
   with :func:`lsdem.shapes.trilinear.phi_grad_at`, and vice versa ("both ways"). Proven rejections
   first: phi is a distance to within its interpolation error (covered by one grid spacing), so
   ``phi_j(centre_i) > R_i + h_j`` proves that no node of i is inside j. Nodes are grouped in
   compact clusters (:func:`build_geometry`); a cluster of radius r whose centre is outside j's
   bounding sphere by more than r, or where ``phi_j > r + h_j``, is skipped whole, so the work
   per pair scales with the nodes near the contact. With temporal coherence on, each pair also
   remembers a lower bound of every cluster's phi from the last step it looked at it: a
   cluster whose bound exceeds the motion since (:mod:`lsdem.engine.coherence`) is skipped
   without a look, which leaves, in a bed where grains barely move, only the clusters at the
   contact. All rejections are proofs: the forces are the same as with every node evaluated. Widened by ``margin``, they also give each pair's node gap wherever it
   is below the margin (``out_gap``, used by the surrogate gate, :mod:`lsdem.learned.gate`).
3. The penetrating nodes (depth ``-phi``, normal the partner's gradient) are split into patches:
   connected sets of nodes, linked when closer than ``link`` node spacings. Each patch is one
   contact. For a wall (a plane) the nodes of i are tested against the plane.

Laws (functions from :mod:`lsdem.engine.laws`, selected per material pair by the codes of the
pair table, :mod:`lsdem.engine.pair_table`; friction and rolling are skipped entirely when the
scene has none):

- a per-patch normal law (linear, Hertz, any registered :class:`~lsdem.engine.laws.normal.NormalLaw`
  with ``per_node=False``): elastic force of the depth of the deepest node, along the mean of the
  partner normals (central differences of phi over one grid spacing) at the deepest node on each
  side, applied at the middle of the overlap;
- a per-node law (volumetric): every node adds ``f(d, s k a) |grad phi|`` along its normal at
  the node (a = area weight, d = depth = -phi of the partner; s = 1/2 between particles because
  both surfaces are counted, 1 against a wall); for the linear ``f`` the exact negative gradient
  of the potential ``sum s k a d^2 / 2`` of the interpolated field, and in the limit of fine
  nodes k times the overlap volume (for a sphere on a plane ``k pi R d^2 = k V (1 + d/3R + ...)``);
  the patch's direction is that of its summed node forces, its point their force-weighted centre;
  refined (``refine > 0``), a patch whose overlap the nodes do not resolve takes instead the
  law's integral over the quadratic model of its gap (:func:`lsdem.engine.refine.overlap_curvature`,
  ``2 pi / sqrt(det K)`` times the law's energy at the refined depth), blended into the node sum
  as the overlap grows (:func:`lsdem.engine.refine.node_share`), with friction per patch;
- damping (eq. 1, 3 or 5) at the patch centre with ``c = 2 alpha sqrt(K m*)``, K the patch
  stiffness (the law's ``df/dd`` per patch; ``s k sum(a)`` per node);
- friction per patch or per node (per-node laws), with its spring carried from the previous
  step (matched by node for nodes, by nearest contact point for patches);
- rolling resistance per patch.

On request (a record buffer with room, :func:`lsdem.engine.records.patch_records`,
:meth:`lsdem.Simulation.contact_records`) every patch also writes a record: point, normal,
depth, normal force and its total force on the first particle. The normal laws reach the loop
through one jitted dispatcher (:func:`lsdem.engine.laws.normal.dispatcher`); the loop is compiled
once per set of registered laws (:func:`contact_kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..jit import variant
from ..shapes.packed import PackedLibrary
from ..shapes.trilinear import phi_grad_at, phi_grad_central_at
from .frames import body_point, world_vector
from .laws import damping_select, rolling_constant, tangential_select
from .laws.normal import dispatcher, registry_key
from .pair_table import P_ALPHA, P_ALPHA_T, P_DAMPING, P_ETA_T, P_KN, P_KT_RATIO, P_LAW, P_MU, P_MU_ROLL, P_PER_NODE
from .refine import RING, deepest_point, node_share, overlap_curvature

#: Columns of the per-pair energy buffer.
E_UN, E_UT, E_PDAMP, E_PTAN, E_PROLL, E_PWALL, E_DEPTH, E_PATCHES = range(8)
N_ENERGY = 8
#: History key of a patch contact (matched by position rather than by key).
PATCH_KEY = np.int64(1) << np.int64(62)
#: Compile-time switches of the optional parts of the contact loop. The shipped kernels keep every
#: part and skip unused ones by the scene's flags; :func:`specialised_pair_forces` compiles a copy
#: with parts removed, which measures what an unused part costs (benchmarks/bench_engine.py).
COMPILE_FRICTION = True
COMPILE_ROLLING = True
COMPILE_WALLS = True
#: Columns of a patch record (``records``): contact point (3), unit normal along the force on i
#: (3), depth of the deepest node, normal force (damping included), total force of the patch on i
#: (3, normal and tangential).
R_POINT, R_NORMAL, R_DEPTH, R_FN, R_FORCE = 0, 3, 6, 7, 8
N_RECORD = 11
#: The normal laws of the registry (:func:`lsdem.engine.laws.normal.dispatcher`); the loop is
#: compiled with the dispatcher of the laws registered when it is first asked for
#: (:func:`contact_kernel`).
normal_force = dispatcher()
#: Scratch columns (float): x(3), unit normal n(3), depth, area, |grad phi|, the slot of the
#: node's cluster in the temporal memory (-1: none), whether the refined contact searches from
#: the node (non-zero) or not (0), and the node's candidate band (m).
_SX, _SN, _SD, _SA, _SG, _SK, _SM, _SB = 0, 3, 6, 7, 8, 9, 10, 11
N_SCRATCH = 12

#: A near miss proven apart by ``g`` (:func:`lsdem.engine.refine.deepest_point`) is not searched
#: again from the same node while the pair has moved by less than this fraction of ``g``.
PROOF_SHARE = 0.5


@dataclass(frozen=True, eq=False)
class ContactGeometry:
    """Per-shape node clusters and node spacings used by the narrow phase.

    Attributes
    ----------
    cluster_start : ndarray, shape (n_shapes + 1,), int64
        CSR pointer: clusters of shape s are ``cluster_start[s]:cluster_start[s + 1]``.
    cluster_centre : ndarray, shape (n_clusters, 3)
        Body-frame centre of each cluster's bounding sphere.
    cluster_radius : ndarray, shape (n_clusters,)
        Radius of the sphere around the centre holding every node of the cluster.
    cluster_node_start : ndarray, shape (n_clusters + 1,), int64
        CSR pointer into ``cluster_nodes``.
    cluster_nodes : ndarray, shape (total_nodes,), int64
        Indices into the packed node arrays, grouped by cluster.
    cluster_xyz : ndarray, shape (total_nodes, 3)
        Body-frame node positions in that order, ``packed.nodes[cluster_nodes]``: the loop reads
        a cluster's nodes from consecutive memory.
    cluster_area : ndarray, shape (total_nodes,)
        Node areas in that order.
    node_spacing : ndarray, shape (n_shapes,)
        Typical distance between neighbouring nodes, ``sqrt(mean node area)``.
    max_nodes : int
        Largest node count of a shape.
    """

    cluster_start: np.ndarray
    cluster_centre: np.ndarray
    cluster_radius: np.ndarray
    cluster_node_start: np.ndarray
    cluster_nodes: np.ndarray
    cluster_xyz: np.ndarray
    cluster_area: np.ndarray
    node_spacing: np.ndarray
    max_nodes: int


def build_geometry(packed: PackedLibrary, leaf_size: int = 24) -> ContactGeometry:
    """Group every shape's nodes into compact clusters by recursive bisection.

    Parameters
    ----------
    packed : PackedLibrary
    leaf_size : int
        Largest number of nodes in a cluster.
    """
    starts, centres, radii, node_starts, members, spacing = [0], [], [], [0], [], []
    for s in range(packed.n_shapes):
        lo, hi = int(packed.node_start[s]), int(packed.node_start[s + 1])
        pts = packed.nodes[lo:hi]
        stack = [np.arange(hi - lo)]
        leaves = []
        while stack:
            idx = stack.pop()
            if len(idx) <= leaf_size:
                leaves.append(idx)
                continue
            p = pts[idx]
            axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
            order = idx[np.argsort(p[:, axis], kind="stable")]
            half = len(order) // 2
            stack.extend([order[half:], order[:half]])
        for idx in leaves:
            p = pts[idx]
            c = 0.5 * (p.min(axis=0) + p.max(axis=0))
            centres.append(c)
            radii.append(float(np.sqrt(((p - c) ** 2).sum(axis=1)).max()))
            members.append(idx + lo)
            node_starts.append(node_starts[-1] + len(idx))
        starts.append(starts[-1] + len(leaves))
        spacing.append(float(np.sqrt(packed.node_areas[lo:hi].mean())))
    order = np.concatenate(members).astype(np.int64)
    return ContactGeometry(
        cluster_start=np.asarray(starts, dtype=np.int64),
        cluster_centre=np.asarray(centres, dtype=np.float64).reshape(-1, 3),
        cluster_radius=np.asarray(radii, dtype=np.float64),
        cluster_node_start=np.asarray(node_starts, dtype=np.int64),
        cluster_nodes=order,
        cluster_xyz=np.ascontiguousarray(packed.nodes[order], dtype=np.float64),
        cluster_area=np.ascontiguousarray(packed.node_areas[order], dtype=np.float64),
        node_spacing=np.asarray(spacing, dtype=np.float64),
        max_nodes=int(np.diff(packed.node_start).max()),
    )


# ---------------------------------------------------------------------------- geometry kernels


@nb.njit(cache=True, inline="always")
def _phi(phi, off, dims, origin, h, s, x, y, z):
    return phi_grad_at(
        phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2], origin[s, 0], origin[s, 1], origin[s, 2], h[s], x, y, z
    )


@nb.njit(cache=True)
def _collect_grid(
    side,
    src,
    dst,
    ps,
    pd,
    Rs,
    Rd,
    xs,
    q,
    t,
    sign,
    margin,
    band,
    cl_band,
    nd_band,
    phi,
    off,
    dims,
    origin,
    h,
    nodes,
    areas,
    brad,
    c_start,
    c_centre,
    c_rad,
    cn_start,
    cn_nodes,
    si,
    sf,
    m,
    bound,
    base,
    grown,
):
    """Record the nodes of particle ``ps`` (shape ``src``) with ``phi_dst`` below their band:
    those inside particle ``pd`` (shape ``dst``), and with bands those near enough for the surface
    between the nodes to reach inside (the candidates of :func:`lsdem.engine.refine.deepest_point`).
    ``band`` is src's largest band, 0 for none; ``cl_band`` and ``nd_band`` those of each cluster and
    node (:class:`lsdem.engine.refine.CandidateBands`), read only with ``band > 0``.

    ``q`` (9 entries, row-major) and ``t`` map src body coordinates to dst body coordinates.
    Normals are stored as the direction of the force on the pair's first particle: ``sign``
    is +1 when ``ps`` is that particle and -1 otherwise.

    Returns the new record count and a lower bound of ``min (phi_dst - band_node)`` over the
    nodes of src (the contact gap: a contact is possible only where it is negative; exact for the
    nodes evaluated, a bound for the rest, up to the interpolation error). Rejections are widened
    by ``margin`` plus the band (per cluster its own), so a bound below ``margin`` always comes
    from an evaluated node: with ``margin > 0`` the gap is known wherever it is below the margin.

    ``bound[base + c]`` (empty: not used) is the temporal memory of cluster ``c`` of src in this
    pair, ``g + grown`` at its last evaluation with ``g`` a lower bound of its nodes'
    ``phi - band_node`` then: with ``grown`` the pair's motion bound now
    (:mod:`lsdem.engine.coherence`), ``bound - grown`` is a lower bound of it now, and a cluster
    where it exceeds the margin is skipped without a look (a node far from its own band is not
    looked at again because another node of its cluster has a wider one); every cluster looked at
    stores its fresh bound.
    """
    temporal = bound.shape[0] > 0
    banded = band > 0.0
    hd = h[dst]
    rd = brad[dst]
    # proven rejection of every node of src at once
    value, _, _, _ = _phi(phi, off, dims, origin, h, dst, t[0], t[1], t[2])
    if value > brad[src] + hd + margin + band:
        return m, value - brad[src] - hd - band
    gap = np.inf
    far2 = np.inf  # smallest squared distance of a node outside dst's bounding sphere
    for cl in range(c_start[src], c_start[src + 1]):
        slot = base + cl - c_start[src]
        cb = cl_band[cl] if banded else 0.0
        cm = margin + cb
        if temporal:
            since = bound[slot] - grown
            if since > margin:
                # proven apart since its last look: no node of the cluster can be below its band
                gap = min(gap, since)
                continue
        cx, cy, cz = c_centre[cl, 0], c_centre[cl, 1], c_centre[cl, 2]
        yx = q[0] * cx + q[1] * cy + q[2] * cz + t[0]
        yy = q[3] * cx + q[4] * cy + q[5] * cz + t[1]
        yz = q[6] * cx + q[7] * cy + q[8] * cz + t[2]
        rc = c_rad[cl]
        reach = rd + rc + cm
        r2 = yx * yx + yy * yy + yz * yz
        if r2 > reach * reach:
            # outside dst's bounding sphere, where phi >= the distance to that sphere
            g = math.sqrt(r2) - rc - rd - cb
            gap = min(gap, g)
            if temporal:
                bound[slot] = g + grown
            continue
        value, _, _, _ = _phi(phi, off, dims, origin, h, dst, yx, yy, yz)
        if value > rc + hd + cm:
            gap = min(gap, value - rc - hd - cb)
            if temporal:
                bound[slot] = value - rc - hd - cb + grown
            continue
        g = np.inf
        for kk in range(cn_start[cl], cn_start[cl + 1]):
            k = cn_nodes[kk]
            px, py, pz = nodes[kk, 0], nodes[kk, 1], nodes[kk, 2]
            yx = q[0] * px + q[1] * py + q[2] * pz + t[0]
            yy = q[3] * px + q[4] * py + q[5] * pz + t[1]
            yz = q[6] * px + q[7] * py + q[8] * pz + t[2]
            r2 = yx * yx + yy * yy + yz * yz
            nb_k = nd_band[kk] if banded else 0.0
            if r2 > (rd + cm) * (rd + cm):
                far2 = min(far2, r2)
                g = min(g, math.sqrt(r2) - rd - nb_k)
                continue
            value, gx, gy, gz = _phi(phi, off, dims, origin, h, dst, yx, yy, yz)
            gap = min(gap, value - nb_k)
            g = min(g, value - nb_k)
            if value >= nb_k:
                continue
            gn = math.sqrt(gx * gx + gy * gy + gz * gz)
            if gn <= 0.0:
                continue
            gx *= sign / gn
            gy *= sign / gn
            gz *= sign / gn
            si[m, 0] = k
            si[m, 1] = side
            for a in range(3):
                sf[m, _SX + a] = Rs[ps, a, 0] * px + Rs[ps, a, 1] * py + Rs[ps, a, 2] * pz + xs[ps, a]
                sf[m, _SN + a] = Rd[pd, a, 0] * gx + Rd[pd, a, 1] * gy + Rd[pd, a, 2] * gz
            sf[m, _SD] = -value
            sf[m, _SA] = areas[kk]
            sf[m, _SG] = gn
            sf[m, _SK] = slot if temporal else -1.0
            sf[m, _SB] = nb_k
            m += 1
        if temporal:
            bound[slot] = g + grown
    if far2 < np.inf:
        gap = min(gap, math.sqrt(far2) - rd - band)
    return m, gap


@nb.njit(cache=True)
def _collect_wall(
    i,
    s,
    rot,
    pos,
    nx,
    ny,
    nz,
    offset,
    band,
    cl_band,
    nd_band,
    nodes,
    areas,
    brad,
    c_start,
    c_centre,
    c_rad,
    cn_start,
    cn_nodes,
    si,
    sf,
    m,
):
    """Record the nodes of particle ``i`` less than their band above the plane ``n . x = offset``
    (below it for ``band = 0``; the bands as in :func:`_collect_grid`)."""
    banded = band > 0.0
    s0 = nx * pos[i, 0] + ny * pos[i, 1] + nz * pos[i, 2] - offset
    if s0 > brad[s] + band:
        return m
    bx = rot[i, 0, 0] * nx + rot[i, 1, 0] * ny + rot[i, 2, 0] * nz
    by = rot[i, 0, 1] * nx + rot[i, 1, 1] * ny + rot[i, 2, 1] * nz
    bz = rot[i, 0, 2] * nx + rot[i, 1, 2] * ny + rot[i, 2, 2] * nz
    for cl in range(c_start[s], c_start[s + 1]):
        if bx * c_centre[cl, 0] + by * c_centre[cl, 1] + bz * c_centre[cl, 2] + s0 > c_rad[cl] + (
            cl_band[cl] if banded else 0.0
        ):
            continue
        for kk in range(cn_start[cl], cn_start[cl + 1]):
            k = cn_nodes[kk]
            px, py, pz = nodes[kk, 0], nodes[kk, 1], nodes[kk, 2]
            d = bx * px + by * py + bz * pz + s0
            nb_k = nd_band[kk] if banded else 0.0
            if d >= nb_k:
                continue
            si[m, 0] = k
            si[m, 1] = 2
            for a in range(3):
                sf[m, _SX + a] = rot[i, a, 0] * px + rot[i, a, 1] * py + rot[i, a, 2] * pz + pos[i, a]
            sf[m, _SN + 0] = nx
            sf[m, _SN + 1] = ny
            sf[m, _SN + 2] = nz
            sf[m, _SD] = -d
            sf[m, _SA] = areas[kk]
            sf[m, _SG] = 1.0
            sf[m, _SK] = -1.0
            sf[m, _SB] = nb_k
            m += 1
    return m


#: Fixed-point steps that find an analytic sphere's deepest point in a level-set grain.
SPHERE_STEPS = 4


@nb.njit(cache=True)
def _sphere_entry(sf, si, side, x, y, z, nx, ny, nz, depth):
    """Scratch row 0: the deepest point (x, y, z) of one side, the unit normal along the force on
    the pair's first particle, the depth."""
    si[0, 0] = 0
    si[0, 1] = side
    sf[0, _SX], sf[0, _SX + 1], sf[0, _SX + 2] = x, y, z
    sf[0, _SN], sf[0, _SN + 1], sf[0, _SN + 2] = nx, ny, nz
    sf[0, _SD] = depth
    sf[0, _SA] = 0.0
    sf[0, _SG] = 1.0
    return 1


@nb.njit(cache=True)
def _sphere_wall(i, r, pos, nx, ny, nz, offset, si, sf):
    """An analytic sphere of radius ``r`` on the plane ``n . x = offset``: (scratch rows, gap)."""
    gap = nx * pos[i, 0] + ny * pos[i, 1] + nz * pos[i, 2] - offset - r
    if gap >= 0.0:
        return 0, gap
    m = _sphere_entry(sf, si, 2, pos[i, 0] - r * nx, pos[i, 1] - r * ny, pos[i, 2] - r * nz, nx, ny, nz, -gap)
    return m, gap


@nb.njit(cache=True)
def _collect_sphere(i, j, s_i, s_j, r_i, r_j, pos, rot, phi, off, dims, origin, h, brad, si, sf):
    """The one contact of a pair with an analytic sphere: (scratch rows, gap).

    Two spheres: depth ``r_i + r_j - |x_i - x_j|`` along the line of centres. A sphere and a
    level-set grain: the depth of the sphere in the grain is its radius minus the grain's
    distance at its centre; it is evaluated at the sphere's deepest point ``c - r n``, where ``n``
    (the grain's outward normal, central differences over one grid spacing) points from the grain
    to the centre, because a grain's grid covers only a band around its surface and a large
    sphere's centre lies outside it. The gap reported for the coherence proof is the bounding
    spheres' where no contact is found, a lower bound wherever the grid ends.
    """
    if r_i > 0.0 and r_j > 0.0:
        dx, dy, dz = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        gap = dist - r_i - r_j
        if gap >= 0.0 or dist <= 0.0:
            return 0, gap
        nx, ny, nz = dx / dist, dy / dist, dz / dist
        return _sphere_entry(
            sf, si, 0, pos[i, 0] - r_i * nx, pos[i, 1] - r_i * ny, pos[i, 2] - r_i * nz, nx, ny, nz, -gap
        ), gap
    if r_i > 0.0:  # sphere i in grain j: the force on i along j's outward normal
        sphere, grain, s_g, r, sign, side = i, j, s_j, r_i, 1.0, 0
    else:  # grain i, sphere j: the force on i against i's outward normal
        sphere, grain, s_g, r, sign, side = j, i, s_i, r_j, -1.0, 1
    cx, cy, cz = pos[sphere, 0], pos[sphere, 1], pos[sphere, 2]
    ex, ey, ez = cx - pos[grain, 0], cy - pos[grain, 1], cz - pos[grain, 2]
    dist = math.sqrt(ex * ex + ey * ey + ez * ez)
    # a lower bound of the gap whatever the grid covers (the coherence proof's): bounding spheres
    bound = dist - r - brad[s_g]
    if dist <= 0.0:
        return 0, bound
    # the sphere's deepest point in the grain, p = c - r n(p) with n the grain's outward unit
    # normal (for a distance function the point of the sphere's surface where phi is least),
    # from the surface point towards the grain's centre; a few fixed-point steps
    nx, ny, nz = ex / dist, ey / dist, ez / dist
    for _ in range(SPHERE_STEPS):
        gx, gy, gz = _central_normal(
            phi, off, dims, origin, h, s_g, grain, rot, pos, cx - r * nx, cy - r * ny, cz - r * nz, 1.0
        )
        if gx == 0.0 and gy == 0.0 and gz == 0.0:
            break
        nx, ny, nz = gx, gy, gz
    px, py, pz = cx - r * nx, cy - r * ny, cz - r * nz
    qx, qy, qz = px - pos[grain, 0], py - pos[grain, 1], pz - pos[grain, 2]
    bx = rot[grain, 0, 0] * qx + rot[grain, 1, 0] * qy + rot[grain, 2, 0] * qz
    by = rot[grain, 0, 1] * qx + rot[grain, 1, 1] * qy + rot[grain, 2, 1] * qz
    bz = rot[grain, 0, 2] * qx + rot[grain, 1, 2] * qy + rot[grain, 2, 2] * qz
    value, _, _, _ = _phi(phi, off, dims, origin, h, s_g, bx, by, bz)
    if value >= 0.0:
        return 0, min(value, max(bound, 0.0))
    m = _sphere_entry(sf, si, side, px, py, pz, sign * nx, sign * ny, sign * nz, -value)
    return m, value


@nb.njit(cache=True, inline="always")
def _unit(gx, gy, gz, sign):
    """``sign`` times the unit vector along (gx, gy, gz); zero for a zero vector."""
    n = math.sqrt(gx * gx + gy * gy + gz * gz)
    if n <= 0.0:
        return 0.0, 0.0, 0.0
    return sign * gx / n, sign * gy / n, sign * gz / n


@nb.njit(cache=True)
def _central_normal(phi, off, dims, origin, h, s, b, rot, pos, x, y, z, sign):
    """Unit gradient of body ``b``'s phi at world point (x, y, z), by central differences of the
    interpolant over one grid spacing, times ``sign``, in the world frame.

    The trilinear gradient is one-sided inside a cell (biased by about h / 2R next to grid
    lines); a single contact normal per patch is worth the six extra evaluations
    (:func:`lsdem.shapes.trilinear.phi_grad_central_at`).
    """
    bx, by, bz = body_point(rot, pos, b, x, y, z)
    gx, gy, gz = phi_grad_central_at(
        phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2], origin[s, 0], origin[s, 1], origin[s, 2], h[s], bx, by, bz
    )
    ux, uy, uz = _unit(gx, gy, gz, sign)
    return world_vector(rot, b, ux, uy, uz)


@nb.njit(cache=True, inline="always")
def _proof_key(si, k):
    """The key of record ``k`` in the memory of near misses: its node and side."""
    return 2.0 * si[k, 0] + si[k, 1]


@nb.njit(cache=True, inline="always")
def _proven_apart(proof, sf, si, k, depth, grown):
    """Whether the patch whose search would start from record ``k`` (node depth ``depth``) is a
    near miss that a search from the same node proved apart by more than the pair has moved
    since (``proof[slot] = (key, bound)`` of the node's cluster slot, ``grown`` the pair's grown
    paths now; ``grown < 0``: no memory)."""
    if grown < 0.0 or depth > 0.0:
        return False
    slot = int(sf[k, _SK])
    return slot >= 0 and proof[slot, 0] == _proof_key(si, k) and proof[slot, 1] > grown


@nb.njit(cache=True, inline="always")
def _remember_proof(proof, sf, si, k, depth, reachable, grown):
    """After the search from record ``k``: keep its proof in the node's cluster slot where it
    ended outside the partner, by :data:`PROOF_SHARE` of the gap it proved; else forget it."""
    slot = int(sf[k, _SK])
    if slot < 0:
        return
    if depth <= 0.0 and reachable < 0.0:
        proof[slot, 0] = _proof_key(si, k)
        proof[slot, 1] = grown - PROOF_SHARE * reachable
    else:
        proof[slot, 1] = -np.inf


@nb.njit(cache=True, inline="always")
def _drop_start(sf, a, b, flag, value_a, value_b):
    """Of two linked nodes ``a``, ``b``, clear ``flag`` of the start column of the one with the
    smaller ``value``."""
    k = b if value_a >= value_b else a
    f = int(sf[k, _SM])
    if f & int(flag):
        sf[k, _SM] = f - flag


@nb.njit(cache=True, inline="always")
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(cache=True, inline="always")
def _point_velocity(vel, omega, b, x, y, z, px, py, pz):
    rx, ry, rz = x - px, y - py, z - pz
    return (
        vel[b, 0] + omega[b, 1] * rz - omega[b, 2] * ry,
        vel[b, 1] + omega[b, 2] * rx - omega[b, 0] * rz,
        vel[b, 2] + omega[b, 0] * ry - omega[b, 1] * rx,
    )


@nb.njit(cache=True, inline="always")
def _relative_velocity(i, j, wall, w_vel, w, vel, omega, pos, x, y, z):
    ax, ay, az = _point_velocity(vel, omega, i, x, y, z, pos[i, 0], pos[i, 1], pos[i, 2])
    if wall:
        return ax - w_vel[w, 0], ay - w_vel[w, 1], az - w_vel[w, 2]
    bx, by, bz = _point_velocity(vel, omega, j, x, y, z, pos[j, 0], pos[j, 1], pos[j, 2])
    return ax - bx, ay - by, az - bz


@nb.njit(cache=True, inline="always")
def _apply(p, i, j, wall, pos, fx, fy, fz, x, y, z, out_f, out_ti, out_tj):
    """Force (fx, fy, fz) on i at point (x, y, z); its reaction on j."""
    out_f[p, 0] += fx
    out_f[p, 1] += fy
    out_f[p, 2] += fz
    rx, ry, rz = x - pos[i, 0], y - pos[i, 1], z - pos[i, 2]
    out_ti[p, 0] += ry * fz - rz * fy
    out_ti[p, 1] += rz * fx - rx * fz
    out_ti[p, 2] += rx * fy - ry * fx
    if not wall:
        rx, ry, rz = x - pos[j, 0], y - pos[j, 1], z - pos[j, 2]
        out_tj[p, 0] -= ry * fz - rz * fy
        out_tj[p, 1] -= rz * fx - rx * fz
        out_tj[p, 2] -= rx * fy - ry * fx


@nb.njit(cache=True)
def _history_lookup(p, key, bx, by, bz, reach2, hk_in, hx_in, hp_in, claimed, hint):
    """Slot of the previous step's spring for this contact, or -1.

    Node contacts are found by key, searching from ``hint`` (node contacts keep their order from
    step to step, so the search usually stops at once); patches by the nearest unclaimed point.
    """
    best = -1
    k = hk_in.shape[1]
    if key != PATCH_KEY:
        for s in range(min(hint, k), k):
            v = hk_in[p, s]
            if v == key:
                return s
            if v == -1:  # slots are filled from 0 without gaps
                break
        for s in range(min(hint, k)):
            if hk_in[p, s] == key:
                return s
        return -1
    bd = reach2
    for s in range(hk_in.shape[1]):
        if hk_in[p, s] == PATCH_KEY and claimed[s] == 0:
            d2 = (bx - hp_in[p, s, 0]) ** 2 + (by - hp_in[p, s, 1]) ** 2 + (bz - hp_in[p, s, 2]) ** 2
            if d2 < bd:
                bd = d2
                best = s
    if best >= 0:
        claimed[best] = 1
    return best


@nb.njit(cache=True)
def _friction_prepare(
    p,
    i,
    j,
    wall,
    w,
    key,
    x,
    y,
    z,
    nx,
    ny,
    nz,
    pos,
    rot,
    vel_h,
    omega_h,
    vel_p,
    omega_p,
    w_vel,
    brad_i,
    hk_in,
    hx_in,
    hp_in,
    claimed,
    hint,
):
    """Relative velocities, body-frame point and previous spring of one tangential element."""
    ux, uy, uz = _relative_velocity(i, j, wall, w_vel, w, vel_p, omega_p, pos, x, y, z)
    un = ux * nx + uy * ny + uz * nz
    ux -= un * nx
    uy -= un * ny
    uz -= un * nz
    hx, hy, hz = _relative_velocity(i, j, wall, w_vel, w, vel_h, omega_h, pos, x, y, z)
    # body-frame point of i, to match patches between steps
    rx, ry, rz = x - pos[i, 0], y - pos[i, 1], z - pos[i, 2]
    bx = rot[i, 0, 0] * rx + rot[i, 1, 0] * ry + rot[i, 2, 0] * rz
    by = rot[i, 0, 1] * rx + rot[i, 1, 1] * ry + rot[i, 2, 1] * rz
    bz = rot[i, 0, 2] * rx + rot[i, 1, 2] * ry + rot[i, 2, 2] * rz
    slot = -1
    if hk_in.shape[1] > 0:
        slot = _history_lookup(p, key, bx, by, bz, brad_i * brad_i, hk_in, hx_in, hp_in, claimed, hint)
    xx = xy = xz = 0.0
    if slot >= 0:
        xx, xy, xz = hx_in[p, slot, 0], hx_in[p, slot, 1], hx_in[p, slot, 2]
        hint = slot + 1
    return ux, uy, uz, hx, hy, hz, bx, by, bz, xx, xy, xz, hint


@nb.njit(cache=True)
def _friction_commit(
    p,
    i,
    j,
    wall,
    w,
    key,
    x,
    y,
    z,
    fx,
    fy,
    fz,
    xx,
    xy,
    xz,
    energy,
    ux,
    uy,
    uz,
    bx,
    by,
    bz,
    pos,
    w_vel,
    hk_out,
    hx_out,
    hp_out,
    n_out,
    out_f,
    out_ti,
    out_tj,
    out_e,
    out_status,
):
    """Apply a tangential force and store its spring for the next step."""
    _apply(p, i, j, wall, pos, fx, fy, fz, x, y, z, out_f, out_ti, out_tj)
    out_e[p, E_UT] += energy
    out_e[p, E_PTAN] += fx * ux + fy * uy + fz * uz
    if hk_out.shape[1] > 0:
        if n_out < hk_out.shape[1]:
            hk_out[p, n_out] = key
            hx_out[p, n_out, 0] = xx
            hx_out[p, n_out, 1] = xy
            hx_out[p, n_out, 2] = xz
            hp_out[p, n_out, 0] = bx
            hp_out[p, n_out, 1] = by
            hp_out[p, n_out, 2] = bz
        else:
            out_status[p] = 1
        n_out += 1
    if wall:
        out_e[p, E_PWALL] += fx * w_vel[w, 0] + fy * w_vel[w, 1] + fz * w_vel[w, 2]
    return n_out


def _pair_forces(
    tangential_code,
    friction,
    rolling,
    phi,
    off,
    dims,
    origin,
    h,
    nodes,
    areas,
    brad,
    c_start,
    c_centre,
    c_rad,
    cn_start,
    cn_nodes,
    ell,
    band,
    cl_band,
    nd_band,
    sphere_r,
    pos,
    rot,
    vel_h,
    omega_h,
    vel_p,
    omega_p,
    shape,
    mat,
    mass,
    w_normal,
    w_offset,
    w_vel,
    w_mat,
    pair_i,
    pair_j,
    pair_skip,
    pair_grown,
    cl_start,
    cl_bound,
    cl_proof,
    params,
    hk_in,
    hx_in,
    hp_in,
    hk_out,
    hx_out,
    hp_out,
    out_f,
    out_ti,
    out_tj,
    out_e,
    out_gap,
    out_status,
    scratch_i,
    scratch_f,
    scratch_claim,
    records,
    n_records,
    dt,
    margin,
    link,
    w_reg,
    refine,
):
    """Forces, torques and energy terms of every candidate pair (the contact loop).

    Pairs are split into ``scratch_i.shape[0]`` contiguous chunks processed in parallel; each
    chunk owns one slice of the preallocated scratch. Every output row ``p`` depends only on pair
    ``p``, so the result does not depend on the number of threads.

    Parameters (array shapes; P pairs, N particles, W walls, K history slots per pair)
    ----------
    friction, rolling : bool
        Whether tangential and rolling laws are evaluated at all.
    phi .. brad : packed library arrays, but ``nodes`` and ``areas`` in cluster order
        (:attr:`ContactGeometry.cluster_xyz`, :attr:`ContactGeometry.cluster_area`);
        c_start .. ell : :class:`ContactGeometry` arrays.
    band (n_shapes,), cl_band (n_clusters,), nd_band (total_nodes,): candidate bands of the
        refined contact, largest per shape, per cluster and per node in cluster order (nodes with
        the partner's phi below their band are collected and refined;
        :class:`lsdem.engine.refine.CandidateBands`); zeros with ``refine = 0``.
    sphere_r (n_shapes,): radius of each shape that is an analytic sphere, 0 for level-set
        shapes: a pair with a sphere takes its one contact from the exact geometry
        (:func:`_collect_sphere`), without nodes.
    pos (N, 3), rot (N, 3, 3), vel_h, omega_h (N, 3) half-step velocities (spring increments),
    vel_p, omega_p (N, 3) predicted end-of-step velocities (damping, friction rate).
    shape, mat (N,) int64; mass (N,).
    w_normal (W, 3) unit normals into the domain, w_offset (W,) with plane ``n . x = offset``,
    w_vel (W, 3), w_mat (W,) int64.
    pair_i, pair_j (P,) int64: j >= N means wall j - N.
    pair_skip (P,) bool: pairs not checked at all (their outputs are zero, ``out_gap`` is left
        as it was): the gate of a contact surrogate.
    pair_grown (P,), cl_start (P + 1,) int64, cl_bound (T,): the temporal memory of node
        clusters (:class:`lsdem.engine.coherence.Coherence`): the motion bound of each pair now,
        and for a pair of level-set grains, from ``cl_start[p]``, one bound per cluster of i then
        one per cluster of j, read and written by :func:`_collect_grid`. Empty ``cl_bound``:
        every cluster is looked at.
    cl_proof (T, 2) or (0, 2): per cluster slot, the last near miss proved apart from a node of
        that cluster, ``(2 node + side, grown paths + PROOF_SHARE gap)``; its patch is not
        searched again from the same node while the pair's grown paths stay below the bound.
        Read and written with refinement only; empty: every near miss is searched.
    params (M, M, N_PARAMS): law parameters per material pair.
    hk_in, hx_in, hp_in (P, K), (P, K, 3), (P, K, 3): springs of the previous step (K may be 0).
    hk_out, hx_out, hp_out: same shapes, written.
    out_f, out_ti, out_tj (P, 3): force on i, torques on i and j. out_e (P, N_ENERGY).
    out_gap (P,): lower bound of the pair's node gap (min over the nodes of either particle of
        the partner's phi; negative in contact), up to the interpolation error.
    out_status (P,) int64: 1 when a pair has more friction contacts than K.
    scratch_i (C, S, 3) int64, scratch_f (C, S, N_SCRATCH), scratch_claim (C, K) int64, S >= 2 max nodes.
    records (P, Kr, N_RECORD): one row per contact patch (columns ``R_*``), written only when
        Kr > 0; n_records (P,) int64: patches of each pair, which may exceed Kr (then the rows
        past Kr are missing: the overflow the caller checks).
    dt, margin, link, w_reg : float
    refine : int
        Iterations of :func:`lsdem.engine.refine.deepest_point` for every law (0: the
        deepest node's depth and position, as sampled).
    """
    friction = friction and COMPILE_FRICTION
    rolling = rolling and COMPILE_ROLLING
    n_pairs = pair_i.shape[0]
    n_chunks = scratch_i.shape[0]
    n_total_nodes = nodes.shape[0]
    for c in nb.prange(n_chunks):
        lo = (n_pairs * c) // n_chunks
        hi = (n_pairs * (c + 1)) // n_chunks
        si = scratch_i[c]
        sf = scratch_f[c]
        claimed = scratch_claim[c]
        for p in range(lo, hi):
            n_part = pos.shape[0]
            i = pair_i[p]
            j = pair_j[p]
            wall = COMPILE_WALLS and j >= n_part
            w = j - n_part if wall else 0
            for a in range(3):
                out_f[p, a] = 0.0
                out_ti[p, a] = 0.0
                out_tj[p, a] = 0.0
            for a in range(out_e.shape[1]):
                out_e[p, a] = 0.0
            out_status[p] = 0
            n_records[p] = 0
            for s in range(hk_out.shape[1]):
                hk_out[p, s] = -1
            if pair_skip[p]:
                continue
            s_i = shape[i]
            mat_i = mat[i]
            mat_j = w_mat[w] if wall else mat[j]
            per_node = params[mat_i, mat_j, P_PER_NODE] != 0.0
            band_i = band[s_i]  # zeros without refinement
            proof_grown = -1.0  # the pair's grown paths where it keeps proofs of near misses, else < 0
            m = 0
            analytic = sphere_r[s_i] > 0.0
            if wall and analytic:
                m, out_gap[p] = _sphere_wall(
                    i, sphere_r[s_i], pos, w_normal[w, 0], w_normal[w, 1], w_normal[w, 2], w_offset[w], si, sf
                )
                mstar = mass[i]
                spacing = ell[s_i]
                scale = 1.0
            elif wall:
                out_gap[p] = (
                    w_normal[w, 0] * pos[i, 0]
                    + w_normal[w, 1] * pos[i, 1]
                    + w_normal[w, 2] * pos[i, 2]
                    - w_offset[w]
                    - brad[s_i]
                    - band_i
                )
                m = _collect_wall(
                    i,
                    s_i,
                    rot,
                    pos,
                    w_normal[w, 0],
                    w_normal[w, 1],
                    w_normal[w, 2],
                    w_offset[w],
                    band_i,
                    cl_band,
                    nd_band,
                    nodes,
                    areas,
                    brad,
                    c_start,
                    c_centre,
                    c_rad,
                    cn_start,
                    cn_nodes,
                    si,
                    sf,
                    0,
                )
                mstar = mass[i]
                spacing = ell[s_i]
                scale = 1.0
            else:
                s_j = shape[j]
                band_j = band[s_j]
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                reach = brad[s_i] + brad[s_j] + max(margin, band_i, band_j)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 > reach * reach:
                    out_gap[p] = math.sqrt(r2) - brad[s_i] - brad[s_j] - max(band_i, band_j)
                    continue
                if analytic or sphere_r[s_j] > 0.0:
                    analytic = True
                    m, out_gap[p] = _collect_sphere(
                        i, j, s_i, s_j, sphere_r[s_i], sphere_r[s_j], pos, rot, phi, off, dims, origin, h, brad, si, sf
                    )
                else:
                    base = cl_start[p] if cl_bound.shape[0] > 0 else 0
                    grown = pair_grown[p] if cl_bound.shape[0] > 0 else 0.0
                    if cl_proof.shape[0] > 0:
                        proof_grown = grown
                    # q = Rj^T Ri maps i-body to j-body; t = Rj^T (xi - xj)
                    q = (
                        rot[j, 0, 0] * rot[i, 0, 0] + rot[j, 1, 0] * rot[i, 1, 0] + rot[j, 2, 0] * rot[i, 2, 0],
                        rot[j, 0, 0] * rot[i, 0, 1] + rot[j, 1, 0] * rot[i, 1, 1] + rot[j, 2, 0] * rot[i, 2, 1],
                        rot[j, 0, 0] * rot[i, 0, 2] + rot[j, 1, 0] * rot[i, 1, 2] + rot[j, 2, 0] * rot[i, 2, 2],
                        rot[j, 0, 1] * rot[i, 0, 0] + rot[j, 1, 1] * rot[i, 1, 0] + rot[j, 2, 1] * rot[i, 2, 0],
                        rot[j, 0, 1] * rot[i, 0, 1] + rot[j, 1, 1] * rot[i, 1, 1] + rot[j, 2, 1] * rot[i, 2, 1],
                        rot[j, 0, 1] * rot[i, 0, 2] + rot[j, 1, 1] * rot[i, 1, 2] + rot[j, 2, 1] * rot[i, 2, 2],
                        rot[j, 0, 2] * rot[i, 0, 0] + rot[j, 1, 2] * rot[i, 1, 0] + rot[j, 2, 2] * rot[i, 2, 0],
                        rot[j, 0, 2] * rot[i, 0, 1] + rot[j, 1, 2] * rot[i, 1, 1] + rot[j, 2, 2] * rot[i, 2, 1],
                        rot[j, 0, 2] * rot[i, 0, 2] + rot[j, 1, 2] * rot[i, 1, 2] + rot[j, 2, 2] * rot[i, 2, 2],
                    )
                    t = (
                        rot[j, 0, 0] * dx + rot[j, 1, 0] * dy + rot[j, 2, 0] * dz,
                        rot[j, 0, 1] * dx + rot[j, 1, 1] * dy + rot[j, 2, 1] * dz,
                        rot[j, 0, 2] * dx + rot[j, 1, 2] * dy + rot[j, 2, 2] * dz,
                    )
                    m, gap_i = _collect_grid(
                        0,
                        s_i,
                        s_j,
                        i,
                        j,
                        rot,
                        rot,
                        pos,
                        q,
                        t,
                        1.0,
                        margin,
                        band_i,
                        cl_band,
                        nd_band,
                        phi,
                        off,
                        dims,
                        origin,
                        h,
                        nodes,
                        areas,
                        brad,
                        c_start,
                        c_centre,
                        c_rad,
                        cn_start,
                        cn_nodes,
                        si,
                        sf,
                        0,
                        cl_bound,
                        base,
                        grown,
                    )
                    qt = (q[0], q[3], q[6], q[1], q[4], q[7], q[2], q[5], q[8])
                    tt = (
                        -(q[0] * t[0] + q[3] * t[1] + q[6] * t[2]),
                        -(q[1] * t[0] + q[4] * t[1] + q[7] * t[2]),
                        -(q[2] * t[0] + q[5] * t[1] + q[8] * t[2]),
                    )
                    m, gap_j = _collect_grid(
                        1,
                        s_j,
                        s_i,
                        j,
                        i,
                        rot,
                        rot,
                        pos,
                        qt,
                        tt,
                        -1.0,
                        margin,
                        band_j,
                        cl_band,
                        nd_band,
                        phi,
                        off,
                        dims,
                        origin,
                        h,
                        nodes,
                        areas,
                        brad,
                        c_start,
                        c_centre,
                        c_rad,
                        cn_start,
                        cn_nodes,
                        si,
                        sf,
                        m,
                        cl_bound,
                        base + c_start[s_i + 1] - c_start[s_i],
                        grown,
                    )
                    out_gap[p] = min(gap_i, gap_j)
                mstar = mass[i] * mass[j] / (mass[i] + mass[j])
                spacing = max(ell[s_i], ell[s_j])
                scale = 0.5
            if m == 0:
                continue
            kn = params[mat_i, mat_j, P_KN]
            kt_ratio = params[mat_i, mat_j, P_KT_RATIO]
            alpha = params[mat_i, mat_j, P_ALPHA]
            mu = params[mat_i, mat_j, P_MU]
            mu_r = params[mat_i, mat_j, P_MU_ROLL]
            eta_v = params[mat_i, mat_j, P_ETA_T]
            alpha_t = params[mat_i, mat_j, P_ALPHA_T]
            dcode = int(params[mat_i, mat_j, P_DAMPING])
            lcode = int(params[mat_i, mat_j, P_LAW])

            # connected patches by union-find on node distance; for the refined contact also the
            # starts of its searches: the nodes deeper than every node of their own side linked to
            # them (flag 1), and those whose depth plus band, how deep the surface they stand for
            # may reach, is the largest so (flag 2). A corner's tip and the face under it both
            # start one, and so does a candidate next to a shallower node, so the patch's depth
            # does not jump as its deepest node passes from one side or one bump to another
            searched = refine > 0 and not analytic
            for a in range(m):
                si[a, 2] = a
                sf[a, _SM] = 3.0
            lk2 = (link * spacing) ** 2
            for a in range(m):
                for b in range(a + 1, m):
                    d2 = (sf[a, 0] - sf[b, 0]) ** 2 + (sf[a, 1] - sf[b, 1]) ** 2 + (sf[a, 2] - sf[b, 2]) ** 2
                    if d2 < lk2:
                        if searched and si[a, 1] == si[b, 1]:
                            _drop_start(sf, a, b, 1.0, sf[a, _SD], sf[b, _SD])
                            _drop_start(sf, a, b, 2.0, sf[a, _SD] + sf[a, _SB], sf[b, _SD] + sf[b, _SB])
                        ra = _find(si[:, 2], a)
                        rb = _find(si[:, 2], b)
                        if ra != rb:
                            if ra < rb:
                                si[rb, 2] = ra
                            else:
                                si[ra, 2] = rb
            for a in range(m):
                si[a, 2] = _find(si[:, 2], a)
            for s in range(claimed.shape[0]):
                claimed[s] = 0

            n_out = 0
            hint = 0
            n_patches = 0
            max_depth = 0.0
            for root in range(m):
                if si[root, 2] != root:
                    continue
                # ---- aggregate the patch
                dA = -np.inf
                kA = -1
                dB = -np.inf
                kB = -1
                fex = fey = fez = 0.0
                pcx = pcy = pcz = 0.0
                fsum = 0.0
                asum = 0.0
                ue_nodes = 0.0
                for a in range(root, m):
                    if si[a, 2] != root:
                        continue
                    d = sf[a, _SD]
                    if si[a, 1] == 1:
                        if d > dB:
                            dB = d
                            kB = a
                    elif d > dA:
                        dA = d
                        kA = a
                    if per_node and d > 0.0:  # candidates of a refined patch add nothing
                        kk = scale * kn * sf[a, _SA]
                        fk, _, uk = normal_force(d, kk, lcode)
                        fk *= sf[a, _SG]  # exact -grad of s k a d^2 / 2 with d = -phi
                        fex += fk * sf[a, _SN]
                        fey += fk * sf[a, _SN + 1]
                        fez += fk * sf[a, _SN + 2]
                        pcx += fk * sf[a, _SX]
                        pcy += fk * sf[a, _SX + 1]
                        pcz += fk * sf[a, _SX + 2]
                        fsum += fk
                        asum += sf[a, _SA]
                        ue_nodes += uk
                w_nodes = 1.0  # a refined per-node patch: the share of its nodes (the rest: the model's)
                fit = 0.0  # and the model's force along its normal, applied at the patch point
                gx_fit = gy_fit = gz_fit = 0.0
                if per_node and not searched:
                    depth = max(dA, dB)
                    fe = math.sqrt(fex * fex + fey * fey + fez * fez)
                    if fe <= 0.0 or fsum <= 0.0:
                        continue
                    nx, ny, nz = fex / fe, fey / fe, fez / fe
                    px, py, pz = pcx / fsum, pcy / fsum, pcz / fsum
                    stiff = scale * kn * asum
                    ue = ue_nodes
                else:
                    # the deepest point of each side, searched along its surface from the patch's
                    # starts; the first step is the Newton step of two touching spheres of the
                    # bounding radii
                    r_step = 0.0
                    refined = searched
                    k0 = -1
                    if refined:
                        r_step = brad[s_i] if wall else brad[s_i] * brad[shape[j]] / (brad[s_i] + brad[shape[j]])
                    wnx = wny = wnz = woff = 0.0
                    if wall:
                        wnx, wny, wnz, woff = w_normal[w, 0], w_normal[w, 1], w_normal[w, 2], w_offset[w]
                    ax = ay = az = bx = by = bz = 0.0
                    gax = gay = gaz = gbx = gby = gbz = 0.0
                    reachable = np.inf
                    if refined:
                        k0 = kA if dA >= dB else kB
                        if _proven_apart(cl_proof, sf, si, k0, max(dA, dB), proof_grown):
                            continue  # a near miss its last search proved apart: it still is
                        dA = dB = -np.inf
                        reachable = -np.inf
                        for a in range(root, m):
                            if si[a, 2] != root or sf[a, _SM] <= 0.0:
                                continue
                            side_b = si[a, 1] == 1
                            if side_b:
                                s_a, b_a, s_b, b_b = shape[j], j, s_i, i
                            else:  # a wall's partner shape is unused (and j no particle)
                                s_a, b_a, s_b, b_b = s_i, i, s_i if wall else shape[j], j
                            qx, qy, qz, dq, gqx, gqy, gqz, rq = deepest_point(
                                phi,
                                off,
                                dims,
                                origin,
                                h,
                                rot,
                                pos,
                                s_a,
                                b_a,
                                s_b,
                                b_b,
                                wall,
                                wnx,
                                wny,
                                wnz,
                                woff,
                                sf[a, _SX],
                                sf[a, _SX + 1],
                                sf[a, _SX + 2],
                                r_step,
                                ell[s_a],
                                refine,
                                sf[a, _SD] <= 0.0,
                            )
                            reachable = max(reachable, rq)
                            if side_b and dq > dB:
                                bx, by, bz, dB, gbx, gby, gbz = qx, qy, qz, dq, gqx, gqy, gqz
                            elif not side_b and dq > dA:
                                ax, ay, az, dA, gax, gay, gaz = qx, qy, qz, dq, gqx, gqy, gqz
                        # the deeper side alone sets the point and the normal: the patch's depth
                        # is the larger of the two, and its gradient is that side's normal (a
                        # mean of the two normals, which differ where a corner meets a face,
                        # would not be a gradient, and would pump energy into a lasting contact)
                        if dA >= dB:
                            dB = -np.inf
                        else:
                            dA = -np.inf
                    else:
                        if kA >= 0:
                            ax, ay, az = sf[kA, _SX], sf[kA, _SX + 1], sf[kA, _SX + 2]
                        if kB >= 0:
                            bx, by, bz = sf[kB, _SX], sf[kB, _SX + 1], sf[kB, _SX + 2]
                    depth = max(dA, dB)
                    if refined and proof_grown >= 0.0:
                        _remember_proof(cl_proof, sf, si, k0, depth, reachable, proof_grown)
                    if depth <= 0.0:
                        continue  # candidates only: the surfaces do not reach each other
                    nx = ny = nz = 0.0
                    px = py = pz = 0.0
                    cnt = 0.0
                    if dA > 0.0:
                        if wall or analytic:  # the plane's normal, or the exact one of a sphere
                            gx, gy, gz = sf[kA, _SN], sf[kA, _SN + 1], sf[kA, _SN + 2]
                        elif refined:
                            gx, gy, gz = _unit(gax, gay, gaz, 1.0)
                        else:
                            gx, gy, gz = _central_normal(
                                phi, off, dims, origin, h, shape[j], j, rot, pos, ax, ay, az, 1.0
                            )
                        nx += gx
                        ny += gy
                        nz += gz
                        px += ax + 0.5 * dA * gx
                        py += ay + 0.5 * dA * gy
                        pz += az + 0.5 * dA * gz
                        cnt += 1.0
                    if dB > 0.0:
                        if analytic:
                            gx, gy, gz = sf[kB, _SN], sf[kB, _SN + 1], sf[kB, _SN + 2]
                        elif refined:
                            gx, gy, gz = _unit(gbx, gby, gbz, -1.0)
                        else:
                            gx, gy, gz = _central_normal(phi, off, dims, origin, h, s_i, i, rot, pos, bx, by, bz, -1.0)
                        nx += gx
                        ny += gy
                        nz += gz
                        px += bx - 0.5 * dB * gx
                        py += by - 0.5 * dB * gy
                        pz += bz - 0.5 * dB * gz
                        cnt += 1.0
                    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
                    if nn <= 0.0:
                        continue
                    nx, ny, nz = nx / nn, ny / nn, nz / nn
                    px, py, pz = px / cnt, py / cnt, pz / cnt
                    gmag = 1.0
                    if refined and not wall:
                        # the exact gradient of the law's energy u(depth): the partner's field
                        # has |grad phi| below 1 next to its corners and medial axis
                        if dA > dB:
                            gmag = math.sqrt(gax * gax + gay * gay + gaz * gaz)
                        else:
                            gmag = math.sqrt(gbx * gbx + gby * gby + gbz * gbz)
                    if not per_node:
                        fe, stiff, ue = normal_force(depth, kn, lcode)
                        fe *= gmag
                    else:
                        # a per-area law over the overlap's quadratic model, T = depth - y.K.y/2
                        # in the contact plane: its area element is 2 pi / sqrt(det K) dT, so the
                        # force is that times the law's energy u(depth), the same wherever the
                        # grain's nodes lie; a large, conforming patch keeps its nodes
                        rho = RING * spacing
                        k_min, k_max = overlap_curvature(
                            phi,
                            off,
                            dims,
                            origin,
                            h,
                            rot,
                            pos,
                            s_i,
                            i,
                            s_i if wall else shape[j],
                            j,
                            wall,
                            wnx,
                            wny,
                            wnz,
                            woff,
                            px,
                            py,
                            pz,
                            nx,
                            ny,
                            nz,
                            rho,
                        )
                        w_nodes = node_share(depth, k_min, spacing)
                        stiff = ue = 0.0
                        if w_nodes < 1.0:
                            c_fit = (1.0 - w_nodes) * 2.0 * math.pi / math.sqrt(k_min * k_max)
                            f_d, _, u_d = normal_force(depth, kn, lcode)
                            _, _, u_h = normal_force(0.5 * depth, kn, lcode)
                            fit = c_fit * u_d * gmag
                            stiff = c_fit * f_d
                            ue = c_fit * depth * (4.0 * u_h + u_d) / 6.0  # Simpson: exact to cubic u
                        gx_fit, gy_fit, gz_fit = nx, ny, nz
                        tx, ty, tz = fit * nx, fit * ny, fit * nz
                        if w_nodes > 0.0:
                            tx += w_nodes * fex
                            ty += w_nodes * fey
                            tz += w_nodes * fez
                            stiff += w_nodes * scale * kn * asum
                            ue += w_nodes * ue_nodes
                        fe = math.sqrt(tx * tx + ty * ty + tz * tz)
                        if fe <= 0.0:
                            continue
                        nx, ny, nz = tx / fe, ty / fe, tz / fe
                n_patches += 1
                max_depth = max(max_depth, depth)
                # ---- normal damping at the patch centre
                ux, uy, uz = _relative_velocity(i, j, wall, w_vel, w, vel_p, omega_p, pos, px, py, pz)
                un = ux * nx + uy * ny + uz * nz
                c = 2.0 * alpha * math.sqrt(stiff * mstar)
                fn = damping_select(fe, un, c, dcode)
                f0x, f0y, f0z = out_f[p, 0], out_f[p, 1], out_f[p, 2]
                out_e[p, E_UN] += ue
                out_e[p, E_PDAMP] -= (fn - fe) * un
                if per_node:
                    for a in range(root, m if w_nodes > 0.0 else root):
                        if si[a, 2] != root or sf[a, _SD] <= 0.0:
                            continue
                        fk, _, _ = normal_force(sf[a, _SD], scale * kn * sf[a, _SA], lcode)
                        fk *= w_nodes * sf[a, _SG]  # exact -grad of s k a d^2 / 2 with d = -phi
                        _apply(
                            p,
                            i,
                            j,
                            wall,
                            pos,
                            fk * sf[a, _SN],
                            fk * sf[a, _SN + 1],
                            fk * sf[a, _SN + 2],
                            sf[a, _SX],
                            sf[a, _SX + 1],
                            sf[a, _SX + 2],
                            out_f,
                            out_ti,
                            out_tj,
                        )
                    # damping, and the model's force of a refined patch, at the patch point
                    fd = fn - fe
                    fx, fy, fz = fd * nx + fit * gx_fit, fd * ny + fit * gy_fit, fd * nz + fit * gz_fit
                    _apply(p, i, j, wall, pos, fx, fy, fz, px, py, pz, out_f, out_ti, out_tj)
                else:
                    _apply(p, i, j, wall, pos, fn * nx, fn * ny, fn * nz, px, py, pz, out_f, out_ti, out_tj)
                if wall:
                    out_e[p, E_PWALL] += fn * (nx * w_vel[w, 0] + ny * w_vel[w, 1] + nz * w_vel[w, 2])
                # ---- friction: per node (per-node laws) or per patch
                if friction:
                    if per_node and not searched:
                        share = fn / fe
                        for a in range(root, m):
                            if si[a, 2] != root:
                                continue
                            kk = scale * kn * sf[a, _SA]
                            fk, _, _ = normal_force(sf[a, _SD], kk, lcode)
                            fk *= sf[a, _SG]  # exact -grad of s k a d^2 / 2 with d = -phi
                            kt = kt_ratio * kk
                            eta = eta_v * sf[a, _SA] / asum + 2.0 * alpha_t * math.sqrt(kt * mstar)
                            key = si[a, 1] * n_total_nodes + si[a, 0]
                            ex, ey, ez = sf[a, _SX], sf[a, _SX + 1], sf[a, _SX + 2]
                            enx, eny, enz = sf[a, _SN], sf[a, _SN + 1], sf[a, _SN + 2]
                            ux, uy, uz, hx, hy, hz, bx, by, bz, xx, xy, xz, hint = _friction_prepare(
                                p,
                                i,
                                j,
                                wall,
                                w,
                                key,
                                ex,
                                ey,
                                ez,
                                enx,
                                eny,
                                enz,
                                pos,
                                rot,
                                vel_h,
                                omega_h,
                                vel_p,
                                omega_p,
                                w_vel,
                                brad[s_i],
                                hk_in,
                                hx_in,
                                hp_in,
                                claimed,
                                hint,
                            )
                            fx, fy, fz, xx, xy, xz, energy = tangential_select(
                                tangential_code,
                                xx,
                                xy,
                                xz,
                                enx,
                                eny,
                                enz,
                                ux,
                                uy,
                                uz,
                                hx,
                                hy,
                                hz,
                                fk * share,
                                kt,
                                mu,
                                eta,
                                dt,
                            )
                            n_out = _friction_commit(
                                p,
                                i,
                                j,
                                wall,
                                w,
                                key,
                                ex,
                                ey,
                                ez,
                                fx,
                                fy,
                                fz,
                                xx,
                                xy,
                                xz,
                                energy,
                                ux,
                                uy,
                                uz,
                                bx,
                                by,
                                bz,
                                pos,
                                w_vel,
                                hk_out,
                                hx_out,
                                hp_out,
                                n_out,
                                out_f,
                                out_ti,
                                out_tj,
                                out_e,
                                out_status,
                            )
                    else:
                        kt = kt_ratio * stiff
                        eta = eta_v + 2.0 * alpha_t * math.sqrt(kt * mstar)
                        ux, uy, uz, hx, hy, hz, bx, by, bz, xx, xy, xz, hint = _friction_prepare(
                            p,
                            i,
                            j,
                            wall,
                            w,
                            PATCH_KEY,
                            px,
                            py,
                            pz,
                            nx,
                            ny,
                            nz,
                            pos,
                            rot,
                            vel_h,
                            omega_h,
                            vel_p,
                            omega_p,
                            w_vel,
                            brad[s_i],
                            hk_in,
                            hx_in,
                            hp_in,
                            claimed,
                            hint,
                        )
                        fx, fy, fz, xx, xy, xz, energy = tangential_select(
                            tangential_code, xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt
                        )
                        n_out = _friction_commit(
                            p,
                            i,
                            j,
                            wall,
                            w,
                            PATCH_KEY,
                            px,
                            py,
                            pz,
                            fx,
                            fy,
                            fz,
                            xx,
                            xy,
                            xz,
                            energy,
                            ux,
                            uy,
                            uz,
                            bx,
                            by,
                            bz,
                            pos,
                            w_vel,
                            hk_out,
                            hx_out,
                            hp_out,
                            n_out,
                            out_f,
                            out_ti,
                            out_tj,
                            out_e,
                            out_status,
                        )
                # ---- rolling resistance per patch
                if rolling:
                    wx = omega_p[i, 0] - (0.0 if wall else omega_p[j, 0])
                    wy = omega_p[i, 1] - (0.0 if wall else omega_p[j, 1])
                    wz = omega_p[i, 2] - (0.0 if wall else omega_p[j, 2])
                    ri = math.sqrt((px - pos[i, 0]) ** 2 + (py - pos[i, 1]) ** 2 + (pz - pos[i, 2]) ** 2)
                    r_eff = ri
                    if not wall:
                        rj = math.sqrt((px - pos[j, 0]) ** 2 + (py - pos[j, 1]) ** 2 + (pz - pos[j, 2]) ** 2)
                        r_eff = ri * rj / (ri + rj)
                    tx, ty, tz, pr = rolling_constant(wx, wy, wz, nx, ny, nz, fn, r_eff, mu_r, w_reg)
                    out_ti[p, 0] += tx
                    out_ti[p, 1] += ty
                    out_ti[p, 2] += tz
                    if not wall:
                        out_tj[p, 0] -= tx
                        out_tj[p, 1] -= ty
                        out_tj[p, 2] -= tz
                    out_e[p, E_PROLL] += pr
                # ---- the patch's record
                r = n_records[p]
                if r < records.shape[1]:
                    records[p, r, R_POINT] = px
                    records[p, r, R_POINT + 1] = py
                    records[p, r, R_POINT + 2] = pz
                    records[p, r, R_NORMAL] = nx
                    records[p, r, R_NORMAL + 1] = ny
                    records[p, r, R_NORMAL + 2] = nz
                    records[p, r, R_DEPTH] = depth
                    records[p, r, R_FN] = fn
                    records[p, r, R_FORCE] = out_f[p, 0] - f0x
                    records[p, r, R_FORCE + 1] = out_f[p, 1] - f0y
                    records[p, r, R_FORCE + 2] = out_f[p, 2] - f0z
                n_records[p] = r + 1
            out_e[p, E_DEPTH] = max_depth
            out_e[p, E_PATCHES] = n_patches


_KERNELS: dict = {}


_INLINED: list = []  # digest of the modules the loop inlines, computed once


def _source_key() -> str:
    """Digest of the registered laws and of the modules the loop inlines.

    Numba's on-disk cache of a function checks only its own file: a change in a module it
    inlines (the laws, the interpolation, the refinement) would otherwise leave a stale loop.
    """
    if not _INLINED:
        import hashlib
        import inspect

        h = hashlib.sha256()
        for module in inlined_modules():
            h.update(inspect.getsource(module).encode())
        _INLINED.append(h.hexdigest()[:12])
    return f"{registry_key()}{_INLINED[0]}"


def inlined_modules() -> tuple:
    """The modules whose kernels the contact loop compiles into itself (the normal laws aside,
    which :func:`lsdem.engine.laws.normal.registry_key` covers)."""
    from ..shapes import cubic, trilinear
    from . import frames, pair_table, refine
    from .laws import damping, rolling, tangential

    return (frames, pair_table, refine, cubic, trilinear, damping, rolling, tangential)


def contact_kernel(parallel: bool):
    """The contact loop compiled for the normal laws registered now (cached on disk).

    Parameters
    ----------
    parallel : bool
        True: multi-threaded over chunks of pairs; False: on the calling thread only (no thread
        start-up: faster for a few pairs). The result is the same.

    Returns
    -------
    numba dispatcher
        With the arguments of :func:`_pair_forces`. One compiled loop (and one cache entry) per
        set of registered laws (:func:`lsdem.engine.laws.normal.registry_key`) and version of the
        modules it inlines.
    """
    key = (_source_key(), bool(parallel))
    if key not in _KERNELS:
        name = f"pair_forces_{'parallel' if parallel else 'serial'}_{key[0]}"
        _KERNELS[key] = nb.njit(cache=True, parallel=bool(parallel))(
            variant(_pair_forces, name, {"normal_force": dispatcher()})
        )
    return _KERNELS[key]


def specialised_pair_forces(friction: bool = True, rolling: bool = True, walls: bool = True, parallel=False):
    """The contact loop compiled without the parts switched off here (not cached).

    A scene that uses none of a part runs the shipped loop with that part skipped by a flag;
    comparing it with this copy, where the part is not compiled at all, measures the cost of
    the unused part. Arguments are those of :func:`contact_kernel`'s loop; a switched-off part
    must be unused by the scene (its flag False, no walls).
    """
    consts = {
        "COMPILE_FRICTION": bool(friction),
        "COMPILE_ROLLING": bool(rolling),
        "COMPILE_WALLS": bool(walls),
        "normal_force": dispatcher(),
    }
    name = "pair_forces_" + "".join(k[8].lower() if v else "x" for k, v in consts.items() if k.startswith("COMP"))
    return nb.njit(cache=False, parallel=parallel)(variant(_pair_forces, name, consts))


@nb.njit(cache=True)
def reduce_pairs(pair_i, pair_j, out_f, out_ti, out_tj, force, torque):
    """Add the per-pair forces and torques to the particles, in pair order (deterministic).

    ``force`` and ``torque`` (N, 3) are accumulated into (not zeroed).
    """
    n = force.shape[0]
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        for a in range(3):
            force[i, a] += out_f[p, a]
            torque[i, a] += out_ti[p, a]
        if j < n:
            for a in range(3):
                force[j, a] -= out_f[p, a]
                torque[j, a] += out_tj[p, a]


@nb.njit(cache=True)
def sum_energies(out_e, totals):
    """Column sums of the per-pair energy buffer, in pair order (deterministic)."""
    for a in range(totals.shape[0]):
        totals[a] = 0.0
    for p in range(out_e.shape[0]):
        for a in range(totals.shape[0]):
            totals[a] += out_e[p, a]
