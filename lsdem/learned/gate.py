"""The contact-surrogate gate: which candidate pairs skip the exact narrow phase this step.

A trained surrogate (:mod:`lsdem.learned.surrogate`, plain arrays evaluated by a Numba kernel) gives
for a pair of particles the probability that their gap is below a margin ``delta`` (a
fraction of the smaller bounding radius). Each step, after the kinematics and before the
contact loop, every candidate pair is put in one of four classes:

- a wall pair: always exact (the plane test is cheaper than the surrogate);
- bounding spheres apart: exact, which costs one distance (the loop rejects it at once);
- in contact or nearly in contact (node gap below ``delta`` times the smaller bounding radius)
  at its last exact check, or new in the neighbour list: exact;
- otherwise the surrogate decides: probability below its calibrated threshold skips the pair.

The surrogate never supplies forces: a skipped pair contributes nothing. An online audit checks
a random fraction of the skipped pairs exactly every step; a pair found in contact there is a
*miss* (a lost contact force), counted with its depth, and its check is remembered like any
other (so it is resolved exactly from then on). When the audited miss rate exceeds the budget
the gate switches itself off for the rest of the run, with a warning, and every pair is checked
exactly from the next step on.

An audit of 1 is a *shadow* run: every pair called safe is checked, so the run is the exact one,
while the pair memories learn only what they would have learnt had those pairs been skipped; the
audit then counts every contact the surrogate would have missed on this trajectory, a dry run
to validate a surrogate on a scene before trusting it.

The exact loop, run with its rejections widened by the margin (``Simulation.margin``), returns a
lower bound of each checked pair's node gap that is exact below the margin; that is what the
gate remembers as "the last exact check".
"""

from __future__ import annotations

import warnings

import numba as nb
import numpy as np

from ..engine import contact as C

#: Pair classes of :func:`classify_pairs`.
GATED, WALL, NEAR, APART = 0, 1, 2, 3


@nb.njit(cache=True)
def classify_pairs(pos, radius, pair_i, pair_j, last_gap, delta, out):
    """Class of every candidate pair (:data:`GATED`, :data:`WALL`, :data:`NEAR`, :data:`APART`).

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
    radius : ndarray, shape (N,)
        Bounding radius of every particle (m).
    pair_i, pair_j : ndarray, shape (P,), int64
        Candidate pairs; ``j >= N`` is a wall.
    last_gap : ndarray, shape (P,)
        Node gap at each pair's last exact check (m); ``-inf`` for a pair never checked.
    delta : float
        The surrogate's margin, a fraction of the smaller bounding radius.
    out : ndarray, shape (P,), int8
        Written.
    """
    n = pos.shape[0]
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        if j >= n:
            out[p] = WALL
            continue
        dx = pos[i, 0] - pos[j, 0]
        dy = pos[i, 1] - pos[j, 1]
        dz = pos[i, 2] - pos[j, 2]
        reach = radius[i] + radius[j]
        if dx * dx + dy * dy + dz * dz > reach * reach:
            out[p] = APART
        elif last_gap[p] < delta * min(radius[i], radius[j]):
            out[p] = NEAR
        else:
            out[p] = GATED


