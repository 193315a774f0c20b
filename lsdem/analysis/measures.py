"""Micromechanics of a packing: packing fraction, coordination, fabric, stress, and their evolution.

Everything here works on plain arrays (positions, quaternions, contact lists) or reads them
from a :class:`lsdem.Simulation`; nothing needs pandas or torch. SI units throughout.

Definitions
-----------
Packing fraction of a region (an axis-aligned box ``[lower, upper]``)
    ``phi = sum_p V_p^box / V_box`` with ``V_p^box`` the part of grain ``p`` inside the box.
    Grains whose bounding sphere lies wholly inside count with their full volume
    (``PackedLibrary.volume``), those wholly outside not at all. A grain the box cuts counts
    with ``f_p V_p``: ``f_p`` is the fraction of the points of a regular ``resolution^3``
    grid over the grain's bounding cube that are inside the grain (``phi < 0`` of its level
    set) and inside the box. For a plane cut the error of ``f_p`` is a fraction of a sample
    spacing over the grain size, about 0.5 % of a cut grain's volume at ``resolution = 24``.
    Overlapping grains count twice where they overlap (the engine's overlaps are a small
    fraction of a percent of a grain). ``method="centroid"`` counts whole grains whose centre
    of mass is inside instead: no sampling, an error of up to the volume of the grains the box
    cuts (it averages out only for large boxes: use it for regions many grains across).

Coordination
    The contacts of a particle are its distinct partners (a pair with several contact patches
    is one contact). ``Z = 2 C / N`` for C grain-grain contacts among N grains; wall contacts
    count once for their grain when ``include_walls``. Rattlers: grains with fewer than
    ``min_contacts`` contacts (default 2, those that carry no load in a frictional packing),
    removed repeatedly together with their contacts until every grain left has at least
    ``min_contacts`` (a grain left with one contact after its partner was removed is a rattler
    too). The mechanical coordination is ``Z`` over the grains that are left.

Fabric
    ``F_ij = <n_i n_j>`` over the contact normals (optionally weighted, e.g. by the normal
    force). ``tr F = 1``; an isotropic set gives ``F = I / 3``. Its deviator
    ``D = F - I / 3`` enters the second-order expansion of the density of contact normals,
    ``E(n) = (1 + a_ij n_i n_j) / (4 pi)`` with ``a_ij = (15 / 2) D_ij`` (Ouadfel and
    Rothenburg 2001). The scalar anisotropy is ``a = sqrt(3/2 a_ij a_ij)``; for a fabric
    symmetric about an axis it equals ``a_axis - a_lateral`` (the classical ``a_c`` of
    ``E = (1 + a_c (3 cos^2 theta - 1) / 2) / (4 pi)``). It is 0 for an isotropic set and
    7.5 for normals all along one axis (where the truncated expansion no longer describes the
    density; ``deviator_norm = sqrt(3/2 D_ij D_ij)``, between 0 and 1, is the bounded measure).

Stress (Love-Weber)
    ``sigma_ij = -(1 / V) sum_c f_i^c l_j^c``, **compression positive** (the soil-mechanics
    convention; ``compression_positive=False`` drops the minus sign). For a contact between
    grains ``i`` and ``j``, ``f^c`` is the force on ``i`` and ``l^c = x_j - x_i`` the branch
    vector between the centres of mass: the sum over the two grains of ``(x^c - x_p) f^c`` of
    the contact's equal and opposite forces, exact whatever the contact point. For a grain on a
    wall, ``f^c`` is the force on the grain and ``l^c = x^c - x_i`` from its centre to the
    contact point. ``V`` is the volume of the region that holds the contacts (the bed's box by
    default). With all contacts of a packing in equilibrium the tensor is symmetric; the
    returned one is not symmetrised.

Contact geometry
    One definition, the engine's: the contact loop's patch records
    (:mod:`lsdem.engine.records`; :meth:`lsdem.Simulation.contact_records` with the forces of
    the step, :func:`lsdem.engine.records.patch_records` for a configuration alone). A pair
    touching in several patches (non-convex grains) is one contact here: its normal is the
    direction of the sum of the patches' normal forces ``sum_k f_k n_k`` and its point their
    force-weighted centre (a single patch: the patch's own), oriented as the normal force on
    ``i`` (from ``j`` towards ``i``). For spheres the normal is the line of centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..engine.contact import E_PATCHES
from ..engine.state import rotation_matrices
from ..engine.stress import love_weber_stress
from ..errors import LsdemError

#: Grid points per axis over a cut grain's bounding cube (packing fraction, ``method="sample"``).
DEFAULT_RESOLUTION = 24


# ---------------------------------------------------------------------------- helpers


def _rotations(quaternion) -> np.ndarray:
    q = np.ascontiguousarray(np.asarray(quaternion, dtype=np.float64).reshape(-1, 4))
    out = np.empty((len(q), 3, 3))
    rotation_matrices(q, out)
    return out


def _box(lower, upper):
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise LsdemError(
            f"region: upper {np.asarray(upper).tolist()} must exceed lower {np.asarray(lower).tolist()} on every axis"
        )
    return lo, hi


def bed_region(packed, position, quaternion, shape_id) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box that encloses every surface node of the particles.

    Parameters
    ----------
    packed : PackedLibrary
    position : ndarray, shape (N, 3)
        Centres of mass (m).
    quaternion : ndarray, shape (N, 4)
        Orientations (w, x, y, z), body to world.
    shape_id : ndarray, shape (N,)

    Returns
    -------
    lower, upper : ndarray, shape (3,)
        Corners (m). For a bed settled in a box this is the floor, the side walls and the top
        of the highest grain.
    """
    position = np.asarray(position, dtype=np.float64)
    rot = _rotations(quaternion)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in range(len(position)):
        w = packed.nodes_of(int(shape_id[p])) @ rot[p].T + position[p]
        lo, hi = np.minimum(lo, w.min(axis=0)), np.maximum(hi, w.max(axis=0))
    return lo, hi


