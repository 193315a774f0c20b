"""Plain-numpy reference implementations used as oracles for the engine's kernels."""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def rotation(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def naive_pairs(pos, radius, skin):
    """All pairs (i < j) with bounding spheres closer than ``skin``, by brute force."""
    n = len(pos)
    out = []
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(pos[i] - pos[j]) < radius[i] + radius[j] + skin:
                out.append((i, j))
    return out


def _inside(packed, s_src, s_dst, R_src, x_src, R_dst, x_dst):
    """World positions, depths, unit partner normals of the nodes of src inside dst (no culling)."""
    p = packed.nodes_of(s_src) @ R_src.T + x_src
    local = (p - x_dst) @ R_dst
    phi, grad = packed.evaluate(s_dst, local)
    sel = phi < 0
    lo = packed.node_start[s_src]
    g = grad[sel] @ R_dst.T
    gn = np.linalg.norm(g, axis=1)
    return p[sel], -phi[sel], g / gn[:, None], gn, packed.node_areas[lo : lo + len(phi)][sel]


def _central(packed, s, R, x, point):
    local = (point - x) @ R
    e = 0.5 * packed.grid_spacing[s]
    g = np.array(
        [
            packed.evaluate(s, (local + e * d)[None])[0][0] - packed.evaluate(s, (local - e * d)[None])[0][0]
            for d in np.eye(3)
        ]
    )
    return R @ (g / np.linalg.norm(g))


def _naive_patches(packed, pos, rot, shape_id, link):
    """Every contact patch of every particle pair: (i, j, x, depth, normal on i, |grad|, area,
    side) of its penetrating nodes, patches linked within ``link`` node spacings (no culling)."""
    n = len(pos)
    ell = [
        np.sqrt(packed.node_areas[packed.node_start[s] : packed.node_start[s + 1]].mean())
        for s in range(packed.n_shapes)
    ]
    for i in range(n):
        for j in range(i + 1, n):
            si, sj = shape_id[i], shape_id[j]
            a = _inside(packed, si, sj, rot[i], pos[i], rot[j], pos[j])
            b = _inside(packed, sj, si, rot[j], pos[j], rot[i], pos[i])
            x = np.concatenate([a[0], b[0]])
            if not len(x):
                continue
            d = np.concatenate([a[1], b[1]])
            nrm = np.concatenate([a[2], -b[2]])  # direction of the force on i
            gn = np.concatenate([a[3], b[3]])
            area = np.concatenate([a[4], b[4]])
            side = np.r_[np.zeros(len(a[0])), np.ones(len(b[0]))]
            dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
            adj = coo_matrix(dist < link * max(ell[si], ell[sj]))
            _, label = connected_components(adj, directed=False)
            for lab in np.unique(label):
                m = label == lab
                yield i, j, x[m], d[m], nrm[m], gn[m], area[m], side[m]


def _linear_geometry(packed, shape_id, rot, pos, i, j, x, d, side):
    """Point and unit normal of a per-patch law: the partners' central normals at the deepest
    node of each side, the middle of the overlap there."""
    normal, point = np.zeros(3), []
    for s in (0, 1):
        ms = side == s
        if not ms.any():
            continue
        k = np.flatnonzero(ms)[np.argmax(d[ms])]
        g = (
            _central(packed, shape_id[j], rot[j], pos[j], x[k])
            if s == 0
            else -_central(packed, shape_id[i], rot[i], pos[i], x[k])
        )
        normal += g
        point.append(x[k] + (0.5 if s == 0 else -0.5) * d[k] * g)
    return np.mean(point, axis=0), normal / np.linalg.norm(normal)


def naive_patches(packed, pos, quat, shape_id, link=2.5):
    """Contact patches of every particle pair with the per-patch laws' geometry: a list of
    (i, j, point (3,), normal on i (3,), depth)."""
    rot = [rotation(q) for q in quat]
    out = []
    for i, j, x, d, _, _, _, side in _naive_patches(packed, pos, rot, shape_id, link):
        point, normal = _linear_geometry(packed, shape_id, rot, pos, i, j, x, d, side)
        out.append((i, j, point, normal, float(d.max())))
    return out


def naive_forces(packed, pos, quat, shape_id, kn, law, link=2.5):
    """Frictionless, undamped contact forces and torques (N, 3) of every particle pair."""
    n = len(pos)
    rot = [rotation(q) for q in quat]
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    for i, j, x, d, nrm, gn, area, side in _naive_patches(packed, pos, rot, shape_id, link):
        if law == "volumetric":
            f = (0.5 * kn * area * d * gn)[:, None] * nrm
            force[i] += f.sum(0)
            force[j] -= f.sum(0)
            torque[i] += np.cross(x - pos[i], f).sum(0)
            torque[j] -= np.cross(x - pos[j], f).sum(0)
            continue
        p, normal = _linear_geometry(packed, shape_id, rot, pos, i, j, x, d, side)
        f = kn * d.max() * normal
        force[i] += f
        force[j] -= f
        torque[i] += np.cross(p - pos[i], f)
        torque[j] -= np.cross(p - pos[j], f)
    return force, torque


def naive_wall_forces(packed, pos, quat, shape_id, normal, offset, kn, law, link=2.5):
    """Frictionless, undamped forces and torques (N, 3) of every particle on one wall plane, and
    the number of contact patches of each particle (connected sets of penetrating nodes)."""
    normal = np.asarray(normal, dtype=float)
    n = len(pos)
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    patches = np.zeros(n, int)
    for i in range(n):
        s = shape_id[i]
        lo, hi = packed.node_start[s], packed.node_start[s + 1]
        x = packed.nodes_of(s) @ rotation(quat[i]).T + pos[i]
        d = offset - x @ normal
        sel = d > 0
        if not sel.any():
            continue
        x, d, area = x[sel], d[sel], packed.node_areas[lo:hi][sel]
        ell = np.sqrt(packed.node_areas[lo:hi].mean())
        dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
        _, label = connected_components(coo_matrix(dist < link * ell), directed=False)
        for lab in np.unique(label):
            m = label == lab
            patches[i] += 1
            if law == "volumetric":
                f = (kn * area[m] * d[m])[:, None] * normal
                force[i] += f.sum(0)
                torque[i] += np.cross(x[m] - pos[i], f).sum(0)
                continue
            k = np.flatnonzero(m)[np.argmax(d[m])]
            f = kn * d[k] * normal
            force[i] += f
            torque[i] += np.cross(x[k] + 0.5 * d[k] * normal - pos[i], f)
    return force, torque, patches


def naive_node_gap(packed, pos, quat, shape_id, i, j):
    """Minimum over the nodes of either particle of the partner's phi, every node evaluated."""
    Ri, Rj = rotation(quat[i]), rotation(quat[j])
    gaps = []
    for s_src, s_dst, R_src, x_src, R_dst, x_dst in (
        (shape_id[i], shape_id[j], Ri, pos[i], Rj, pos[j]),
        (shape_id[j], shape_id[i], Rj, pos[j], Ri, pos[i]),
    ):
        p = packed.nodes_of(s_src) @ R_src.T + x_src
        phi, _ = packed.evaluate(s_dst, (p - x_dst) @ R_dst)
        gaps.append(phi.min())
    return min(gaps)
