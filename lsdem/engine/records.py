"""Contact patches as records: the one contact geometry of the engine, the pair gap and analysis.

The contact loop (:mod:`lsdem.engine.contact`) writes, when asked, one record per contact patch:
contact point, unit normal along the force on the pair's first particle, depth of the deepest
node, normal force and total force of the patch. :meth:`lsdem.Simulation.contact_records` gives
those of a running simulation (with its forces); :func:`patch_records` runs the same loop on any
configuration for its geometry alone (the linear law with unit stiffness, no damping or
friction), which is what :func:`lsdem.engine.pair_gap.pair_gap` and :mod:`lsdem.analysis` read.
There is no other definition of a contact's point or normal.

Per patch (module notes of :mod:`lsdem.engine.contact`): for the per-patch laws the normal is
the mean of the partners' unit normals (central differences of phi over one grid spacing) at the
deepest node of each side and the point the middle of the overlap there; for the volumetric law
the direction of the summed node forces and their force-weighted centre.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from ..errors import ShapeError
from ..shapes.packed import PackedLibrary
from . import contact as C
from .laws.normal import law_code
from .pair_table import INDEX, N_PARAMS
from .refine import candidate_bands
from .scene import EngineOptions

_GEOMETRY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def geometry_of(packed: PackedLibrary) -> C.ContactGeometry:
    """Node clusters of a packed library (:func:`lsdem.engine.contact.build_geometry`), built
    once per library object."""
    g = _GEOMETRY.get(packed)
    if g is None:
        g = _GEOMETRY[packed] = C.build_geometry(packed)
    return g


def unpack_records(records: np.ndarray, count: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray) -> dict:
    """Flatten the loop's (P, K, N_RECORD) record buffer into one row per patch.

    Parameters
    ----------
    records : ndarray, shape (P, K, N_RECORD)
    count : ndarray, shape (P,), int64
        Patches per pair, at most K.
    pair_i, pair_j : ndarray, shape (P,)

    Returns
    -------
    dict of arrays
        ``pair`` (R,) index of the pair; ``pair_i``, ``pair_j`` (R,); ``point``, ``normal``,
        ``force`` (R, 3); ``depth``, ``normal_force`` (R,).
    """
    k = records.shape[1]
    if len(count) and count.max() > k:
        raise ShapeError(f"contact records: a pair has {int(count.max())} patches, more than the {k} recorded")
    mask = np.arange(k)[None, :] < count[:, None]
    pair = np.nonzero(mask)[0]
    rows = records[mask]
    return {
        "pair": pair,
        "pair_i": pair_i[pair],
        "pair_j": pair_j[pair],
        "point": rows[:, C.R_POINT : C.R_POINT + 3].copy(),
        "normal": rows[:, C.R_NORMAL : C.R_NORMAL + 3].copy(),
        "depth": rows[:, C.R_DEPTH].copy(),
        "normal_force": rows[:, C.R_FN].copy(),
        "force": rows[:, C.R_FORCE : C.R_FORCE + 3].copy(),
    }


def patch_records(
    packed: PackedLibrary,
    position,
    rotation,
    shape_id,
    pair_i,
    pair_j,
    wall_normal=None,
    wall_offset=None,
    *,
    exhaustive: bool = False,
    link: float = EngineOptions.link,
    refinement: int = EngineOptions.contact_refinement,
    capacity: int = 4,
) -> tuple[dict, np.ndarray]:
    """Contact patches of given pairs in one configuration, by the engine's contact loop.

    Parameters
    ----------
    packed : PackedLibrary
    position : ndarray, shape (N, 3)
        Centres of mass (m).
    rotation : ndarray, shape (N, 3, 3)
        Body-to-world rotation matrices.
    shape_id : ndarray, shape (N,)
    pair_i, pair_j : ndarray, shape (P,)
        Pairs; ``pair_j >= N`` is wall plane ``pair_j - N``.
    wall_normal : ndarray, shape (W, 3), optional
        Unit normals of the wall planes, into the domain.
    wall_offset : ndarray, shape (W,), optional
        Offsets of the planes ``n . x = offset`` (m).
    link : float
        Patch linking distance in node spacings (``EngineOptions.link``).
    refinement : int
        ``EngineOptions.contact_refinement``: 0 gives the deepest nodes as sampled, and the
        node gap itself as ``gap``.
    exhaustive : bool
        Evaluate every node of both particles (no proven rejection): the node gap is then exact
        for every pair, not only below the loop's margin.
    capacity : int
        Records per pair to start with; grown as needed.

    Returns
    -------
    records : dict of arrays
        As :func:`unpack_records`; ``force`` and ``normal_force`` are those of the linear law
        with unit stiffness (``normal_force`` equals ``depth``).
    gap : ndarray, shape (P,)
        Contact gap of each pair (m): the smallest partner phi over the nodes of either
        particle, each less its candidate band of the refinement (none with ``refinement = 0``;
        :class:`lsdem.engine.refine.CandidateBands`); a contact is
        possible only where it is negative; a lower bound where not exhaustive and the pair is
        apart.
    """
    position = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
    n = len(position)
    rotation = np.ascontiguousarray(rotation, dtype=np.float64).reshape(n, 3, 3)
    shape_id = np.ascontiguousarray(shape_id, dtype=np.int64).reshape(n)
    pair_i = np.ascontiguousarray(pair_i, dtype=np.int64).reshape(-1)
    pair_j = np.ascontiguousarray(pair_j, dtype=np.int64).reshape(-1)
    n_pairs = len(pair_i)
    if wall_normal is None:
        wall_normal, wall_offset = np.zeros((0, 3)), np.zeros(0)
    wall_normal = np.ascontiguousarray(wall_normal, dtype=np.float64).reshape(-1, 3)
    wall_offset = np.ascontiguousarray(wall_offset, dtype=np.float64).reshape(-1)
    n_walls = len(wall_normal)
    if n_pairs and (pair_j.max() >= n + n_walls or min(pair_i.min(), pair_j.min()) < 0 or pair_i.max() >= n):
        raise ShapeError(f"contact records: pair indices outside the {n} particles and {n_walls} wall planes")
    g = geometry_of(packed)
    params = np.zeros((1, 1, N_PARAMS))
    params[0, 0, INDEX["kn"]] = 1.0
    params[0, 0, INDEX["law"]] = law_code("linear")
    zeros = np.zeros((n, 3))
    mat = np.zeros(n, np.int64)
    mass = np.ones(n)
    springs = (np.zeros((n_pairs, 0), np.int64), np.zeros((n_pairs, 0, 3)), np.zeros((n_pairs, 0, 3)))
    margin = math.inf if exhaustive else 0.0
    capacity = max(1, int(capacity))
    scratch_i = np.zeros((1, 2 * g.max_nodes, 3), np.int64)
    scratch_f = np.zeros((1, 2 * g.max_nodes, C.N_SCRATCH))
    while True:
        gap = np.full(n_pairs, np.inf)
        records = np.zeros((n_pairs, capacity, C.N_RECORD))
        count = np.zeros(n_pairs, np.int64)
        outputs = (
            *springs,
            np.zeros((n_pairs, 3)),
            np.zeros((n_pairs, 3)),
            np.zeros((n_pairs, 3)),
            np.zeros((n_pairs, C.N_ENERGY)),
            gap,
            np.zeros(n_pairs, np.int64),
        )
        C.contact_kernel(False)(
            0,
            False,
            False,
            packed.phi,
            packed.grid_offset,
            packed.grid_dims,
            packed.grid_origin,
            packed.grid_spacing,
            g.cluster_xyz,
            g.cluster_area,
            packed.bounding_radius,
            g.cluster_start,
            g.cluster_centre,
            g.cluster_radius,
            g.cluster_node_start,
            g.cluster_nodes,
            g.node_spacing,
            *candidate_bands(packed, g, refinement).arrays(),
            packed.sphere_radius,
            position,
            rotation,
            zeros,
            zeros,
            zeros,
            zeros,
            shape_id,
            mat,
            mass,
            wall_normal,
            wall_offset,
            np.zeros((n_walls, 3)),
            np.zeros(n_walls, np.int64),
            pair_i,
            pair_j,
            np.zeros(n_pairs, np.bool_),
            np.zeros(0),  # no temporal cluster memory: every cluster is looked at
            np.zeros(1, np.int64),
            np.zeros(0),
            np.zeros((0, 2)),
            params,
            *springs,
            *outputs,
            scratch_i,
            scratch_f,
            np.zeros((1, 0), np.int64),
            records,
            count,
            0.0,
            margin,
            float(link),
            1.0,
            int(refinement),
        )
        if not n_pairs or count.max() <= capacity:
            break
        capacity = int(count.max())
    return unpack_records(records, count, pair_i, pair_j), gap
