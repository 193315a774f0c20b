"""The per-pair arrays of the contact loop, as one object that grows, remaps and saves itself.

For the P candidate pairs of the current neighbour list the contact loop
(:mod:`lsdem.engine.contact`) reads a skip mask and the friction springs of the previous step, and
writes forces, torques, energy terms, node gaps, a status flag and the springs of this step.
:class:`PairArrays` owns all of them: :meth:`PairArrays.set_pairs` installs a new list (carrying
the springs of the pairs that stay), :meth:`PairArrays.grow_slots` widens the spring slots when a
pair has more friction contacts than slots, :meth:`PairArrays.swap_springs` makes this step's
springs the next step's input, and :meth:`PairArrays.to_arrays` / :meth:`PairArrays.from_arrays`
are what a checkpoint stores.
"""

from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from .contact import N_ENERGY

#: Arrays of a checkpoint (those that carry information from one step to the next).
SAVED = ("pair_i", "pair_j", "hist_key", "hist_xi", "hist_pt", "out_e")


class PairArrays:
    """Buffers of the contact loop for P candidate pairs and K spring slots per pair.

    Parameters
    ----------
    n_slots : int
        Spring slots per pair (0: no tangential history).
    n_chunks : int
        Pair chunks of the parallel loop (each owns one slice of the scratch).
    scratch_width : int
        Scratch rows per chunk, at least twice the largest node count.
    scratch_columns : int
        Float columns of the scratch.

    Attributes
    ----------
    pair_i, pair_j : ndarray, shape (P,), int64
        Pairs; ``pair_j >= N`` is wall plane ``pair_j - N``.
    pair_skip : ndarray, shape (P,), bool
        Pairs not checked in the next loop (proven apart, or called safe by a surrogate).
    out_f, out_ti, out_tj : ndarray, shape (P, 3)
        Force on i, torques on i and j (N, N m).
    out_e : ndarray, shape (P, N_ENERGY)
        Energy terms and contact statistics (columns ``E_*`` of :mod:`lsdem.engine.contact`).
    out_gap : ndarray, shape (P,)
        Lower bound of the node gap of each checked pair (m).
    out_status : ndarray, shape (P,), int64
        1 where a pair had more friction contacts than slots.
    hist_key, hist_xi, hist_pt : ndarray, shapes (P, K), (P, K, 3), (P, K, 3)
        Springs read by the next loop: contact key, spring (m), body-frame point (m).
    hk_out, hx_out, hp_out : ndarray
        Same shapes, written by the loop.
    scratch_i, scratch_f, scratch_claim : ndarray
        Per-chunk scratch of the loop.
    """

    def __init__(self, n_slots: int, n_chunks: int, scratch_width: int, scratch_columns: int):
        self.n_slots = int(n_slots)
        self.scratch_i = np.zeros((n_chunks, scratch_width, 3), np.int64)
        self.scratch_f = np.zeros((n_chunks, scratch_width, scratch_columns))
        self.scratch_claim = np.zeros((n_chunks, self.n_slots), np.int64)
        self.pair_i = np.zeros(0, np.int64)
        self.pair_j = np.zeros(0, np.int64)
        self._outputs(0)
        self._fresh_springs(0)

    @property
    def n(self) -> int:
        """Number of pairs."""
        return len(self.pair_i)

    def _outputs(self, n_pairs: int) -> None:
        k = self.n_slots
        self.out_f = np.zeros((n_pairs, 3))
        self.out_ti = np.zeros((n_pairs, 3))
        self.out_tj = np.zeros((n_pairs, 3))
        self.out_e = np.zeros((n_pairs, N_ENERGY))
        self.out_status = np.zeros(n_pairs, np.int64)
        self.out_gap = np.full(n_pairs, np.inf)
        self.pair_skip = np.zeros(n_pairs, np.bool_)
        self.hk_out = np.full((n_pairs, k), -1, np.int64)
        self.hx_out = np.zeros((n_pairs, k, 3))
        self.hp_out = np.zeros((n_pairs, k, 3))

    def _fresh_springs(self, n_pairs: int) -> None:
        self.hist_key = np.full((n_pairs, self.n_slots), -1, np.int64)
        self.hist_xi = np.zeros((n_pairs, self.n_slots, 3))
        self.hist_pt = np.zeros((n_pairs, self.n_slots, 3))

    def set_pairs(self, pair_i: np.ndarray, pair_j: np.ndarray, where=None, hit=None) -> None:
        """Install a new pair list with fresh outputs.

        Parameters
        ----------
        pair_i, pair_j : ndarray, shape (P,), int64
        where, hit : ndarray, shape (P,), optional
            From :func:`lsdem.engine.broadphase.carried`: the springs of new pair ``p`` are those
            of old pair ``where[p]`` where ``hit[p]``; fresh (none) without them.
        """
        n_pairs = len(pair_i)
        if self.n_slots and where is not None:
            key = np.full((n_pairs, self.n_slots), -1, np.int64)
            xi = np.zeros((n_pairs, self.n_slots, 3))
            pt = np.zeros((n_pairs, self.n_slots, 3))
            key[hit], xi[hit], pt[hit] = self.hist_key[where[hit]], self.hist_xi[where[hit]], self.hist_pt[where[hit]]
            self.hist_key, self.hist_xi, self.hist_pt = key, xi, pt
        else:
            self._fresh_springs(n_pairs)
        self.pair_i, self.pair_j = pair_i, pair_j
        self._outputs(n_pairs)

    def grow_slots(self, limit: int, step: int) -> None:
        """Double the spring slots (at most ``limit``), keeping the springs; outputs are fresh.

        Raises
        ------
        SimulationError
            When the slots are at ``limit`` already, naming the pair and the step.
        """
        if self.n_slots >= limit:
            p = int(np.argmax(self.out_status))
            raise SimulationError(
                f"step {step}: pair ({int(self.pair_i[p])}, {int(self.pair_j[p])}) "
                f"has more than {limit} friction contacts"
            )
        k, old = min(2 * self.n_slots, limit), self.n_slots
        n_pairs = self.n
        key = np.full((n_pairs, k), -1, np.int64)
        xi = np.zeros((n_pairs, k, 3))
        pt = np.zeros((n_pairs, k, 3))
        key[:, :old], xi[:, :old], pt[:, :old] = self.hist_key, self.hist_xi, self.hist_pt
        self.hist_key, self.hist_xi, self.hist_pt = key, xi, pt
        self.n_slots = k
        self.scratch_claim = np.zeros((self.scratch_claim.shape[0], k), np.int64)
        self._outputs(n_pairs)

    def swap_springs(self) -> None:
        """This loop's springs become the next loop's input (the old input is the next output)."""
        if self.n_slots:
            self.hist_key, self.hk_out = self.hk_out, self.hist_key
            self.hist_xi, self.hx_out = self.hx_out, self.hist_xi
            self.hist_pt, self.hp_out = self.hp_out, self.hist_pt

    def previous_springs(self) -> tuple:
        """The springs the last loop read (after :meth:`swap_springs`, its spare buffers)."""
        if self.n_slots:
            return self.hk_out, self.hx_out, self.hp_out
        return self.hist_key, self.hist_xi, self.hist_pt

    def to_arrays(self) -> dict:
        """The arrays a checkpoint stores (:data:`SAVED`)."""
        return {name: getattr(self, name) for name in SAVED}

    def from_arrays(self, data: dict) -> None:
        """Restore what :meth:`to_arrays` gave (the slot count follows the stored springs)."""
        self.n_slots = int(data["hist_key"].shape[1])
        self.scratch_claim = np.zeros((self.scratch_claim.shape[0], self.n_slots), np.int64)
        self.pair_i = np.asarray(data["pair_i"], np.int64)
        self.pair_j = np.asarray(data["pair_j"], np.int64)
        self._outputs(self.n)
        self.out_e[:] = data["out_e"]
        self.hist_key = np.asarray(data["hist_key"], np.int64)
        self.hist_xi = np.asarray(data["hist_xi"], np.float64)
        self.hist_pt = np.asarray(data["hist_pt"], np.float64)
