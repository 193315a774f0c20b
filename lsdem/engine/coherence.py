"""Temporal coherence: pairs proven apart since their last exact check skip the narrow phase.

The exact contact loop reports, for every pair it checks, a lower bound of the pair's node gap
(``out_gap`` of :func:`lsdem.engine.contact.pair_forces`: the smallest partner phi over the nodes of
either particle), exact below the loop's ``margin``. Between two checks a node of particle i,
seen from j's body frame, moves by at most ``|dx_i| + R_i theta_i + |dx_j| + R_j theta_j``
(translations, and rotations by angles theta about the centres, for points within the bounding
spheres), and phi is a distance, so the gap falls by at most that. Each particle carries its
*path*, the running sum of ``|dx| + R theta`` over the steps; a pair whose gap at its last check
exceeds the growth of ``path_i + path_j`` since then cannot touch, and skips the check. The
forces are those of checking every pair (a skipped pair has no penetrating node): this is a
proof, not an approximation, like the narrow phase's other rejections.

Widening the loop's rejections by a margin ``m`` costs node work on the checked pairs and buys
up to ``m`` of motion before a separated pair is checked again; the neighbour list's skin plays
the same role one level up.

The same proof works one level down, inside the pairs that are checked: a pair of level-set
grains keeps, for each node cluster of either grain (:class:`lsdem.engine.contact.ContactGeometry`),
the lower bound of the cluster's phi when the loop last looked at it, and the loop skips a
cluster whose bound still exceeds the motion since. In a quasi-static bed, where a touching pair
moves by a tiny fraction of its nodes' gaps each step, only the clusters at the contact are
evaluated. The cluster bound is grown by :data:`CLUSTER_GROWTH` times the paths: the
interpolated phi of a trilinear grid of distances changes by up to sqrt(3) times the distance
a point moves (each component of its gradient is a mean of finite differences of at most 1), and
a node of a cluster near j may lie somewhat outside j's bounding radius, where j's rotation moves
it further than ``R_j theta_j``; a factor of 2 covers both.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: Factor on the paths that bounds how far a cluster's phi can fall (see the module notes).
CLUSTER_GROWTH = 2.0


@nb.njit(cache=True)
def advance_paths(position, quaternion, previous_position, previous_quaternion, radius, path):
    """Add this step's ``|dx| + R theta`` to every particle's path; store the pose as previous."""
    for i in range(position.shape[0]):
        d2 = 0.0
        for a in range(3):
            d = position[i, a] - previous_position[i, a]
            d2 += d * d
            previous_position[i, a] = position[i, a]
        dot = 0.0
        for a in range(4):
            dot += quaternion[i, a] * previous_quaternion[i, a]
            previous_quaternion[i, a] = quaternion[i, a]
        # rotation angle between the two orientations (either sign of the quaternion)
        c = min(abs(dot), 1.0)
        path[i] += math.sqrt(d2) + radius[i] * 2.0 * math.acos(c)


@nb.njit(cache=True)
def proven_apart(pair_i, pair_j, path, pair_path, last_gap, path_at_check, skip, cluster_grown):
    """``skip[p]``: the particle pair p cannot touch (walls are always checked). ``pair_path``
    (P,) or empty: motion of the pair's image relative to its particle, added to the paths.
    ``cluster_grown[p]``: the pair's paths times :data:`CLUSTER_GROWTH` (0 for walls)."""
    n = path.shape[0]
    extra = pair_path.shape[0] > 0
    for p in range(pair_i.shape[0]):
        j = pair_j[p]
        if j >= n:
            skip[p] = False
            cluster_grown[p] = 0.0
            continue
        grown = path[pair_i[p]] + path[j] + (pair_path[p] if extra else 0.0)
        skip[p] = last_gap[p] > grown - path_at_check[p]
        cluster_grown[p] = CLUSTER_GROWTH * grown


@nb.njit(cache=True)
def carry_cluster_bounds(old_start, old_bound, new_start, new_bound, where, hit):
    """Copy the cluster bounds of the pairs that stay in a rebuilt list (``where, hit`` from
    :func:`lsdem.engine.broadphase.carried`); the rest keep ``-inf`` (never looked at)."""
    for k in range(hit.shape[0]):
        if not hit[k]:
            continue
        a = old_start[where[k]]
        b = new_start[k]
        for c in range(new_start[k + 1] - b):
            new_bound[b + c] = old_bound[a + c]


@nb.njit(cache=True)
def record_checks(pair_i, pair_j, skip, out_gap, path, pair_path, last_gap, path_at_check):
    """After the contact loop: the checked pairs' gaps, and the paths they were checked at."""
    n = path.shape[0]
    extra = pair_path.shape[0] > 0
    for p in range(pair_i.shape[0]):
        if skip[p]:
            continue
        j = pair_j[p]
        last_gap[p] = out_gap[p]
        path_at_check[p] = path[pair_i[p]] + (path[j] if j < n else 0.0) + (pair_path[p] if extra else 0.0)


