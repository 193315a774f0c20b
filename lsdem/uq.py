"""Designs and analyses of parameter studies (uncertainty quantification), numpy, scipy and SALib only.

Designs are built in the unit hypercube ``[0, 1]^d`` and scaled to bounds, or mapped through the
quantile functions of the inputs by the caller:

* :func:`latin_hypercube`: one point per stratum ``[k/n, (k+1)/n)`` of every input;
* :func:`morris_design` and :func:`morris_indices`: one-at-a-time trajectories on a ``levels``
  grid and the elementary-effect statistics mu, mu* and sigma (Morris 1991, Campolongo 2007);
* :func:`sobol_design` and :func:`sobol_indices`: Saltelli's design and the first- and
  total-order Sobol indices;
* :func:`fit_emulator`: a polynomial chaos emulator (orthonormal Legendre polynomials of the unit
  coordinates) fitted to the runs of a design by least squares, with its leave-one-out
  validation error; its Sobol indices follow from its coefficients (Sudret 2008), so a study of
  tens of runs gives indices that direct Saltelli sampling would need thousands of runs for.

Validation against data uses empirical distribution functions (ECDFs):

* :func:`area_metric`: the area between the ECDF of model outputs and that of the data (for a
  precise model CDF, the 1-Wasserstein distance), or the area by which the data ECDF leaves a
  probability box (p-box) of the model;
* :func:`pbox`: the envelope of the ECDFs of the aleatory samples drawn at each epistemic point,
  optionally widened by a relative numerical error band.

SALib is imported inside the functions that use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LsdemError


class StudyError(LsdemError, ValueError):
    """A design or an analysis cannot be made from the values given (bounds, sizes, samples)."""


def _bounds(bounds) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] == 0:
        raise StudyError(f"bounds must have shape (d, 2) with d >= 1; got shape {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
        raise StudyError(f"bounds must be finite with low < high for every input; got {b.tolist()}")
    return b


def _unit_problem(d: int) -> dict:
    return {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0.0, 1.0]] * d}


def scale(unit, bounds) -> np.ndarray:
    """Points of the unit hypercube mapped linearly to ``bounds``.

    Parameters
    ----------
    unit : array (n, d)
        Values in [0, 1].
    bounds : array (d, 2)
        ``[low, high]`` of every input.

    Returns
    -------
    array (n, d)
    """
    b = _bounds(bounds)
    return b[:, 0] + np.asarray(unit, dtype=float) * (b[:, 1] - b[:, 0])


def latin_hypercube(bounds, samples: int, seed=None) -> np.ndarray:
    """A Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`) scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    samples : int
        Number of points n (>= 1).
    seed : int, optional

    Returns
    -------
    array (n, d)
        Every input has exactly one point in each of its n equal strata.
    """
    from scipy.stats import qmc

    b = _bounds(bounds)
    if int(samples) < 1:
        raise StudyError(f"samples must be >= 1; got {samples!r}")
    unit = qmc.LatinHypercube(d=len(b), seed=seed).random(int(samples))
    return scale(unit, b)


def morris_design(bounds, trajectories: int, levels: int = 4, seed=None) -> np.ndarray:
    """Morris trajectories (SALib ``morris`` sampler) scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    trajectories : int
        r (>= 2 for a sigma).
    levels : int
        Grid levels p (even, >= 2); the step is ``p / (2 (p - 1))`` of each range.
    seed : int, optional

    Returns
    -------
    array (r (d + 1), d)
        Row ``k (d + 1) + j + 1`` differs from row ``k (d + 1) + j`` in one input only.
    """
    from SALib.sample import morris

    b = _bounds(bounds)
    if int(trajectories) < 1:
        raise StudyError(f"trajectories must be >= 1; got {trajectories!r}")
    if int(levels) < 2 or int(levels) % 2:
        raise StudyError(f"levels must be an even number >= 2; got {levels!r}")
    unit = morris.sample(_unit_problem(len(b)), int(trajectories), num_levels=int(levels), seed=seed)
    return scale(unit, b)


def morris_step(levels: int = 4) -> float:
    """The grid step of a Morris design, as a fraction of each input's range."""
    return levels / (2.0 * (levels - 1))


def morris_indices(bounds, x, y, levels: int = 4, seed=None) -> dict:
    """Morris elementary-effect statistics (SALib ``morris.analyze``).

    Parameters
    ----------
    bounds : array (d, 2)
    x : array (r (d + 1), d)
        The design (:func:`morris_design`).
    y : array (r (d + 1),)
        One output per row.
    levels : int
    seed : int, optional
        For the bootstrap confidence of mu*.

    Returns
    -------
    dict
        ``mu``, ``mu_star``, ``sigma``, ``mu_star_conf``: arrays (d,), in output units per
        full range of each input (the elementary effect divided by the unit step).
    """
    from SALib.analyze import morris

    b = _bounds(bounds)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(b) or x.shape[0] % (len(b) + 1) or y.shape != (x.shape[0],):
        raise StudyError(f"a Morris design of {len(b)} inputs needs x (r({len(b)}+1), {len(b)}) and y of its rows")
    if not np.all(np.isfinite(y)):
        raise StudyError("Morris outputs must be finite")
    problem = {"num_vars": len(b), "names": [f"x{i}" for i in range(len(b))], "bounds": b.tolist()}
    res = morris.analyze(problem, x, y, num_levels=int(levels), print_to_console=False, seed=seed)
    return {k: np.asarray(res[k], dtype=float) for k in ("mu", "mu_star", "sigma", "mu_star_conf")}


def sobol_design(bounds, samples: int, second_order: bool = False, seed=None) -> np.ndarray:
    """Saltelli's design for Sobol indices (SALib ``sobol`` sampler), scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    samples : int
        Base sample N, a power of 2.
    second_order : bool
    seed : int, optional

    Returns
    -------
    array (N (d + 2), d), or (N (2 d + 2), d) with ``second_order``
    """
    from SALib.sample import sobol

    b = _bounds(bounds)
    n = int(samples)
    if n < 2 or n & (n - 1):
        raise StudyError(f"Sobol samples must be a power of 2 (>= 2); got {samples!r}")
    unit = sobol.sample(_unit_problem(len(b)), n, calc_second_order=bool(second_order), seed=seed)
    return scale(unit, b)


def sobol_indices(bounds, y, second_order: bool = False, seed=None) -> dict:
    """First- and total-order Sobol indices (SALib ``sobol.analyze``) of outputs ``y`` of
    :func:`sobol_design`.

    Returns
    -------
    dict
        ``S1``, ``S1_conf``, ``ST``, ``ST_conf``: arrays (d,); ``S2`` (d, d) with ``second_order``.
    """
    from SALib.analyze import sobol

    b = _bounds(bounds)
    problem = {"num_vars": len(b), "names": [f"x{i}" for i in range(len(b))], "bounds": b.tolist()}
    res = sobol.analyze(
        problem, np.asarray(y, dtype=float), calc_second_order=bool(second_order), print_to_console=False, seed=seed
    )
    keys = ("S1", "S1_conf", "ST", "ST_conf") + (("S2",) if second_order else ())
    return {k: np.asarray(res[k], dtype=float) for k in keys}


# ----------------------------------------------------------------------------------- validation
def _sample(values, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        raise StudyError(f"{what} is empty")
    if not np.all(np.isfinite(v)):
        raise StudyError(f"{what} holds non-finite values")
    return np.sort(v)


def ecdf(samples, at) -> np.ndarray:
    """The empirical CDF of ``samples`` (right-continuous) at the points ``at`` (same shape)."""
    s = _sample(samples, "samples")
    return np.searchsorted(s, np.asarray(at, dtype=float), side="right") / s.size


@dataclass(frozen=True)
class PBox:
    """A probability box: a lower and an upper CDF, step functions on common breakpoints.

    Attributes
    ----------
    x : array (m,)
        Sorted breakpoints (output units).
    lower, upper : array (m,)
        Values on ``[x[i], x[i+1])``; 0 below ``x[0]``, ``lower <= upper``, both 1 from ``x[-1]``.
    """

    x: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` CDFs at the points ``t``."""
        i = np.searchsorted(self.x, np.asarray(t, dtype=float), side="right") - 1
        inside = i >= 0
        lo, up = np.zeros(np.shape(t)), np.zeros(np.shape(t))
        lo[inside], up[inside] = self.lower[i[inside]], self.upper[i[inside]]
        return lo, up

    def quantile(self, p: float) -> tuple[float, float]:
        """The interval of the ``p``-quantile, 0 < p <= 1: from where the upper CDF reaches p to
        where the lower CDF does (output units)."""
        if not 0 < p <= 1:
            raise StudyError(f"a quantile level must lie in (0, 1]; got {p!r}")
        first = np.searchsorted(self.upper, p - 1e-12, side="left")
        last = np.searchsorted(self.lower, p - 1e-12, side="left")
        return float(self.x[first]), float(self.x[last])


def pbox(samples_per_epistemic_point, relative_error=0.0) -> PBox:
    """The envelope of the ECDFs of the aleatory samples at each epistemic point.

    Parameters
    ----------
    samples_per_epistemic_point : sequence of arrays
        One array (n_k,) of outputs per epistemic point.
    relative_error : float or sequence of arrays
        Numerical band: every output ``v`` stands for the interval ``v +- e |v|``, so that the
        upper CDF is the ECDF of the lowered samples and the lower CDF that of the raised ones;
        ``e`` is one number for all, or one array (n_k,) per epistemic point (each run's own).

    Returns
    -------
    PBox
    """
    sets = [_sample(s, f"samples of epistemic point {k}") for k, s in enumerate(samples_per_epistemic_point)]
    if not sets:
        raise StudyError("pbox needs at least one epistemic point")
    if np.isscalar(relative_error):
        rels = [np.full(len(s), float(relative_error)) for s in sets]
    else:
        rels = [np.asarray(e, dtype=float).ravel() for e in relative_error]
        if len(rels) != len(sets) or any(r.shape != (len(raw),) for r, raw in zip(rels, samples_per_epistemic_point)):
            raise StudyError("relative_error must be one number or one array per epistemic point, of its samples")
        # the band goes with its sample: sort both by the sample
        rels = [
            r[np.argsort(np.asarray(raw, dtype=float).ravel(), kind="stable")]
            for r, raw in zip(rels, samples_per_epistemic_point)
        ]
    if not all(np.all(np.isfinite(r) & (r >= 0)) for r in rels):
        raise StudyError(f"relative_error must be >= 0; got {relative_error!r}")
    low_sets = [s - r * np.abs(s) for s, r in zip(sets, rels)]
    high_sets = [s + r * np.abs(s) for s, r in zip(sets, rels)]
    x = np.unique(np.concatenate(low_sets + high_sets))
    upper = np.max([ecdf(s, x) for s in low_sets], axis=0)
    lower = np.min([ecdf(s, x) for s in high_sets], axis=0)
    return PBox(x, lower, upper)


def area_metric(model_samples, data) -> float:
    """The area validation metric between model outputs and data (output units).

    Parameters
    ----------
    model_samples : array (n,) or PBox
        Model outputs (their ECDF), or a p-box of the model (:func:`pbox`).
    data : array (m,)
        Observed values.

    Returns
    -------
    float
        For samples, the integral of ``|F_model(x) - F_data(x)|`` over x, which equals the
        1-Wasserstein distance of the two samples; for a p-box, the integral of the distance
        from ``F_data(x)`` to the interval ``[lower(x), upper(x)]`` (zero where the data ECDF lies
        inside the p-box).
    """
    d = _sample(data, "data")
    if isinstance(model_samples, PBox):
        box = model_samples
        grid = np.unique(np.concatenate([box.x, d]))
        lo, up = box.at(grid[:-1])
        fd = ecdf(d, grid[:-1])
        gap = np.maximum(0.0, np.maximum(lo - fd, fd - up))
    else:
        m = _sample(model_samples, "model samples")
        grid = np.unique(np.concatenate([m, d]))
        gap = np.abs(ecdf(m, grid[:-1]) - ecdf(d, grid[:-1]))
    return float(np.sum(gap * np.diff(grid)))


# ------------------------------------------------------------------------------------ emulator
def _multi_indices(d: int, degree: int) -> np.ndarray:
    """Exponents of every monomial of total degree <= ``degree`` in ``d`` variables, array (P, d),
    by increasing degree (the constant first)."""
    from itertools import product

    rows = [a for a in product(range(degree + 1), repeat=d) if sum(a) <= degree]
    return np.array(sorted(rows, key=lambda a: (sum(a), tuple(-x for x in a))), dtype=np.int64).reshape(-1, d)


def _basis(unit: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """Orthonormal shifted Legendre products at ``unit`` (n, d): array (n, P); each factor is
    ``sqrt(2k + 1) P_k(2u - 1)``, of unit variance under u ~ U(0, 1)."""
    from numpy.polynomial import legendre

    x = 2.0 * unit - 1.0
    top = int(exponents.max(initial=0))
    factors = np.stack([np.sqrt(2 * k + 1) * legendre.legval(x, np.eye(top + 1)[k]) for k in range(top + 1)], axis=-1)
    out = np.ones((unit.shape[0], len(exponents)))
    for j in range(unit.shape[1]):
        out *= factors[:, j, exponents[:, j]]
    return out


@dataclass(frozen=True)
class Emulator:
    """A polynomial chaos emulator of one output over the unit coordinates of a design.

    Attributes
    ----------
    exponents : array (P, d) of int
        Degrees of each term in each input (term 0 is the constant).
    coefficients : array (P,)
        Output units; term k's basis function has unit variance, so ``coefficients[k] ** 2`` is
        its share of the output variance.
    degree : int
        Total degree chosen (the one of least leave-one-out error).
    loo_rmse : float
        Root-mean-square leave-one-out prediction error over the runs (output units).
    q2 : float
        Leave-one-out predictivity ``1 - PRESS / sum((y - mean(y))^2)``: 1 for an exact emulator,
        0 for one no better than the mean; indices of an emulator with low q2 explain little.
    runs : int
        Number of runs it was fitted to.
    """

    exponents: np.ndarray
    coefficients: np.ndarray
    degree: int
    loo_rmse: float
    q2: float
    runs: int

    def __call__(self, unit) -> np.ndarray:
        """The emulated output at unit coordinates ``unit`` (m, d): array (m,)."""
        u = np.atleast_2d(np.asarray(unit, dtype=float))
        return _basis(u, self.exponents) @ self.coefficients

    def sobol(self) -> dict:
        """First- and total-order Sobol indices of the emulator (exact for its polynomial).

        Returns
        -------
        dict
            ``S1``, ``ST``: arrays (d,); ``variance``: the emulated output variance (output
            units squared).
        """
        share = self.coefficients[1:] ** 2
        active = self.exponents[1:] > 0
        total = float(share.sum())
        if total <= 0:
            raise StudyError("the emulated output does not vary: Sobol indices are undefined")
        alone = active & (active.sum(axis=1, keepdims=True) == 1)
        return {"S1": (share @ alone) / total, "ST": (share @ active) / total, "variance": total}


def fit_emulator(unit, y, max_degree: int = 3) -> Emulator:
    """Fit a polynomial chaos emulator to runs at unit coordinates (least squares).

    Every total degree from 1 to ``max_degree`` whose number of terms P leaves at least two runs
    more than P is fitted; the one of least leave-one-out error (PRESS, from the hat matrix:
    ``e_i / (1 - h_ii)``) is kept.

    Parameters
    ----------
    unit : array (n, d)
        Unit coordinates of the runs (each input's quantile level), as a Latin hypercube gives.
    y : array (n,)
        One finite output per run.
    max_degree : int

    Returns
    -------
    Emulator

    Raises
    ------
    StudyError
        Fewer than ``d + 3`` runs (not even a linear emulator can be validated), a non-finite
        output, or an output that does not vary.
    """
    u, y = np.asarray(unit, dtype=float), np.asarray(y, dtype=float)
    if u.ndim != 2 or y.shape != (u.shape[0],):
        raise StudyError(f"an emulator needs unit (n, d) and y (n,); got {u.shape} and {y.shape}")
    if not np.all(np.isfinite(y)):
        raise StudyError("emulator outputs must be finite")
    n, d = u.shape
    spread = float(np.sum((y - y.mean()) ** 2))
    if spread <= 0:
        raise StudyError("the output does not vary over the runs: nothing to emulate")
    best = None
    for degree in range(1, int(max_degree) + 1):
        exponents = _multi_indices(d, degree)
        if n < len(exponents) + 2:
            break
        psi = _basis(u, exponents)
        q, r = np.linalg.qr(psi)
        if np.min(np.abs(np.diag(r))) < 1e-10 * np.max(np.abs(np.diag(r))):
            continue  # the runs do not determine this many terms
        coef = np.linalg.solve(r, q.T @ y)
        leverage = np.sum(q**2, axis=1)
        loo = (y - psi @ coef) / np.maximum(1.0 - leverage, 1e-12)
        press = float(np.sum(loo**2))
        if best is None or press < best[0]:
            best = (press, degree, exponents, coef)
    if best is None:
        raise StudyError(f"an emulator of {d} inputs needs at least {d + 3} runs; got {n}")
    press, degree, exponents, coef = best
    return Emulator(exponents, coef, degree, float(np.sqrt(press / n)), 1.0 - press / spread, n)