class SurrogateGate:
    """Per-step gate of a simulation's candidate pairs, with its audit and counters.

    Parameters
    ----------
    surrogate : lsdem.learned.surrogate.Surrogate
        Checked against the simulation's library by the caller.
    radius : ndarray, shape (N,)
        Bounding radius of every particle (m).
    audit : float
        Fraction of the skipped pairs checked exactly every step, in (0, 1]; 1 is a shadow run.
    miss_budget : float
        Largest accepted fraction of audited skipped pairs found in contact.
    seed : int
        Seed of the audit's random draw (runs are reproducible).

    Attributes
    ----------
    active : bool
        False once the audit has switched the gate off.
    margin : float
        Width (m) by which the exact loop widens its rejections, so that it reports the gap of
        every pair closer than the surrogate's margin.
    """

    def __init__(self, surrogate, radius: np.ndarray, audit: float = 0.05, miss_budget: float = 1e-3, seed: int = 0):
        from .surrogate import gate_arrays

        self.surrogate = surrogate
        self.arrays = gate_arrays(surrogate)
        self.threshold = float(surrogate.threshold)
        self.delta = float(surrogate.delta)
        self.radius = np.asarray(radius, dtype=np.float64)
        self.audit = float(audit)
        self.miss_budget = float(miss_budget)
        self.rng = np.random.default_rng(seed)
        self.margin = self.delta * float(self.radius.max())
        #: every pair called safe is audited: the run is exact, the audit counts every miss
        self.shadow = self.audit >= 1.0
        self.active = True
        self.switched_off_step = None
        self.last_gap = np.zeros(0)
        self.code = np.zeros(0, np.int8)
        self.prob = np.zeros(0)
        self.audited = np.zeros(0, np.bool_)
        self.counts = {
            "steps": 0,
            "candidates": 0,
            "proven": 0,
            "gated": 0,
            "skipped": 0,
            "audited": 0,
            "misses": 0,
            "audited_within_margin": 0,
        }
        self.miss_depths: list[float] = []

    # ------------------------------------------------------------------ pair list
    def reset(self, n_pairs: int) -> None:
        """A new pair list with no exact check yet: every pair is checked exactly first."""
        self.last_gap = np.full(n_pairs, -np.inf)
        self._buffers(n_pairs)

    def remap(self, where: np.ndarray, hit: np.ndarray) -> None:
        """Carry the last exact gaps of the pairs that stay in a rebuilt list (new ones: -inf);
        ``where, hit`` from :func:`lsdem.engine.broadphase.carried`."""
        gap = np.full(len(hit), -np.inf)
        gap[hit] = self.last_gap[where[hit]]
        self.last_gap = gap
        self._buffers(len(hit))

    def _buffers(self, n_pairs):
        self.code = np.zeros(n_pairs, np.int8)
        self.prob = np.ones(n_pairs)
        self.audited = np.zeros(n_pairs, np.bool_)

    # ------------------------------------------------------------------ one step
    def decide(self, pos, rot, shape_id, pair_i, pair_j, skip: np.ndarray) -> None:
        """Add to ``skip`` (P,) the pairs the surrogate calls safe this step.

        Pairs already in ``skip`` (proven apart, :mod:`lsdem.engine.coherence`) are not evaluated.
        """
        from .surrogate import gate_kernel

        if not self.active:
            return
        classify_pairs(pos, self.radius, pair_i, pair_j, self.last_gap, self.delta, self.code)
        candidates = (self.code == GATED) | (self.code == NEAR)
        gated = (self.code == GATED) & ~skip
        gate_kernel(*self.arrays, pos, rot, shape_id, pair_i, pair_j, ~gated, self.prob)
        safe = gated & (self.prob < self.threshold)
        self.audited = safe & (self.rng.random(len(skip)) < self.audit)
        safe &= ~self.audited
        c = self.counts
        c["steps"] += 1
        c["candidates"] += int(np.count_nonzero(candidates))
        c["proven"] += int(np.count_nonzero(candidates & skip))
        c["gated"] += int(np.count_nonzero(gated))
        c["skipped"] += int(np.count_nonzero(safe))
        c["audited"] += int(np.count_nonzero(self.audited))
        skip |= safe

    def record(self, skip, out_e, out_gap, pair_i, pair_j, step: int) -> None:
        """After the contact loop: remember the exact gaps, score the audit, switch off if due."""
        if not self.active:
            self.last_gap[:] = out_gap
            return
        checked = ~skip
        self.last_gap[checked] = out_gap[checked]
        if not self.audited.any():
            return
        a = self.audited
        rmin = np.minimum(self.radius[pair_i[a]], self.radius[pair_j[a]])
        miss = out_e[a, C.E_PATCHES] > 0
        c = self.counts
        c["audited_within_margin"] += int(np.count_nonzero(out_gap[a] < self.delta * rmin))
        if miss.any():
            c["misses"] += int(np.count_nonzero(miss))
            self.miss_depths.extend((out_e[a, C.E_DEPTH][miss] / rmin[miss]).tolist())
            rate = c["misses"] / c["audited"]
            if rate > self.miss_budget:
                self.active = False
                self.switched_off_step = int(step)
                warnings.warn(
                    f"contact surrogate switched off at step {step}: {c['misses']} of {c['audited']} audited "
                    f"skipped pairs were in contact (rate {rate:.2g} > budget {self.miss_budget:.2g}, "
                    f"options.surrogate_miss_budget; deepest {100 * max(self.miss_depths):.2g}% of the smaller "
                    "bounding radius); the rest of the run checks every pair exactly",
                    RuntimeWarning,
                    stacklevel=4,
                )

    # ------------------------------------------------------------------ report
    def report(self) -> dict:
        """Counters of the run so far.

        ``candidates``: particle pairs with overlapping bounding spheres (summed over steps);
        ``proven``: of those, skipped as proven apart; ``gated``: evaluated by the surrogate;
        ``skipped``: skipped on its word (``skipped_fraction`` of the candidates); ``audited``,
        ``misses`` (audited pairs found in contact), ``max_miss_depth`` (over the smaller
        bounding radius), ``active``, ``switched_off_step``.
        """
        c = dict(self.counts)
        c["skipped_fraction"] = c["skipped"] / c["candidates"] if c["candidates"] else 0.0
        c["proven_fraction"] = c["proven"] / c["candidates"] if c["candidates"] else 0.0
        c["miss_rate"] = c["misses"] / c["audited"] if c["audited"] else 0.0
        c["max_miss_depth"] = max(self.miss_depths) if self.miss_depths else 0.0
        c["active"] = self.active
        c["switched_off_step"] = self.switched_off_step
        c["threshold"] = self.threshold
        c["delta"] = self.delta
        return c