# ---------------------------------------------------------------------------- packing fraction


def packing_fraction(
    packed,
    position,
    quaternion,
    shape_id,
    lower,
    upper,
    *,
    method: str = "sample",
    resolution: int = DEFAULT_RESOLUTION,
) -> float:
    """Solid volume fraction of the grains in an axis-aligned box (module notes).

    Parameters
    ----------
    packed : PackedLibrary
        Shapes the ``shape_id`` refer to.
    position : ndarray, shape (N, 3)
        Centres of mass (m).
    quaternion : ndarray, shape (N, 4)
        Orientations (w, x, y, z), body to world.
    shape_id : ndarray, shape (N,)
    lower, upper : sequence of 3 floats
        Corners of the box (m).
    method : {"sample", "centroid"}
        Cut grains by the fraction of their level-set samples inside the box, or whole grains by
        their centre of mass.
    resolution : int
        Samples per axis over a cut grain's bounding cube (``method="sample"``).

    Returns
    -------
    float
        Packing fraction (dimensionless).
    """
    lo, hi = _box(lower, upper)
    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    shape_id = np.asarray(shape_id, dtype=np.int64)
    volume = packed.volume[shape_id]
    box_volume = float(np.prod(hi - lo))
    if method == "centroid":
        inside = np.all((position >= lo) & (position <= hi), axis=1)
        return float(volume[inside].sum() / box_volume)
    if method != "sample":
        raise LsdemError(f"packing_fraction: method must be 'sample' or 'centroid'; got {method!r}")
    if int(resolution) < 2:
        raise LsdemError(f"packing_fraction: resolution must be at least 2; got {resolution}")
    radius = packed.bounding_radius[shape_id]
    whole = np.all((position - radius[:, None] >= lo) & (position + radius[:, None] <= hi), axis=1)
    apart = np.any((position + radius[:, None] <= lo) | (position - radius[:, None] >= hi), axis=1)
    solid = float(volume[whole].sum())
    cut = np.nonzero(~whole & ~apart)[0]
    if len(cut):
        rot = _rotations(np.asarray(quaternion, dtype=np.float64).reshape(-1, 4)[cut])
        u = (np.arange(int(resolution)) + 0.5) / int(resolution) * 2.0 - 1.0
        unit = np.stack(np.meshgrid(u, u, u, indexing="ij"), axis=-1).reshape(-1, 3)
        for k, p in enumerate(cut):
            world = position[p] + radius[p] * unit
            body = (world - position[p]) @ rot[k]
            phi, _ = packed.evaluate(int(shape_id[p]), body)
            solid_pts = phi < 0.0
            n_solid = int(solid_pts.sum())
            if n_solid == 0:
                continue
            in_box = np.all((world >= lo) & (world <= hi), axis=1)
            solid += float(volume[p]) * np.count_nonzero(solid_pts & in_box) / n_solid
    return solid / box_volume


