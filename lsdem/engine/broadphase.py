"""Broad phase: candidate pairs from bounding spheres, a Verlet neighbour list with a skin.

Cell list robust to polydispersity: the cell edge is sized for the *typical* grain (twice the
median bounding radius plus the skin), not the largest, and each particle is inserted into every
cell its skin-inflated bounding box overlaps. A pair is examined only in the one cell that holds
the lower corner of the intersection of the two boxes, so it is found exactly once. The cost is
O(N) for a bounded size ratio; a grain ten times larger than the median occupies about 10^3
cells, which still costs less than comparing it with every other grain.

The list holds every pair whose bounding spheres are closer than ``skin`` and is valid until some
particle has moved more than ``skin / 2`` (walls: its displacement plus that of the fastest
particle) since the build. Pairs are sorted by (i, j) so that the contact loop, the reduction and
the history are in a reproducible order.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _cells(pos, radius, skin, cell, gmin, dims, emit, pi, pj):
    """Count (``emit`` False) or write (``emit`` True) the candidate particle pairs."""
    n = pos.shape[0]
    half = 0.5 * skin
    # cell ranges of every particle box
    rng = np.empty((n, 6), dtype=np.int64)
    counts = np.zeros(dims[0] * dims[1] * dims[2] + 1, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            lo = int(math.floor((pos[i, a] - radius[i] - half - gmin[a]) / cell))
            hi = int(math.floor((pos[i, a] + radius[i] + half - gmin[a]) / cell))
            rng[i, a] = min(max(lo, 0), dims[a] - 1)
            rng[i, 3 + a] = min(max(hi, 0), dims[a] - 1)
        for cx in range(rng[i, 0], rng[i, 3] + 1):
            for cy in range(rng[i, 1], rng[i, 4] + 1):
                for cz in range(rng[i, 2], rng[i, 5] + 1):
                    counts[(cx * dims[1] + cy) * dims[2] + cz + 1] += 1
    for c in range(1, counts.shape[0]):
        counts[c] += counts[c - 1]
    members = np.empty(counts[-1], dtype=np.int64)
    fill = counts[:-1].copy()
    for i in range(n):
        for cx in range(rng[i, 0], rng[i, 3] + 1):
            for cy in range(rng[i, 1], rng[i, 4] + 1):
                for cz in range(rng[i, 2], rng[i, 5] + 1):
                    c = (cx * dims[1] + cy) * dims[2] + cz
                    members[fill[c]] = i
                    fill[c] += 1
    found = 0
    for cx in range(dims[0]):
        for cy in range(dims[1]):
            for cz in range(dims[2]):
                c = (cx * dims[1] + cy) * dims[2] + cz
                for u in range(counts[c], counts[c + 1]):
                    a = members[u]
                    for v in range(u + 1, counts[c + 1]):
                        b = members[v]
                        # the pair belongs to the cell of the lower corner of the box overlap
                        if (
                            max(rng[a, 0], rng[b, 0]) != cx
                            or max(rng[a, 1], rng[b, 1]) != cy
                            or max(rng[a, 2], rng[b, 2]) != cz
                        ):
                            continue
                        reach = radius[a] + radius[b] + skin
                        d2 = (pos[a, 0] - pos[b, 0]) ** 2 + (pos[a, 1] - pos[b, 1]) ** 2 + (pos[a, 2] - pos[b, 2]) ** 2
                        if d2 < reach * reach:
                            if emit:
                                pi[found] = min(a, b)
                                pj[found] = max(a, b)
                            found += 1
    return found


@nb.njit(cache=True)
def _wall_pairs(pos, radius, skin, w_normal, w_offset, emit, pi, pj):
    n = pos.shape[0]
    found = 0
    for i in range(n):
        for w in range(w_normal.shape[0]):
            s = w_normal[w, 0] * pos[i, 0] + w_normal[w, 1] * pos[i, 1] + w_normal[w, 2] * pos[i, 2] - w_offset[w]
            if s < radius[i] + skin:
                if emit:
                    pi[found] = i
                    pj[found] = n + w
                found += 1
    return found


#: Neighbour-list skin without ``options.skin``, as a fraction of the median bounding radius.
SKIN_FRACTION = 0.1


def default_skin(radius) -> float:
    """The neighbour-list skin of grains of bounding radii ``radius`` when the scene gives none (m)."""
    return SKIN_FRACTION * float(np.median(radius))


def wall_pairs(pos, radius, skin, w_normal, w_offset) -> tuple[np.ndarray, np.ndarray]:
    """Candidate particle-wall pairs ``(i, N + w)``, in particle order."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    w_normal = np.ascontiguousarray(w_normal, dtype=np.float64)
    w_offset = np.ascontiguousarray(w_offset, dtype=np.float64)
    dummy = np.empty(0, np.int64)
    count = _wall_pairs(pos, radius, skin, w_normal, w_offset, False, dummy, dummy)
    pi = np.empty(count, np.int64)
    pj = np.empty(count, np.int64)
    _wall_pairs(pos, radius, skin, w_normal, w_offset, True, pi, pj)
    return pi, pj


