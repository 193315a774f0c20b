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
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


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
def proven_apart(pair_i, pair_j, path, pair_path, last_gap, path_at_check, skip):
    """``skip[p]``: the particle pair p cannot touch (walls are always checked). ``pair_path``
    (P,) or empty: motion of the pair's image relative to its particle, added to the paths."""
    n = path.shape[0]
    extra = pair_path.shape[0] > 0
    for p in range(pair_i.shape[0]):
        j = pair_j[p]
        if j >= n:
            skip[p] = False
            continue
        grown = path[pair_i[p]] + path[j] + (pair_path[p] if extra else 0.0)
        skip[p] = last_gap[p] > grown - path_at_check[p]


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
    """

    def __init__(self, position, quaternion, radius):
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

    def remap(self, where: np.ndarray, hit: np.ndarray) -> None:
        """Carry the memory of the pairs that stay in a rebuilt list (new pairs: never checked);
        ``where, hit`` from :func:`lsdem.engine.broadphase.carried`."""
        gap = np.full(len(hit), -np.inf)
        at = np.zeros(len(hit))
        gap[hit] = self.last_gap[where[hit]]
        at[hit] = self.path_at_check[where[hit]]
        self.last_gap, self.path_at_check = gap, at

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
        proven_apart(pair_i, pair_j, self.path, pair_path, self.last_gap, self.path_at_check, skip)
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