# ---------------------------------------------------------------------------- contact geometry


def _per_pair(records: dict, n_pairs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pair point, normal, depth, patch count and total force from patch records (module notes).

    Patches weigh by their compressive normal force; a pair none of whose patches pushes (a
    damped contact opening) weighs its patches equally.
    """
    pair = records["pair"]
    fn = np.maximum(records["normal_force"], 0.0)
    pushing = np.zeros(n_pairs)
    np.add.at(pushing, pair, fn)
    w = np.where(pushing[pair] > 0, fn, 1.0)
    point, normal, force = np.zeros((n_pairs, 3)), np.zeros((n_pairs, 3)), np.zeros((n_pairs, 3))
    depth, patches, weight = np.zeros(n_pairs), np.zeros(n_pairs, np.int64), np.zeros(n_pairs)
    np.add.at(normal, pair, w[:, None] * records["normal"])
    np.add.at(point, pair, w[:, None] * records["point"])
    np.add.at(force, pair, records["force"])
    np.add.at(weight, pair, w)
    np.add.at(patches, pair, 1)
    np.maximum.at(depth, pair, records["depth"])
    has = patches > 0
    point[has] /= weight[has, None]
    normal[has] /= np.linalg.norm(normal[has], axis=1, keepdims=True)
    return point, normal, depth, patches, force


def _branch(position, pair_i, pair_j, point, wall) -> np.ndarray:
    """Branch vectors (module notes): ``x_j - x_i`` between grains, ``point - x_i`` on a wall."""
    branch = point - position[pair_i]
    branch[~wall] = position[pair_j[~wall]] - position[pair_i[~wall]]
    return branch


def contact_geometry(
    packed, position, quaternion, shape_id, pair_i, pair_j, wall_normal=None, wall_offset=None
) -> dict:
    """Contact points, normals and branch vectors of given pairs, by the engine's contact loop.

    Parameters
    ----------
    packed : PackedLibrary
    position : ndarray, shape (N, 3)
    quaternion : ndarray, shape (N, 4)
    shape_id : ndarray, shape (N,)
    pair_i, pair_j : ndarray, shape (P,)
        Pairs; ``pair_j >= N`` is wall plane ``pair_j - N`` (as in :meth:`Simulation.contacts`).
    wall_normal : ndarray, shape (W, 3), optional
        Unit normals of the wall planes, into the domain.
    wall_offset : ndarray, shape (W,), optional
        Offsets of the planes ``n . x = offset`` now (m).

    Returns
    -------
    dict of arrays
        ``point`` (P, 3) contact point (m); ``normal`` (P, 3) unit normal oriented as the normal
        force on ``i``; ``branch`` (P, 3): ``x_j - x_i`` for a grain pair, ``point - x_i`` on a
        wall (m); ``depth`` (P,) deepest penetrating node (m); ``wall`` (P,) bool; ``touching``
        (P,) bool, False where no node penetrates (then the point is the middle of the centres
        and the normal the line of centres, or for a wall the foot of the centre and the wall
        normal).
    """
    from ..engine.records import patch_records

    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    pair_i, pair_j = np.asarray(pair_i, dtype=np.int64), np.asarray(pair_j, dtype=np.int64)
    n = len(position)
    wall = pair_j >= n
    if wall.any() and (wall_normal is None or wall_offset is None):
        c = int(np.argmax(wall))
        raise LsdemError(f"contact {c}: pair_j {int(pair_j[c])} is a wall plane but no wall_normal/wall_offset given")
    records, _ = patch_records(
        packed, position, _rotations(quaternion), shape_id, pair_i, pair_j, wall_normal, wall_offset
    )
    point, normal, depth, patches, _ = _per_pair(records, len(pair_i))
    touching = patches > 0
    jj = np.minimum(pair_j, n - 1)
    for c in np.nonzero(~touching)[0]:
        i, j = int(pair_i[c]), int(pair_j[c])
        if wall[c]:  # no node below the plane: the foot of the centre on it
            nw = np.asarray(wall_normal, dtype=np.float64).reshape(-1, 3)[j - n]
            s0 = position[i] @ nw - float(np.asarray(wall_offset).reshape(-1)[j - n])
            point[c], normal[c] = position[i] - s0 * nw, nw
        else:
            line = position[i] - position[j]
            point[c], normal[c] = 0.5 * (position[i] + position[j]), line / (np.linalg.norm(line) + 1e-300)
    branch = _branch(position, pair_i, jj, point, wall)
    return {"point": point, "normal": normal, "branch": branch, "depth": depth, "wall": wall, "touching": touching}


def detect_contacts(packed, position, quaternion, shape_id, wall_normal=None, wall_offset=None) -> dict:
    """Geometric contacts of one configuration (e.g. a trajectory frame): no forces.

    Candidate pairs are those whose bounding spheres overlap (and grains whose bounding sphere
    crosses a wall plane); a pair is in contact when a surface node of either grain is inside
    the other (``phi < 0``), a grain on a wall when one of its nodes is below the plane: the
    engine's narrow phase (:func:`lsdem.engine.records.patch_records`).

    Parameters
    ----------
    packed, position, quaternion, shape_id, wall_normal, wall_offset
        As in :func:`contact_geometry`.

    Returns
    -------
    dict of arrays
        ``pair_i``, ``pair_j`` (P,) (``pair_j >= N``: wall plane ``pair_j - N``), and the
        fields of :func:`contact_geometry`.
    """
    from scipy.spatial import cKDTree

    position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    shape_id = np.asarray(shape_id, dtype=np.int64)
    n = len(position)
    radius = packed.bounding_radius[shape_id]
    pairs = cKDTree(position).query_pairs(2.0 * float(radius.max()), output_type="ndarray")
    if len(pairs):
        dist = np.linalg.norm(position[pairs[:, 0]] - position[pairs[:, 1]], axis=1)
        pairs = pairs[dist < radius[pairs[:, 0]] + radius[pairs[:, 1]]]
    ci, cj = [pairs[:, 0].astype(np.int64)] if len(pairs) else [], [pairs[:, 1].astype(np.int64)] if len(pairs) else []
    if wall_normal is not None and len(np.atleast_1d(wall_offset)):
        wn = np.asarray(wall_normal, dtype=np.float64).reshape(-1, 3)
        gap = position @ wn.T - np.asarray(wall_offset, dtype=np.float64)[None, :]
        p, w = np.nonzero(gap < radius[:, None])
        ci.append(p.astype(np.int64))
        cj.append((w + n).astype(np.int64))
    ci = np.concatenate(ci) if ci else np.zeros(0, np.int64)
    cj = np.concatenate(cj) if cj else np.zeros(0, np.int64)
    geo = contact_geometry(packed, position, quaternion, shape_id, ci, cj, wall_normal, wall_offset)
    touching = geo.pop("touching")
    out = {"pair_i": ci[touching], "pair_j": cj[touching]}
    out.update({k: v[touching] for k, v in geo.items()})
    return out


def contact_data(sim) -> dict:
    """Contacts of a :class:`lsdem.Simulation` now, with the forces and geometry of its last step.

    Parameters
    ----------
    sim : Simulation

    Returns
    -------
    dict of arrays
        ``pair_i``, ``pair_j`` (P,) (``pair_j >= N``: wall plane ``pair_j - N``); ``force``
        (P, 3) total force on ``i`` (N); ``patches`` (P,); ``point``, ``normal``, ``depth``
        from the engine's patch records (:meth:`lsdem.Simulation.contact_records`, module
        notes), ``branch`` and ``wall`` as in :func:`contact_geometry` (in a periodic cell the
        branch goes to the image the pair acts through); ``normal_force`` (P,)
        ``force . normal`` (N, positive when pushing apart) and ``tangential_force`` (P, 3) the
        rest of the force (N).
    """
    c = sim.contacts()
    records = sim.contact_records()
    n = sim.state.n
    # records index the candidate pairs; keep those in contact, in the order of sim.contacts()
    touching = np.nonzero(sim.pairs.out_e[:, E_PATCHES] > 0)[0]
    slot = np.full(sim.pairs.n, -1, np.int64)
    slot[touching] = np.arange(len(touching))
    keep = slot[records["pair"]] >= 0
    sub = {k: v[keep] for k, v in records.items()}
    sub["pair"] = slot[sub["pair"]]
    point, normal, depth, _, _ = _per_pair(sub, len(touching))
    position = sim.state.position
    wall = c["pair_j"] >= n
    branch = _branch(position, c["pair_i"], c["pair_j"], point, wall)
    if sim.cell is not None:  # through the image the pair acts across (lsdem.engine.cell)
        branch[~wall] = sim.branch_vectors()[touching][~wall]
    out = {
        "pair_i": c["pair_i"],
        "pair_j": c["pair_j"],
        "force": c["force"],
        "patches": c["patches"],
        "point": point,
        "normal": normal,
        "branch": branch,
        "depth": depth,
        "wall": wall,
    }
    fn = np.einsum("pa,pa->p", c["force"], normal)
    out["normal_force"] = fn
    out["tangential_force"] = c["force"] - fn[:, None] * normal
    return out


# ---------------------------------------------------------------------------- coordination


def coordination(
    contacts: dict,
    n_particles: int,
    *,
    include_walls: bool = False,
    exclude_rattlers: bool = False,
    min_contacts: int = 2,
) -> dict:
    """Coordination numbers and their distribution (module notes).

    Parameters
    ----------
    contacts : dict
        ``pair_i``, ``pair_j`` arrays (P,) as from :meth:`Simulation.contacts`,
        :func:`contact_data` or :func:`detect_contacts` (``pair_j >= n_particles``: a wall).
    n_particles : int
    include_walls : bool
        Count a grain's wall contacts (once per wall plane).
    exclude_rattlers : bool
        Remove rattlers (fewer than ``min_contacts`` contacts, repeatedly) before averaging.
    min_contacts : int

    Returns
    -------
    dict
        ``per_particle`` (N,) int contacts of each grain (0 for rattlers when excluded);
        ``rattler`` (N,) bool; ``mean`` float, over the grains that are not rattlers;
        ``n_contacts`` int grain-grain contacts counted; ``values`` (K,) int and ``counts``
        (K,) int: the distribution of ``per_particle`` over the grains that are not rattlers,
        ``values = 0 .. max``.
    """
    n = int(n_particles)
    i, j = np.asarray(contacts["pair_i"], dtype=np.int64), np.asarray(contacts["pair_j"], dtype=np.int64)
    if np.any(i < 0) or np.any(i >= n) or np.any(j < 0):
        raise LsdemError(f"coordination: pair indices out of range for {n} particles")
    grain = (j < n) & (i != j)
    pairs = np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1)[grain], axis=0).reshape(-1, 2)
    walls = (
        np.unique(np.stack([i, j], axis=1)[~grain & (j >= n)], axis=0).reshape(-1, 2)
        if include_walls
        else np.zeros((0, 2), np.int64)
    )
    active = np.ones(n, bool)
    while True:
        keep = active[pairs[:, 0]] & active[pairs[:, 1]]
        count = np.bincount(pairs[keep].ravel(), minlength=n)
        count += np.bincount(walls[active[walls[:, 0]], 0], minlength=n) if len(walls) else 0
        if not exclude_rattlers:
            break
        drop = active & (count < int(min_contacts))
        if not drop.any():
            break
        active &= ~drop
    count = np.where(active, count, 0)
    kept = count[active]
    values = np.arange(int(kept.max()) + 1 if len(kept) else 1)
    return {
        "per_particle": count,
        "rattler": ~active,
        "mean": float(kept.mean()) if len(kept) else 0.0,
        "n_contacts": int(np.count_nonzero(active[pairs[:, 0]] & active[pairs[:, 1]])),
        "values": values,
        "counts": np.bincount(kept, minlength=len(values)),
    }


# ---------------------------------------------------------------------------- fabric


def fabric_tensor(normals, weights=None) -> np.ndarray:
    """Fabric tensor ``F = sum_c w_c n_c n_c^T / sum_c w_c`` of contact normals.

    Parameters
    ----------
    normals : ndarray, shape (P, 3)
        Contact normals (normalised here; the sign does not matter).
    weights : ndarray, shape (P,), optional
        Non-negative weights (e.g. normal force magnitudes); default equal.

    Returns
    -------
    ndarray, shape (3, 3)
        Symmetric, trace 1.
    """
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if len(n) == 0:
        raise LsdemError("fabric_tensor: no contact normals")
    norm = np.linalg.norm(n, axis=1)
    if np.any(norm == 0) or not np.all(np.isfinite(norm)):
        raise LsdemError("fabric_tensor: normals must be finite and non-zero")
    n = n / norm[:, None]
    w = np.ones(len(n)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (len(n),) or np.any(w < 0) or w.sum() <= 0:
        raise LsdemError(f"fabric_tensor: need {len(n)} non-negative weights with a positive sum")
    return np.einsum("p,pa,pb->ab", w, n, n) / w.sum()


def fabric_anisotropy(fabric) -> dict:
    """Deviatoric anisotropy of a fabric tensor (module notes).

    Parameters
    ----------
    fabric : ndarray, shape (3, 3)

    Returns
    -------
    dict
        ``deviator`` (3, 3) ``D = F - tr(F) I / 3``; ``a_ij`` (3, 3) ``(15/2) D``;
        ``anisotropy`` float ``sqrt(3/2 a_ij a_ij)`` (0 isotropic, 7.5 all normals along one
        axis); ``deviator_norm`` float ``sqrt(3/2 D_ij D_ij)`` (0 to 1); ``eigenvalues`` (3,)
        descending; ``principal_direction`` (3,) the eigenvector of the largest eigenvalue.
    """
    F = np.asarray(fabric, dtype=np.float64)
    if F.shape != (3, 3):
        raise LsdemError(f"fabric_anisotropy: fabric must be 3 x 3; got {F.shape}")
    F = 0.5 * (F + F.T)
    dev = F - np.trace(F) / 3.0 * np.eye(3)
    a = 7.5 * dev
    values, vectors = np.linalg.eigh(F)
    return {
        "deviator": dev,
        "a_ij": a,
        "anisotropy": float(np.sqrt(1.5 * np.sum(a * a))),
        "deviator_norm": float(np.sqrt(1.5 * np.sum(dev * dev))),
        "eigenvalues": values[::-1].copy(),
        "principal_direction": vectors[:, -1].copy(),
    }


# ---------------------------------------------------------------------------- stress


def stress_invariants(sigma) -> dict:
    """Mean stress ``p = tr(sigma) / 3`` and deviatoric stress ``q = sqrt(3/2 s_ij s_ij)`` (Pa),
    with ``s`` the deviator of the symmetric part, and the principal stresses (3,), descending."""
    s = 0.5 * (np.asarray(sigma, dtype=np.float64) + np.asarray(sigma, dtype=np.float64).T)
    p = float(np.trace(s) / 3.0)
    dev = s - p * np.eye(3)
    return {"p": p, "q": float(np.sqrt(1.5 * np.sum(dev * dev))), "principal": np.linalg.eigvalsh(s)[::-1].copy()}


# ---------------------------------------------------------------------------- snapshots and series


def measure(
    sim,
    region=None,
    *,
    stress_volume: float | None = None,
    include_walls: bool = True,
    exclude_rattlers: bool = True,
    resolution: int = DEFAULT_RESOLUTION,
) -> dict:
    """Every measure of this module for a :class:`lsdem.Simulation` now.

    Parameters
    ----------
    sim : Simulation
    region : (lower, upper), optional
        Box of the packing fraction (m); default :func:`bed_region`.
    stress_volume : float, optional
        ``V`` of the Love-Weber stress (m^3); default the volume of :func:`bed_region`.
    include_walls : bool
        Wall contacts enter the stress and the fabric (coordination counts grain contacts only).
    exclude_rattlers : bool
        For the mechanical coordination ``coordination_mechanical``.
    resolution : int
        Of :func:`packing_fraction`.

    Returns
    -------
    dict
        ``time`` (s), ``packing_fraction``, ``coordination`` (all grains),
        ``coordination_mechanical`` (rattlers excluded), ``rattlers`` (count), ``n_contacts``,
        ``fabric`` (3, 3), ``anisotropy``, ``deviator_norm``, ``stress`` (3, 3) (Pa, compression
        positive), ``p``, ``q`` (Pa), ``kinetic_energy`` (J, translational + rotational),
        ``coordination_counts`` (K,), ``region`` (2, 3).
    """
    st = sim.state
    bed = bed_region(sim.packed, st.position, st.quaternion, st.shape_id)
    lo, hi = bed if region is None else _box(*region)
    contacts = contact_data(sim)
    use = np.ones(len(contacts["pair_i"]), bool) if include_walls else ~contacts["wall"]
    z_all = coordination(contacts, st.n)
    z_mech = coordination(contacts, st.n, exclude_rattlers=True) if exclude_rattlers else z_all
    volume = float(np.prod(bed[1] - bed[0])) if stress_volume is None else float(stress_volume)
    sigma = love_weber_stress(contacts["force"][use], contacts["branch"][use], volume)
    if use.any():
        F = fabric_tensor(contacts["normal"][use])
        an = fabric_anisotropy(F)
    else:
        F, an = np.full((3, 3), np.nan), {"anisotropy": np.nan, "deviator_norm": np.nan}
    inv = stress_invariants(sigma)
    e = sim.energy()
    return {
        "time": float(sim.time),
        "packing_fraction": packing_fraction(
            sim.packed, st.position, st.quaternion, st.shape_id, lo, hi, resolution=resolution
        ),
        "coordination": z_all["mean"],
        "coordination_mechanical": z_mech["mean"],
        "rattlers": int(z_mech["rattler"].sum()),
        "n_contacts": z_all["n_contacts"],
        "fabric": F,
        "anisotropy": an["anisotropy"],
        "deviator_norm": an["deviator_norm"],
        "stress": sigma,
        "p": inv["p"],
        "q": inv["q"],
        "kinetic_energy": float(e.kinetic + e.rotational),
        "coordination_counts": z_all["counts"],
        "region": np.array([lo, hi]),
    }


def _stack(frames: list) -> dict:
    out = {}
    for key in frames[0]:
        values = [f[key] for f in frames]
        if key == "coordination_counts":
            width = max(len(v) for v in values)
            out[key] = np.array([np.pad(v, (0, width - len(v))) for v in values])
        else:
            out[key] = np.asarray(values)
    return out


@dataclass
class Monitor:
    """Collects :func:`measure` at every output frame of :meth:`Simulation.run`.

    ``sim.run(duration, callback=monitor)`` calls it after every frame written to the
    trajectory (the scene needs ``output.path``); :meth:`series` stacks the frames.

    Parameters
    ----------
    options : dict
        Keyword arguments of :func:`measure` (``region``, ``stress_volume``, ...).
    frames : list of dict
        One :func:`measure` result per call.
    """

    options: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)

    def __call__(self, sim) -> None:
        self.frames.append(measure(sim, **self.options))

    def series(self) -> dict:
        """Measures over time: every key of :func:`measure` stacked along a first axis (F, ...)."""
        if not self.frames:
            raise LsdemError("Monitor.series: no frame recorded (does the scene have output.path?)")
        return _stack(self.frames)


def run_measured(sim, duration: float, n_frames: int, **options) -> dict:
    """Advance ``sim`` by ``duration`` in ``n_frames`` equal parts and :func:`measure` after each.

    Each part is one :meth:`Simulation.run` call, so a scene with ``output.path`` would rewrite its
    trajectory every part: use a :class:`Monitor` callback there.

    Returns
    -------
    dict
        As :meth:`Monitor.series`, ``n_frames + 1`` frames (the first before advancing).
    """
    frames = [measure(sim, **options)]
    for _ in range(int(n_frames)):
        sim.run(float(duration) / int(n_frames))
        frames.append(measure(sim, **options))
    return _stack(frames)


def trajectory_series(
    trajectory,
    packed,
    region=None,
    *,
    wall_normal=None,
    wall_offset=None,
    stress_volume: float | None = None,
    resolution: int = DEFAULT_RESOLUTION,
) -> dict:
    """Measures of every frame of a trajectory: geometric ones always, the stress when the
    trajectory recorded the field ``contacts`` (pairs and forces per frame).

    Parameters
    ----------
    trajectory : str, Path or dict
        A trajectory file or :func:`lsdem.engine.output.read_trajectory` of one (needs ``position``
        and ``quaternion``).
    packed : PackedLibrary
        The library the trajectory's ``shape_id`` refer to.
    region : (lower, upper), optional
        Box of the packing fraction; default :func:`bed_region` of each frame.
    wall_normal : ndarray, shape (W, 3), optional
    wall_offset : ndarray, shape (W,) or callable, optional
        Wall planes for the wall contacts of the fabric and the stress (a callable
        ``offset(t)`` for moving walls, e.g. ``sim.walls.offset``).
    stress_volume : float, optional
        ``V`` of the Love-Weber stress (m^3); default the volume of each frame's bed region.

    Returns
    -------
    dict
        ``time`` (F,), ``packing_fraction`` (F,), ``coordination`` (F,) (grain contacts, all
        grains), ``coordination_mechanical`` (F,), ``anisotropy`` (F,), ``fabric`` (F, 3, 3);
        with recorded contacts also ``stress`` (F, 3, 3) (Pa, compression positive), ``p`` and
        ``q`` (F,) (Pa), from the recorded forces and branch vectors recomputed from the level
        sets.
    """
    from ..engine.output import read_trajectory

    traj = read_trajectory(trajectory) if not isinstance(trajectory, dict) else trajectory
    for key in ("position", "quaternion"):
        if key not in traj:
            raise LsdemError(f"trajectory_series: the trajectory has no {key!r} field")
    sid = traj["shape_id"]
    frames = []
    for k, t in enumerate(traj["time"]):
        x, q = traj["position"][k], traj["quaternion"][k]
        off = wall_offset(t) if callable(wall_offset) else wall_offset
        c = detect_contacts(packed, x, q, sid, wall_normal, off)
        lo, hi = bed_region(packed, x, q, sid) if region is None else _box(*region)
        F = fabric_tensor(c["normal"]) if len(c["normal"]) else np.full((3, 3), np.nan)
        frame = {
            "time": float(t),
            "packing_fraction": packing_fraction(packed, x, q, sid, lo, hi, resolution=resolution),
            "coordination": coordination(c, len(x))["mean"],
            "coordination_mechanical": coordination(c, len(x), exclude_rattlers=True)["mean"],
            "anisotropy": fabric_anisotropy(F)["anisotropy"] if len(c["normal"]) else np.nan,
            "fabric": F,
        }
        if "contacts" in traj:
            rec = traj["contacts"]
            sl = slice(rec["start"][k], rec["start"][k + 1])
            geo = contact_geometry(packed, x, q, sid, rec["pair_i"][sl], rec["pair_j"][sl], wall_normal, off)
            bed = bed_region(packed, x, q, sid)
            volume = float(np.prod(bed[1] - bed[0])) if stress_volume is None else float(stress_volume)
            sigma = love_weber_stress(rec["force"][sl], geo["branch"], volume)
            inv = stress_invariants(sigma)
            frame.update(stress=sigma, p=inv["p"], q=inv["q"])
        frames.append(frame)
    return _stack(frames)


# ---------------------------------------------------------------------------- regions and walls


def lower_bed_region(
    packed, position, quaternion, shape_id, fraction: float, lower=None, upper=None
) -> tuple[np.ndarray, np.ndarray]:
    """The part of a bed below ``fraction`` of its height: a box for :func:`packing_fraction`
    that leaves out the loose top layer.

    Parameters
    ----------
    packed, position, quaternion, shape_id
        As in :func:`bed_region`.
    fraction : float
        Height of the top of the region over the bed height, in (0, 1].
    lower, upper : sequence of 3 floats, optional
        The container (m), e.g. the walls of a box: its lateral extent and floor bound the
        region. Default :func:`bed_region` (the grains' own extent).

    Returns
    -------
    lower, upper : ndarray, shape (3,)
        Corners (m): the container's, with ``upper[2] = lower[2] + fraction (top - lower[2])``,
        ``top`` the highest surface node of any grain (:func:`bed_region`).
    """
    if not 0.0 < float(fraction) <= 1.0:
        raise LsdemError(f"lower_bed_region: fraction must lie in (0, 1]; got {fraction!r}")
    bed_lo, bed_hi = bed_region(packed, position, quaternion, shape_id)
    lo = bed_lo if lower is None else np.asarray(lower, dtype=np.float64).copy()
    hi = bed_hi.copy() if upper is None else np.asarray(upper, dtype=np.float64).copy()
    hi[2] = lo[2] + float(fraction) * (bed_hi[2] - lo[2])
    return _box(lo, hi)


def wall_force(contacts: dict, wall_owner, wall_index: int, n_particles: int) -> np.ndarray:
    """Total force the grains exert on one wall of a scene (all its planes).

    Parameters
    ----------
    contacts : dict
        ``pair_i``, ``pair_j`` (P,) and ``force`` (P, 3), the force on grain ``i`` (N), as from
        :meth:`Simulation.contacts` (``pair_j >= n_particles``: wall plane ``pair_j - n_particles``).
    wall_owner : ndarray, shape (W,)
        Index of the scene wall each plane belongs to (``Simulation.walls.owner``).
    wall_index : int
        The scene wall (its place in ``Scene.walls``).
    n_particles : int

    Returns
    -------
    ndarray, shape (3,)
        ``-sum`` of the forces on the grains from the wall's planes (N), zero without contacts.
    """
    j = np.asarray(contacts["pair_j"], dtype=np.int64)
    planes = np.flatnonzero(np.asarray(wall_owner) == int(wall_index)) + int(n_particles)
    on_wall = np.isin(j, planes)
    if not on_wall.any():
        return np.zeros(3)
    return -np.asarray(contacts["force"], dtype=np.float64).reshape(-1, 3)[on_wall].sum(axis=0)