def build_pairs(pos, radius, skin, w_normal=None, w_offset=None, max_cells_per_particle=8):
    """Candidate pairs of particles (and of particles with walls).

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
    radius : ndarray, shape (N,)
        Bounding radius of each particle.
    skin : float
        Extra distance: pairs with a gap between bounding spheres below ``skin`` are listed.
    w_normal, w_offset : ndarray, shape (W, 3) and (W,), optional
        Wall planes ``n . x = offset`` with n into the domain.
    max_cells_per_particle : int
        The cell edge grows above its nominal size until the grid has at most this many cells
        per particle (sparse systems).

    Returns
    -------
    pair_i, pair_j : ndarray, shape (P,), int64
        Sorted by (i, j), ``i < j``; ``j >= N`` denotes wall ``j - N``.
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    n = len(pos)
    parts_i = [np.empty(0, np.int64)]
    parts_j = [np.empty(0, np.int64)]
    if n > 1:
        half = 0.5 * skin
        gmin = (pos - radius[:, None]).min(axis=0) - half
        gmax = (pos + radius[:, None]).max(axis=0) + half
        cell = 2.0 * float(np.median(radius)) + skin
        extent = np.maximum(gmax - gmin, 1e-300)
        while True:
            dims = np.maximum(np.ceil(extent / cell), 1).astype(np.int64)
            if dims.prod() <= max_cells_per_particle * n + 27:
                break
            cell *= 1.26
        dummy = np.empty(0, np.int64)
        count = _cells(pos, radius, skin, cell, gmin, dims, False, dummy, dummy)
        pi = np.empty(count, np.int64)
        pj = np.empty(count, np.int64)
        _cells(pos, radius, skin, cell, gmin, dims, True, pi, pj)
        parts_i.append(pi)
        parts_j.append(pj)
    if w_normal is not None and len(w_normal):
        pi, pj = wall_pairs(pos, radius, skin, w_normal, w_offset)
        parts_i.append(pi)
        parts_j.append(pj)
    pi = np.concatenate(parts_i)
    pj = np.concatenate(parts_j)
    order = np.lexsort((pj, pi))
    return pi[order], pj[order]


def build_periodic_pairs(pos, radius, skin, h, origin, periodic) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate pairs of particles in a periodic cell, each through the one image in reach.

    The particles near the faces get images (:func:`lsdem.engine.cell.ghosts_for_pairing`), the
    cell list runs over the particles and the images together, and a pair of a particle with an
    image of ``j`` becomes the pair ``(i, j)`` with that image index; found both ways, it is kept
    once, as ``i < j`` with the image belonging to ``j``.

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Positions inside the cell.
    radius : ndarray, shape (N,)
    skin : float
    h : ndarray, shape (3, 3)
        Cell vectors as columns.
    origin : ndarray, shape (3,)
    periodic : sequence of 3 bools

    Returns
    -------
    pair_i, pair_j : ndarray, shape (P,), int64
        Sorted by (i, j), ``i < j``.
    image : ndarray, shape (P, 3), int64
        The pair acts between ``i`` and ``j + h @ image``.
    """
    from .cell import check_size, ghosts_for_pairing

    pos = np.ascontiguousarray(pos, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    n = len(pos)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    reach = 2.0 * float(radius.max()) + skin
    check_size(h, periodic, reach)
    owner, image = ghosts_for_pairing(pos, h, origin, periodic, reach)
    every = np.concatenate([pos, pos[owner] + image @ np.asarray(h).T])
    pi, pj = build_pairs(every, np.concatenate([radius, radius[owner]]), skin)
    keep = pi < n  # i < j: pairs of two images are copies of pairs listed otherwise
    pi, pj = pi[keep], pj[keep]
    ghost = pj >= n
    g = np.where(ghost, pj - n, 0)
    a = pi
    b = np.where(ghost, owner[g], pj)
    img = np.where(ghost[:, None], image[g], 0)
    flip = a > b
    a, b = np.where(flip, b, a), np.where(flip, a, b)
    img = np.where(flip[:, None], -img, img)
    rows = np.unique(np.column_stack([a, b, img]), axis=0)  # sorted by (i, j, image)
    if len(rows) > 1 and np.any((rows[1:, 0] == rows[:-1, 0]) & (rows[1:, 1] == rows[:-1, 1])):
        raise AssertionError("a pair was found through two images despite the cell-size check")
    return rows[:, 0].copy(), rows[:, 1].copy(), np.ascontiguousarray(rows[:, 2:5])


def pair_keys(pair_i, pair_j, n_bodies: int) -> np.ndarray:
    """Sortable unique key ``i * n_bodies + j`` of each pair (``n_bodies`` = particles + walls)."""
    return pair_i.astype(np.int64) * np.int64(n_bodies) + pair_j.astype(np.int64)


def carried(old_keys: np.ndarray, new_keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the pairs of a rebuilt list stood in the old one (both lists sorted by key).

    Returns ``(where, hit)``: pair ``p`` of the new list is pair ``where[p]`` of the old one when
    ``hit[p]``, and new otherwise, so per-pair memory carries over as ``new[hit] = old[where[hit]]``.
    """
    if not len(old_keys):
        return np.zeros(len(new_keys), np.int64), np.zeros(len(new_keys), np.bool_)
    where = np.minimum(np.searchsorted(old_keys, new_keys), len(old_keys) - 1)
    return where, old_keys[where] == new_keys


class NeighbourList:
    """Verlet list with a skin, rebuilt only when something has moved more than ``skin / 2``.

    Parameters
    ----------
    radius : ndarray, shape (N,)
        Bounding radius of every particle.
    skin : float
        List margin (m).

    Attributes
    ----------
    pair_i, pair_j : ndarray, shape (P,), int64
    image : ndarray, shape (P, 3), int64
        Image index of ``j`` for each pair (zeros without a periodic cell).
    """

    def __init__(self, radius, skin: float):
        self.radius = np.ascontiguousarray(radius, dtype=np.float64)
        self.skin = float(skin)
        self.pair_i = np.empty(0, np.int64)
        self.pair_j = np.empty(0, np.int64)
        self.image = np.zeros((0, 3), np.int64)
        self.reference = None
        self.wall_reference = None
        self.builds = 0

    def needs_rebuild(self, pos, wall_offset=None, lattice_change: float = 0.0) -> bool:
        """Whether the list may miss a pair at positions ``pos`` (and wall offsets; and, in a
        periodic cell, with the images moved by up to ``lattice_change`` relative to their
        particles, :func:`lsdem.engine.cell.lattice_change`)."""
        if self.reference is None:
            return True
        d = np.sqrt(((pos - self.reference) ** 2).sum(axis=1)).max() if len(pos) else 0.0
        w = 0.0
        if wall_offset is not None and len(wall_offset):
            w = float(np.abs(wall_offset - self.wall_reference).max())
        return 2.0 * d + lattice_change > self.skin or d + w > 0.5 * self.skin

    def build(self, pos, w_normal=None, w_offset=None, cell=None):
        """Rebuild at ``pos`` (inside the cell when ``cell``, a :class:`lsdem.engine.cell.CellState`,
        is given); returns the new (pair_i, pair_j)."""
        if cell is None:
            self.pair_i, self.pair_j = build_pairs(pos, self.radius, self.skin, w_normal, w_offset)
            self.image = np.zeros((len(self.pair_i), 3), np.int64)
        else:
            pi, pj, image = build_periodic_pairs(pos, self.radius, self.skin, cell.h, cell.origin, cell.periodic)
            if w_normal is not None and len(w_normal):
                wi, wj = wall_pairs(pos, self.radius, self.skin, w_normal, w_offset)
                pi, pj = np.concatenate([pi, wi]), np.concatenate([pj, wj])
                image = np.concatenate([image, np.zeros((len(wi), 3), np.int64)])
                order = np.lexsort((pj, pi))
                pi, pj, image = pi[order], pj[order], image[order]
            self.pair_i, self.pair_j, self.image = pi, pj, image
        self.reference = np.array(pos, dtype=np.float64)
        self.wall_reference = None if w_offset is None else np.array(w_offset, dtype=np.float64)
        self.builds += 1
        return self.pair_i, self.pair_j