class Coherence:
    """Per-pair memory of the last exact check, and per-particle paths (see the module notes).

    Parameters
    ----------
    position : ndarray, shape (N, 3)
    quaternion : ndarray, shape (N, 4)
        The poses the paths start from.
    radius : ndarray, shape (N,)
        Bounding radius of every particle (m).
    clusters : ndarray, shape (N,), int, optional
        Node clusters of every particle whose grain-grain pairs keep cluster bounds (0 for
        analytic spheres, whose pairs have no nodes); None: no cluster memory.

    Attributes
    ----------
    cluster_start : ndarray, shape (P + 1,), int64
        Where each pair's cluster bounds start in :attr:`cluster_bound` (those of i, then j).
    cluster_bound : ndarray, shape (cluster_start[-1],)
        Lower bound of each cluster's phi at its last look plus the pair's grown paths then
        (``-inf``: never looked at). Written by the contact loop.
    cluster_grown : ndarray, shape (P,)
        :data:`CLUSTER_GROWTH` times each pair's paths at this step (:meth:`decide`).
    cluster_proof : ndarray, shape (cluster_start[-1], 2)
        Per cluster slot, the refined contact's last near miss proved apart from one of its
        nodes (``cl_proof`` of :func:`lsdem.engine.contact.pair_forces`; bound ``-inf``: none).
    """

    def __init__(self, position, quaternion, radius, clusters=None):
        self.clusters = None if clusters is None else np.asarray(clusters, dtype=np.int64)
        self.cluster_start = np.zeros(1, np.int64)
        self.cluster_bound = np.zeros(0)
        self.cluster_proof = np.zeros((0, 2))
        self.cluster_grown = np.zeros(0)
        self.radius = np.asarray(radius, dtype=np.float64)
        self.previous_position = np.array(position, dtype=np.float64)
        self.previous_quaternion = np.array(quaternion, dtype=np.float64)
        self.path = np.zeros(len(self.radius))
        self.last_gap = np.zeros(0)
        self.path_at_check = np.zeros(0)
        self.checked = 0
        self.skipped = 0

    def reset(self, n_pairs: int) -> None:
        """A new pair list with no check yet: every pair is checked first."""
        self.last_gap = np.full(n_pairs, -np.inf)
        self.path_at_check = np.zeros(n_pairs)
        self.cluster_grown = np.zeros(n_pairs)

    def remap(self, where: np.ndarray, hit: np.ndarray) -> None:
        """Carry the memory of the pairs that stay in a rebuilt list (new pairs: never checked);
        ``where, hit`` from :func:`lsdem.engine.broadphase.carried`."""
        gap = np.full(len(hit), -np.inf)
        at = np.zeros(len(hit))
        gap[hit] = self.last_gap[where[hit]]
        at[hit] = self.path_at_check[where[hit]]
        self.last_gap, self.path_at_check = gap, at
        self.cluster_grown = np.zeros(len(hit))

    def lay_out_clusters(self, pair_i, pair_j, where=None, hit=None) -> None:
        """Room for the cluster bounds of a new pair list, carrying those of the pairs that stay
        (``where, hit`` as in :meth:`remap`; None: a first list, nothing carried)."""
        if self.clusters is None:
            return
        n_pairs, n = len(pair_i), len(self.clusters)
        count = np.zeros(n_pairs, np.int64)
        grains = pair_j < n  # walls have no partner clusters
        ci, cj = self.clusters[pair_i[grains]], self.clusters[pair_j[grains]]
        count[grains] = np.where((ci > 0) & (cj > 0), ci + cj, 0)  # a sphere's pairs have no nodes
        start = np.zeros(n_pairs + 1, np.int64)
        np.cumsum(count, out=start[1:])
        bound = np.full(int(start[-1]), -np.inf)
        proof = np.full((int(start[-1]), 2), -np.inf)
        if where is not None and len(self.cluster_bound):
            carry_cluster_bounds(self.cluster_start, self.cluster_bound, start, bound, where, hit)
            carry_cluster_bounds(self.cluster_start, self.cluster_proof, start, proof, where, hit)
        self.cluster_start, self.cluster_bound, self.cluster_proof = start, bound, proof

    def cluster_memory(self, copy: bool = False) -> tuple:
        """``(cluster_grown, cluster_start, cluster_bound, cluster_proof)``, the contact loop's
        ``pair_grown, cl_start, cl_bound, cl_proof`` (which it updates: ``copy`` for a rerun that
        must leave them as they are)."""
        if copy:
            return self.cluster_grown, self.cluster_start, self.cluster_bound.copy(), self.cluster_proof.copy()
        return self.cluster_grown, self.cluster_start, self.cluster_bound, self.cluster_proof

    def skipped_cluster_fraction(self, margin: float) -> float:
        """Share of the remembered clusters that the loop would skip now (after :meth:`decide`)."""
        if not len(self.cluster_bound):
            return 0.0
        grown = np.repeat(self.cluster_grown, np.diff(self.cluster_start))
        return float(np.mean(self.cluster_bound - grown > margin))

    def advance(self, position, quaternion) -> None:
        """Account for the motion of the step just taken."""
        advance_paths(position, quaternion, self.previous_position, self.previous_quaternion, self.radius, self.path)

    def decide(self, pair_i, pair_j, skip, pair_path=None) -> None:
        """Write ``skip`` (P,): True for pairs proven apart.

        ``pair_path`` (P,), in a periodic cell: how far each pair's image may have moved relative
        to its particle since the start, ``|n| CellState.path`` (the image ``j + h n`` moves with
        the cell).
        """
        pair_path = _NONE if pair_path is None else pair_path
        proven_apart(pair_i, pair_j, self.path, pair_path, self.last_gap, self.path_at_check, skip, self.cluster_grown)
        n_skip = int(np.count_nonzero(skip))
        self.skipped += n_skip
        self.checked += len(skip) - n_skip

    def record(self, pair_i, pair_j, skip, out_gap, pair_path=None) -> None:
        pair_path = _NONE if pair_path is None else pair_path
        record_checks(pair_i, pair_j, skip, out_gap, self.path, pair_path, self.last_gap, self.path_at_check)

    def shift(self, displacement) -> None:
        """Particles were moved by ``displacement`` (N, 3) without moving (wrapped into a
        periodic cell): the reference poses follow, so no path is added."""
        self.previous_position -= displacement


_NONE = np.zeros(0)
